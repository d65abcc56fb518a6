"""The geometry error, in a module of its own so that command-line front ends can catch it without loading meshes."""


class GeometryError(ValueError):
    """A collision asset failed verification; the message names the part, the piece and the measured value."""
