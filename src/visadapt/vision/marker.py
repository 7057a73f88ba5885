"""The marker: a square ArUco or AprilTag on the end effector, and its image through a pinhole camera.

Geometry: the black square of side ``side`` [m] is centred on a point ``centre`` of the
end-effector frame (the robot's feature point), in the plane spanned by the unit vectors
``e_u`` (the tag image's +column direction) and ``e_v`` (+row direction), seen from the side
of ``-(e_u x e_v)``. A white margin of one tag cell surrounds it (the quiet zone detectors
need). Corners are in the detector's order (:mod:`~visadapt.vision.detect`): top-left,
top-right, bottom-right, bottom-left.

Rendering (:func:`render`) is a homography warp of the tag's texture: for a planar marker the
pinhole projection IS a homography, fixed by the four projected corners, so the warp is exact
up to resampling; pixel centres are at integer coordinates (OpenCV's convention, the one of
:meth:`visadapt.camera.pinhole.PinholeCamera.project` as used here). The frame is rendered at
``supersample`` times the resolution and area-averaged down (anti-aliasing). The arm itself is
not drawn (no occlusions).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._numerics.rank import RANK_RTOL
from .detect import dictionary_name, load_cv2, opencv_dictionary

__all__ = ["Marker", "render", "homography", "degenerate"]


@dataclass(frozen=True, eq=False)
class Marker:
    """A square fiducial marker (ArUco or AprilTag) on the end effector.

    Attributes:
        centre: the marker's centre in the end-effector frame (3,) [m].
        e_u, e_v: its in-plane unit axes in the end-effector frame (tag columns, rows).
        side: the black square's side [m].
        dictionary: the detector's dictionary name (:data:`~.detect.DICTIONARIES`, e.g.
            ``"4x4_50"``, ``"apriltag_36h11"``); marker_id: the tag's id.
        cell_px: texture pixels per tag cell.
    """

    centre: np.ndarray
    e_u: np.ndarray
    e_v: np.ndarray
    side: float = 0.08
    dictionary: str = "4x4_50"
    marker_id: int = 0
    cell_px: int = 16
    _texture: list = field(default_factory=list, repr=False)

    def __post_init__(self):
        object.__setattr__(self, "dictionary", dictionary_name(self.dictionary))

    @classmethod
    def facing(cls, robot, camera, q, side: float = 0.08, point: int = 0, **kw) -> Marker:
        """A marker of side ``side`` [m] centred on feature ``point`` of ``robot``, mounted so
        that at configuration ``q`` [rad] it faces ``camera`` squarely, upright in its image."""
        import pinocchio as pin

        data = robot.model.createData()
        pin.framesForwardKinematics(robot.model, data, np.asarray(q, float))
        oMf = data.oMf[robot.frame_id]
        R = oMf.rotation
        c = np.asarray(robot.features[point], dtype=float)
        p = oMf.translation + R @ c
        n_out = R.T @ (camera.position - p)  # towards the camera, in the EE frame
        n_out /= np.linalg.norm(n_out)
        x_cam = R.T @ camera.rotation[0]  # the camera's image +u axis, in the EE frame
        e_u = x_cam - n_out * (x_cam @ n_out)
        e_u /= np.linalg.norm(e_u)
        e_v = np.cross(-n_out, e_u)
        return cls(c, e_u, e_v, float(side), **kw)

    @property
    def cells(self) -> int:
        """Tag cells across the black square: the data cells plus a border cell each side."""
        return int(opencv_dictionary(self.dictionary).markerSize) + 2

    def corners(self) -> np.ndarray:
        """The black square's corners (4, 3) in the end-effector frame [m], the detector's order."""
        h = 0.5 * self.side
        c, u, v = self.centre, self.e_u, self.e_v
        return np.array([c - h * u - h * v, c + h * u - h * v, c + h * u + h * v,
                         c - h * u + h * v])

    def texture(self) -> tuple[np.ndarray, np.ndarray]:
        """``(image, corners)``: the tag with its white margin (uint8, grey) and the black
        square's corners in its pixel coordinates (4, 2), the detector's order."""
        if not self._texture:
            cv2 = load_cv2()
            d = opencv_dictionary(self.dictionary)
            c, cells = self.cell_px, self.cells
            tag = cv2.aruco.generateImageMarker(d, self.marker_id, cells * c)
            img = np.full(((cells + 2) * c,) * 2, 255, np.uint8)
            img[c:-c, c:-c] = tag
            lo, hi = c - 0.5, (cells + 1) * c - 0.5  # pixel edges, centres at integers
            self._texture.extend([img, np.array([[lo, lo], [hi, lo], [hi, hi], [lo, hi]])])
        return self._texture[0], self._texture[1]


def degenerate(quad: np.ndarray) -> bool:
    """Whether four points (4, 2) admit no homography: a coordinate not finite, or three of
    them collinear (twice a triangle's area at most ``RANK_RTOL`` times the squared diagonal
    of their bounding box), e.g. a marker seen edge-on. Decided by geometry, so the 8 x 8
    solve of :func:`homography` never meets a matrix that only rounding makes singular."""
    p = np.asarray(quad, dtype=np.float64)
    if not np.isfinite(p).all():
        return True
    size2 = float((np.ptp(p, axis=0) ** 2).sum())
    for i, j, k in ((0, 1, 2), (0, 1, 3), (0, 2, 3), (1, 2, 3)):
        (ax, ay), (bx, by) = p[j] - p[i], p[k] - p[i]
        if not abs(ax * by - ay * bx) > RANK_RTOL * size2:
            return True
    return False


def homography(src: np.ndarray, dst: np.ndarray) -> np.ndarray | None:
    """The 3x3 homography (h33 = 1) taking the four points ``src`` (4, 2) to ``dst`` (4, 2),
    solved in float64; ``None`` when either is :func:`degenerate` (no homography exists)."""
    if degenerate(src) or degenerate(dst):
        return None
    A, b = np.zeros((8, 8)), np.zeros(8)
    for i, ((x, y), (u, v)) in enumerate(zip(src, dst, strict=True)):
        A[2 * i] = [x, y, 1, 0, 0, 0, -u * x, -u * y]
        A[2 * i + 1] = [0, 0, 0, x, y, 1, -v * x, -v * y]
        b[2 * i], b[2 * i + 1] = u, v
    return np.append(np.linalg.solve(A, b), 1.0).reshape(3, 3)


def render(marker: Marker, corners_px: np.ndarray, width: int, height: int,
           supersample: int = 2, background: int = 128, noise: float = 0.0,
           rng: np.random.Generator | None = None) -> np.ndarray:
    """A grey camera frame (height, width) uint8 showing ``marker`` whose black square's
    corners project to ``corners_px`` (4, 2) [px] (the detector's order), with Gaussian ``noise``
    [grey levels] added."""
    cv2 = load_cv2()
    tex, tex_corners = marker.texture()
    s = int(supersample)
    dst = np.asarray(corners_px, dtype=np.float64) * s + 0.5 * (s - 1)  # centres at integers
    H = homography(tex_corners, dst)
    if H is None:  # seen edge-on (or not finite): the tag covers no area of the frame
        big = np.full((height * s, width * s), int(background), np.uint8)
    else:
        big = cv2.warpPerspective(tex, H, (width * s, height * s), flags=cv2.INTER_LINEAR,
                                  borderMode=cv2.BORDER_CONSTANT, borderValue=int(background))
    frame = big if s == 1 else cv2.resize(big, (width, height), interpolation=cv2.INTER_AREA)
    if noise > 0:
        rng = rng or np.random.default_rng()
        frame = np.clip(frame + rng.normal(0.0, noise, frame.shape), 0, 255).astype(np.uint8)
    return frame
