"""Is a detected quadrilateral the image of a square? The test that rejects a marker the arm
half covers.

A marker's four corners are the image of a square under the camera. Any four points are the
image of SOME plane quadrilateral under a homography, so one frame cannot be checked
without the intrinsics; with them, the square's image has 6 degrees of freedom (its pose) and
the 8 corner coordinates leave 2 to check. :func:`square_residual` fits the pose of a square
to the corners (OpenCV's ``SOLVEPNP_IPPE_SQUARE``: the exact planar pose, then the
reprojection) and returns the largest distance [px] of a detected corner from the fitted
square's projection. A clean detection has residuals of the detector's noise (Panda and UR5
marker-corner runs, 601 frames each: at most 0.14 and 0.40 px); a marker the forearm covers
at an edge or a corner is still decoded, with one corner pulled along the occluding edge
(corner errors of 1-10 px, residuals of about 0.22 x the corner error).

Scale-free: the residual of a square of any side is the same (the pose's depth absorbs it).
It needs the camera's intrinsics (a calibration): with a focal length 20 % off the occlusion
scenario's markers (about 50 px, nearly facing the camera) moved by under 0.05 px, a 130 px
marker turned 45 deg by up to 0.66 px; 5 % off, at most 0.21 px
(``tests/test_vision_square.py``).
"""

from __future__ import annotations

import numpy as np

__all__ = ["square_residual", "SQUARE_TOLERANCE_PX"]

#: Largest :func:`square_residual` [px] of a detection the camera delivers; a larger one is a
#: frame the arm half covers (delivered missing, counted as ``rejected``). Measured on the
#: occlusion scenario (``docs/vision.md``): every detection with a residual of at most 0.3 px
#: had corner errors below 1.05 px; residuals of 0.3-2.6 px came with 1-10 px errors. Such a
#: frame next to the occlusion teaches the image observer a wrong velocity error that the
#: prediction then carries over the whole occlusion: at 0.5 px the transpose-Jacobian law
#: (full Gamma_d) met the re-acquired marker 21 px off and saturated, at 0.3 px it tracked
#: again at 0.54 px. Clean frames of the Panda and UR5 marker runs have residuals up to 0.14
#: and 0.40 px (p99 0.12 and 0.27 px): a few UR5 AprilTag frames are rejected.
SQUARE_TOLERANCE_PX = 0.3

#: The unit square's corners in the detector's order (top-left, top-right, bottom-right,
#: bottom-left, y up in the marker's plane), as ``SOLVEPNP_IPPE_SQUARE`` requires them.
_UNIT_SQUARE = np.array([[-0.5, 0.5, 0.0], [0.5, 0.5, 0.0], [0.5, -0.5, 0.0], [-0.5, -0.5, 0.0]])


def square_residual(corners, camera_matrix) -> float:
    """Largest distance [px] of a detected corner from the projection of the square whose
    pose fits ``corners`` (4, 2) [px] best (detector order, ideal pinhole image of the 3x3
    ``camera_matrix`` K); infinity when no pose fits (a degenerate quadrilateral)."""
    import cv2

    c = np.ascontiguousarray(corners, dtype=np.float64).reshape(4, 2)
    K = np.asarray(camera_matrix, dtype=np.float64)
    if not np.isfinite(c).all():
        return float("inf")
    ok, rvec, tvec = cv2.solvePnP(_UNIT_SQUARE, c, K, None, flags=cv2.SOLVEPNP_IPPE_SQUARE)
    if not ok:
        return float("inf")
    projected, _ = cv2.projectPoints(_UNIT_SQUARE, rvec, tvec, K, None)
    residual = float(np.linalg.norm(projected.reshape(4, 2) - c, axis=1).max())
    return residual if np.isfinite(residual) else float("inf")
