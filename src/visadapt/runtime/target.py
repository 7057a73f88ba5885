"""The desired image trajectory as the closed loop reads it: checked float arrays."""

from __future__ import annotations

import numpy as np

from ..errors import ShapeError

__all__ = ["Target"]

_FLOAT64 = np.dtype(float)
_NAMES = ("trajectory x_d", "trajectory dx_d", "trajectory ddx_d")


class Target:
    """``target(t) -> (x_d, dx_d, ddx_d)``, each a float array (2N,) [px, px/s, px/s^2].

    Args:
        trajectory: ``trajectory(t)`` returning the three (array-likes).
        size: 2N, twice the number of feature points.

    Raises:
        ShapeError: (on construction, for ``x_d(0)``, and on call) an array of the wrong size.
    """

    def __init__(self, trajectory, size: int):
        self.trajectory = trajectory
        self.size = size
        x_d0 = np.asarray(trajectory(0.0)[0], dtype=float)
        if x_d0.shape != (size,):
            raise ShapeError("trajectory x_d", (size,), x_d0.shape)

    def __call__(self, t: float):
        """The target at time ``t`` [s]."""
        xd, dxd, ddxd = self.trajectory(t)
        ndarray, size = np.ndarray, self.size
        if not (type(xd) is ndarray and type(dxd) is ndarray and type(ddxd) is ndarray
                and xd.dtype == _FLOAT64 and dxd.dtype == _FLOAT64 and ddxd.dtype == _FLOAT64
                and xd.shape == dxd.shape == ddxd.shape == (size,)):  # fmt: skip
            xd, dxd, ddxd = (np.asarray(a, dtype=float) for a in (xd, dxd, ddxd))
            for nm, a in zip(_NAMES, (xd, dxd, ddxd), strict=True):
                if a.shape != (size,):
                    raise ShapeError(nm, (size,), a.shape)
        return xd, dxd, ddxd
