"""The marker detector: ArUco and AprilTag 36h11 squares found by OpenCV, corners in pixels.

One detector for every image the package sees (a rendered frame or a live camera's):
:class:`MarkerDetector` wraps ``cv2.aruco.ArucoDetector`` with

* a dictionary by name (:data:`DICTIONARIES`: ``"4x4_50"`` ... ``"7x7_1000"``,
  ``"aruco_original"``, ``"apriltag_16h5"`` ... ``"apriltag_36h11"``; OpenCV's own
  ``"DICT_4X4_50"`` spelling is accepted too), an unknown one raising
  :class:`UnknownDictionary` with the valid names;
* sub-pixel corner refinement (``"subpix"``, default: ``cv2.cornerSubPix`` on the square's
  corners; ``"contour"``, ``"apriltag"`` or ``"none"`` as OpenCV offers them), with
  ``minDistanceToBorder = 0`` (a clean marker that touches the image border is otherwise
  missed);
* optional undistortion of the detected corners with nominal intrinsics ``K`` (3, 3) [px] and
  distortion coefficients (OpenCV's model: ``k1 k2 p1 p2 [k3 [k4 k5 k6 [s1..s4 [tx ty]]]]``):
  the reported corners are then the ideal pinhole image ``K [x_n; 1]`` of the undistorted
  normalised points (``cv2.undistortPoints(..., P=K)``), the image a
  :class:`~visadapt.camera.pinhole.PinholeCamera` with that ``K`` predicts.

Conventions (OpenCV's, kept as they are): pixel centres at integer coordinates (the centre of
the top-left pixel is (0, 0), the optical axis of an image of width W at (W - 1) / 2 when
centred); corners in the detector's order, clockwise in the image starting at the top-left
corner of the tag's own picture (top-left, top-right, bottom-right, bottom-left when the tag
is upright). Grey, BGR or BGRA images (uint8) are accepted.

Use::

    det = MarkerDetector("apriltag_36h11", camera_matrix=K, dist_coeffs=d)
    corners = det.find(frame, marker_id=3)     # (4, 2) float64 [px], or None
    for m in det.detect(frame): m.marker_id, m.corners
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError

__all__ = ["DICTIONARIES", "REFINEMENTS", "UnknownDictionary", "Detection", "MarkerDetector",
           "dictionary_name", "load_cv2", "undistort_corners"]

#: the dictionaries by visadapt's name -> OpenCV's ``cv2.aruco`` constant name
DICTIONARIES = {
    **{f"{s}x{s}_{n}": f"DICT_{s}X{s}_{n}" for s in (4, 5, 6, 7) for n in (50, 100, 250, 1000)},
    "aruco_original": "DICT_ARUCO_ORIGINAL",
    "aruco_mip_36h12": "DICT_ARUCO_MIP_36h12",
    **{f"apriltag_{f}": f"DICT_APRILTAG_{f}" for f in ("16h5", "25h9", "36h10", "36h11")},
}

#: corner refinement methods: visadapt's name -> OpenCV's ``CORNER_REFINE_*`` suffix
REFINEMENTS = {"subpix": "SUBPIX", "contour": "CONTOUR", "apriltag": "APRILTAG", "none": "NONE"}


class UnknownDictionary(InputError):
    """A marker dictionary name that OpenCV does not have (the message lists the valid ones)."""


def load_cv2():
    """OpenCV with its ``aruco`` module, imported on first use (the ``vision`` extra)."""
    try:
        import cv2
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise InputError("vision needs OpenCV's contrib build: pip install -e '.[vision]' in the "
                         "clone (or bash scripts/install.sh --dev)") from exc
    if not hasattr(cv2, "aruco"):  # pragma: no cover
        raise InputError("this OpenCV has no aruco module: install opencv-contrib-python-headless")
    return cv2


def dictionary_name(name: str) -> str:
    """visadapt's name of dictionary ``name`` (``"4x4_50"``, ``"DICT_4X4_50"`` or
    ``"apriltag_36h11"``, any case); :class:`UnknownDictionary` if there is none."""
    key = str(name).strip().lower()
    key = key[5:] if key.startswith("dict_") else key
    if key not in DICTIONARIES:
        raise UnknownDictionary(f"unknown marker dictionary {name!r}; valid: "
                                f"{', '.join(DICTIONARIES)}")
    return key


def opencv_dictionary(name: str):
    """OpenCV's ``cv2.aruco.Dictionary`` of dictionary ``name`` (:func:`dictionary_name`)."""
    cv2 = load_cv2()
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, DICTIONARIES[dictionary_name(name)]))


def _intrinsics(camera_matrix, dist_coeffs):
    """``(K (3, 3), d (n,))`` as float64, checked; ``(None, None)`` when no K is given."""
    if camera_matrix is None:
        if dist_coeffs is not None:
            raise InputError("distortion coefficients need the camera matrix (camera_matrix=K)")
        return None, None
    K = np.asarray(camera_matrix, dtype=np.float64)
    if K.shape != (3, 3) or not np.isfinite(K).all() or K[0, 0] == 0 or K[1, 1] == 0:
        raise InputError(f"camera_matrix must be a finite 3x3 intrinsic matrix with nonzero "
                         f"fx, fy, got shape {K.shape}")
    d = np.zeros(5) if dist_coeffs is None else np.asarray(dist_coeffs, np.float64).ravel()
    if d.size not in (4, 5, 8, 12, 14) or not np.isfinite(d).all():
        raise InputError("dist_coeffs must be 4, 5, 8, 12 or 14 finite numbers (OpenCV's "
                         f"k1 k2 p1 p2 [k3 ...]), got {d.size}")
    return K, d


def undistort_corners(corners, camera_matrix, dist_coeffs) -> np.ndarray:
    """Pixel points (N, 2) of a distorted image mapped to the ideal pinhole image of
    intrinsics ``camera_matrix`` (3, 3) [px] (OpenCV's distortion model; iterative inverse)."""
    cv2 = load_cv2()
    K, d = _intrinsics(camera_matrix, dist_coeffs)
    pts = np.asarray(corners, dtype=np.float64).reshape(-1, 1, 2)
    out = cv2.undistortPoints(pts, K, d, P=K,
                              criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12))
    return out.reshape(-1, 2)


@dataclass(frozen=True, eq=False)
class Detection:
    """One marker found in an image.

    Attributes:
        marker_id: the tag's id in its dictionary.
        corners: (4, 2) float64 [px], the detector's order (undistorted when the detector has
            intrinsics); raw: the same corners as found in the (distorted) image.
    """

    marker_id: int
    corners: np.ndarray
    raw: np.ndarray


class MarkerDetector:
    """Find square fiducial markers of one dictionary in uint8 images (module docstring).

    Args:
        dictionary: a name of :data:`DICTIONARIES` (e.g. ``"4x4_50"``, ``"apriltag_36h11"``).
        refine: corner refinement, one of :data:`REFINEMENTS` (default ``"subpix"``).
        camera_matrix, dist_coeffs: nominal intrinsics K (3, 3) [px] and OpenCV distortion
            coefficients; with K the corners are undistorted (``None``: reported as found).
    """

    def __init__(self, dictionary: str = "4x4_50", refine: str = "subpix",
                 camera_matrix=None, dist_coeffs=None):
        cv2 = load_cv2()
        if refine not in REFINEMENTS:
            raise InputError(f"unknown corner refinement {refine!r}; valid: "
                             f"{', '.join(REFINEMENTS)}")
        self.dictionary, self.refine = dictionary_name(dictionary), refine
        self.K, self.dist = _intrinsics(camera_matrix, dist_coeffs)
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = getattr(cv2.aruco, "CORNER_REFINE_" + REFINEMENTS[refine])
        params.minDistanceToBorder = 0
        self._cv2 = cv2
        self._detector = cv2.aruco.ArucoDetector(opencv_dictionary(self.dictionary), params)

    def _grey(self, image) -> np.ndarray:
        img = np.asarray(image)
        if img.dtype != np.uint8 or img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] not in (1, 3, 4)):
            raise InputError(f"a marker image must be uint8 grey (H, W) or colour (H, W, 3|4), "
                             f"got {img.dtype} {img.shape}")
        if img.ndim == 3 and img.shape[2] == 1:
            return img[..., 0]
        if img.ndim == 3:
            code = self._cv2.COLOR_BGR2GRAY if img.shape[2] == 3 else self._cv2.COLOR_BGRA2GRAY
            return self._cv2.cvtColor(img, code)
        return img

    def detect(self, image) -> list[Detection]:
        """Every marker of the dictionary in ``image`` (empty list: none), in OpenCV's order."""
        found, ids, _ = self._detector.detectMarkers(self._grey(image))
        if ids is None or len(ids) == 0:  # (OpenCV 5: an empty array, not None)
            return []
        out = []
        for c, i in zip(found, np.asarray(ids).ravel(), strict=True):
            raw = np.asarray(c, dtype=np.float64).reshape(4, 2)
            und = raw if self.K is None else undistort_corners(raw, self.K, self.dist)
            out.append(Detection(int(i), und, raw))
        return out

    def find(self, image, marker_id: int = 0) -> np.ndarray | None:
        """The corners (4, 2) [px] of marker ``marker_id`` (the first one if it appears twice),
        or None when it is not in ``image``."""
        for m in self.detect(image):
            if m.marker_id == int(marker_id):
                return m.corners
        return None

    def describe(self) -> dict:
        """JSON-ready description: dictionary, refinement, whether corners are undistorted."""
        return {"dictionary": self.dictionary, "refine": self.refine,
                "undistort": self.K is not None}
