"""The marker detector: dictionaries by name, sub-pixel corners in OpenCV's conventions,
corner order, undistortion with nominal intrinsics."""

from __future__ import annotations

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")

from visadapt.errors import InputError  # noqa: E402
from visadapt.vision import Marker, MarkerDetector, UnknownDictionary, render  # noqa: E402
from visadapt.vision.detect import DICTIONARIES, dictionary_name, undistort_corners  # noqa: E402

K = np.array([[800.0, 0.0, 319.5], [0.0, 800.0, 239.5], [0.0, 0.0, 1.0]])


def _quads(rng, n):
    """``n`` random convex quadrilaterals (4, 2) [px] in TL, TR, BR, BL order: squares of
    60-160 px side, rotated up to 30 deg, with a perspective squeeze."""
    out = []
    for _ in range(n):
        side, ang = rng.uniform(60, 160), rng.uniform(-0.5, 0.5)
        c = rng.uniform([200, 160], [440, 320])
        sq = 0.5 * side * np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], float)
        sq[:2, 0] *= rng.uniform(0.8, 1.0)  # the top edge farther away
        R = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
        out.append(c + sq @ R.T)
    return out


def test_dictionary_names_and_an_unknown_one():
    assert dictionary_name("DICT_4X4_50") == "4x4_50" == dictionary_name("4X4_50")
    assert dictionary_name("apriltag_36h11") == "apriltag_36h11"
    assert "apriltag_36h11" in DICTIONARIES and "6x6_250" in DICTIONARIES
    with pytest.raises(UnknownDictionary, match="unknown marker dictionary '4x4_51'.*4x4_50"):
        MarkerDetector("4x4_51")
    assert issubclass(UnknownDictionary, InputError)
    with pytest.raises(InputError, match="corner refinement"):
        MarkerDetector(refine="best")
    with pytest.raises(InputError, match="dist_coeffs"):
        MarkerDetector(camera_matrix=K, dist_coeffs=[0.1, 0.2, 0.3])


@pytest.mark.parametrize("dictionary", ["4x4_50", "apriltag_36h11"])
def test_corners_are_found_in_order_to_subpixel_accuracy_without_bias(dictionary):
    """A tag warped to known corners (pixel centres at integers) is found with its corners in
    the detector's order, a fraction of a pixel from truth and with no mean offset (a 0.5 px
    convention slip would show as a bias)."""
    marker = Marker(np.zeros(3), np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), 0.1,
                    dictionary=dictionary, marker_id=7)
    det = MarkerDetector(dictionary)
    rng = np.random.default_rng(1)
    errs = []
    for quad in _quads(rng, 12):
        frame = render(marker, quad, 640, 480, supersample=4)
        found = det.find(frame, 7)
        assert found is not None and det.find(frame, 8) is None
        errs.append(found - quad)  # same order: TL, TR, BR, BL
    errs = np.array(errs)
    norms = np.linalg.norm(errs, axis=2)
    assert norms.max() < 0.6 and norms.mean() < 0.25
    assert np.abs(errs.reshape(-1, 2).mean(axis=0)).max() < 0.1


def test_colour_images_and_bad_images():
    marker = Marker(np.zeros(3), np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), 0.1)
    quad = _quads(np.random.default_rng(2), 1)[0]
    grey = render(marker, quad, 640, 480)
    det = MarkerDetector()
    bgr = np.repeat(grey[..., None], 3, axis=2)
    assert np.allclose(det.find(bgr), det.find(grey))
    assert det.detect(np.full((480, 640), 128, np.uint8)) == []
    with pytest.raises(InputError, match="uint8"):
        det.find(grey.astype(float))


def test_distorted_corners_are_undistorted_with_the_nominal_intrinsics():
    """The tag imaged through a lens with OpenCV's radial-tangential model: the detector with
    K and the distortion coefficients reports the ideal pinhole corners."""
    dist = np.array([-0.4, 0.15, 0.001, -0.0015, 0.0])
    marker = Marker(np.zeros(3), np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), 0.1)
    rng = np.random.default_rng(3)
    plain, corrected = MarkerDetector(), MarkerDetector(camera_matrix=K, dist_coeffs=dist)
    for quad in _quads(rng, 6):
        quad = quad + np.array([-120.0, 90.0])  # towards the image corner: strong distortion
        xn = (quad - K[:2, 2]) / 800.0
        seen, _ = cv2.projectPoints(np.c_[xn, np.ones(4)], np.zeros(3), np.zeros(3), K, dist)
        seen = seen.reshape(4, 2)
        assert np.linalg.norm(seen - quad, axis=1).max() > 1.0  # the lens moves them
        frame = render(marker, seen, 640, 480, supersample=4)
        assert np.linalg.norm(plain.find(frame) - seen, axis=1).max() < 0.6
        assert np.linalg.norm(corrected.find(frame) - quad, axis=1).max() < 0.7
    back = undistort_corners(seen, K, dist)
    assert np.allclose(back, quad, atol=1e-6)
