"""Procedural CAD: the FMB pegs and boards (``fmb``) and the multi-part benchmark assemblies (``assemblies``).

Profiles are drawn in millimetres (manifold3d/Clipper2 work best at that scale); everything written to ``assets/``
is in metres.
"""

# Per-side clearance of every joint, chosen from the clearance ladder in docs/physics.md.
DEFAULT_CLEARANCE_M = 0.0005
