"""The camera: the pinhole model ``H = [D, b]`` (:mod:`.pinhole`, eqs. 1, 4-5) and the true
image of a robot's feature points (:mod:`.features`)."""

from .pinhole import PinholeCamera

__all__ = ["PinholeCamera"]
