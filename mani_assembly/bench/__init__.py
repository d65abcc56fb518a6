"""Measurements of the simulation itself: the clearance ladder (``mani-assembly ladder``, docs/physics.md)."""
