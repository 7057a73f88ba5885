"""Tests of visadapt.runtime.trajectories: values, analytic derivatives, blend continuity, checks."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from visadapt.camera.pinhole import PinholeCamera
from visadapt.errors import (
    InputError,
    InvalidTiming,
    NonFiniteInput,
    ShapeError,
    TrajectoryOutsideImage,
)
from visadapt.runtime.trajectories import (
    Blend,
    Circle,
    Constant,
    Ellipse,
    MinimumJerk,
    PaperCircle,
    Stacked,
    check_in_image,
    from_callable,
    quintic,
)


def assert_derivatives(traj, times, h=1e-5, rtol=1e-6):
    """dx_d and ddx_d against central finite differences of x_d and dx_d."""
    for t in times:
        x, dx, ddx = traj(t)
        assert x.shape == dx.shape == ddx.shape == (traj.size,)
        xp, dxp, _ = traj(t + h)
        xm, dxm, _ = traj(t - h)
        scale_v = max(1.0, np.abs(dx).max())
        scale_a = max(1.0, np.abs(ddx).max())
        np.testing.assert_allclose(dx, (xp - xm) / (2 * h), atol=rtol * scale_v * 10, rtol=0,
                                   err_msg=f"velocity at t = {t}")
        np.testing.assert_allclose(ddx, (dxp - dxm) / (2 * h), atol=rtol * scale_a * 10, rtol=0,
                                   err_msg=f"acceleration at t = {t}")


TIMES = np.linspace(0.013, 7.9, 23)


def test_paper_circle_values():
    tr = PaperCircle()
    assert tr.size == 2 and tr.n_points == 1
    np.testing.assert_allclose(tr(0.0)[0], [74.0, 79.0])
    np.testing.assert_allclose(tr(1.5)[0], [53.0, 100.0])
    np.testing.assert_allclose(tr(3.0)[0], [32.0, 79.0], atol=1e-12)
    np.testing.assert_allclose(tr(6.0)[0], tr(0.0)[0], atol=1e-12)
    t = 0.7
    w = np.pi / 3
    x, dx, ddx = tr(t)
    np.testing.assert_allclose(x, [53 + 21 * np.cos(w * t), 79 + 21 * np.sin(w * t)])
    np.testing.assert_allclose(dx, [-21 * w * np.sin(w * t), 21 * w * np.cos(w * t)])
    np.testing.assert_allclose(ddx, -w * w * (x - [53, 79]))
    assert_derivatives(tr, TIMES)


def test_ellipse_circle_derivatives_and_layout():
    centers = [[100, 120], [300, 200], [50, 60]]
    e = Ellipse(centers, radii=[[10, 20], [5, 5], [30, 1]], period=2.5, phase=[0.0, 1.0, -2.0])
    assert e.size == 6 and e.n_points == 3
    assert_derivatives(e, TIMES)
    c = Circle(centers, radius=[4.0, 8.0, 12.0], period=4.0)
    x = c(0.0)[0].reshape(3, 2)
    np.testing.assert_allclose(x - centers, [[4, 0], [8, 0], [12, 0]])
    assert_derivatives(c, TIMES)
    shared = Ellipse(centers, radii=(15.0, 7.0), period=3.0)  # offsets shared by all points
    pts = np.array([shared(t)[0].reshape(3, 2) for t in TIMES])
    np.testing.assert_allclose(pts - pts[:, :1], np.broadcast_to(
        np.asarray(centers) - centers[0], pts.shape), atol=1e-12)
    stacked_form = Ellipse(np.ravel(centers), radii=3.0, period=1.0)
    assert stacked_form.size == 6


def test_minimum_jerk():
    a, b = np.array([10.0, 20.0, 30.0, 40.0]), np.array([50.0, -20.0, 30.0, 100.0])
    mj = MinimumJerk(a, b, duration=2.0, t0=0.5)
    for t in (-1.0, 0.0, 0.5):
        x, dx, ddx = mj(t)
        np.testing.assert_allclose(x, a)
        assert not dx.any() and not ddx.any()
    for t in (2.5, 3.0, 100.0):
        x, dx, ddx = mj(t)
        np.testing.assert_allclose(x, b)
        assert not dx.any() and not ddx.any()
    np.testing.assert_allclose(mj(1.5)[0], 0.5 * (a + b))
    np.testing.assert_allclose(mj(1.5)[1], (b - a) * 15.0 / 8.0 / 2.0)  # peak 1.875 / T
    assert_derivatives(mj, np.linspace(0.6, 2.4, 13))


def test_quintic():
    assert quintic(0.0) == (0.0, 0.0, 0.0) and quintic(1.0) == (1.0, 0.0, 0.0)
    assert quintic(-3.0) == (0.0, 0.0, 0.0) and quintic(7.0) == (1.0, 0.0, 0.0)
    p, dp, ddp = quintic(0.5)
    assert p == pytest.approx(0.5) and dp == pytest.approx(1.875) and ddp == pytest.approx(0.0)
    for s in np.linspace(0.05, 0.95, 7):
        h = 1e-6
        assert quintic(s)[1] == pytest.approx((quintic(s + h)[0] - quintic(s - h)[0]) / (2 * h),
                                              rel=1e-7)
        assert quintic(s)[2] == pytest.approx((quintic(s + h)[1] - quintic(s - h)[1]) / (2 * h),
                                              rel=1e-6, abs=1e-8)


def test_stacked():
    s = Stacked(PaperCircle(), Circle((200, 100), 10, 4.0), Constant([5.0, 6.0]))
    assert s.size == 6
    x, dx, ddx = s(1.3)
    np.testing.assert_allclose(x[:2], PaperCircle()(1.3)[0])
    np.testing.assert_allclose(x[4:], [5, 6])
    assert not dx[4:].any()
    assert_derivatives(s, TIMES)
    assert Stacked([PaperCircle(), PaperCircle()]).size == 4
    with pytest.raises(InputError):
        Stacked()
    with pytest.raises(InputError):
        Stacked(PaperCircle(), lambda t: t)


def test_blend_continuity_and_derivatives():
    target = Stacked(PaperCircle(), Circle((120.0, 60.0), 15.0, 3.0, phase=0.4))
    x0 = np.array([60.0, 70.0, 100.0, 90.0])
    T, t0 = 1.5, 0.2
    b = Blend(x0, target, duration=T, t0=t0)
    # starts at rest at x0
    for t in (0.0, t0):
        x, dx, ddx = b(t)
        np.testing.assert_allclose(x, x0)
        np.testing.assert_allclose(dx, 0.0, atol=1e-12)
        np.testing.assert_allclose(ddx, 0.0, atol=1e-12)
    # equals the target from t0 + T on, and is C^2 across t0 + T
    for t in (t0 + T, t0 + T + 0.3, 9.0):
        for got, want in zip(b(t), target(t), strict=True):
            np.testing.assert_allclose(got, want, atol=1e-12)
    eps = 1e-7
    left, right = b(t0 + T - eps), b(t0 + T + eps)
    for lv, rv, tol in zip(left, right, (1e-5, 1e-4, 1e-3), strict=True):
        np.testing.assert_allclose(lv, rv, atol=tol)
    assert_derivatives(b, np.linspace(t0 + 0.01, t0 + T - 0.01, 17))
    assert_derivatives(b, [t0 + T + 0.1, 3.0])


def test_blend_from_measured_point_to_paper_circle():
    b = Blend([72.07, 77.53], PaperCircle(), duration=2.0)
    np.testing.assert_allclose(b(0.0)[0], [72.07, 77.53])
    np.testing.assert_allclose(b(2.0)[0], PaperCircle()(2.0)[0])
    with pytest.raises(ShapeError):
        Blend([1.0, 2.0, 3.0, 4.0], PaperCircle(), duration=1.0)
    with pytest.raises(InvalidTiming):
        Blend([1.0, 2.0], PaperCircle(), duration=0.0)


@settings(max_examples=25, deadline=None)
@given(
    cx=st.floats(-500, 500), cy=st.floats(-500, 500), a=st.floats(0, 200), b=st.floats(0, 200),
    period=st.floats(0.5, 20), phase=st.floats(-4, 4), T=st.floats(0.2, 5.0),
    t=st.floats(0.0, 10.0),
)
def test_blend_of_ellipse_derivatives_property(cx, cy, a, b, period, phase, T, t):
    tr = Blend([cx + 3.0, cy - 4.0], Ellipse((cx, cy), (a, b), period, phase), duration=T)
    assert_derivatives(tr, [t + 1e-3], h=1e-5, rtol=1e-5)


def test_from_callable():
    def full(t):
        return (np.array([t, t**2]), np.array([1.0, 2 * t]), np.array([0.0, 2.0]))

    tr = from_callable(full)
    assert tr.size == 2
    np.testing.assert_allclose(tr(3.0)[1], [1, 6])
    pos_only = from_callable(lambda t: np.array([[np.sin(t), np.cos(t)], [t**3, 1.0]]))
    assert pos_only.size == 4
    x, dx, ddx = pos_only(0.8)
    np.testing.assert_allclose(dx, [np.cos(0.8), -np.sin(0.8), 3 * 0.64, 0.0], atol=1e-7)
    np.testing.assert_allclose(ddx, [-np.sin(0.8), -np.cos(0.8), 6 * 0.8, 0.0], atol=1e-5)
    with pytest.raises(InputError):
        from_callable("not callable")
    with pytest.raises(ShapeError):
        from_callable(lambda t: np.zeros(3))
    with pytest.raises(NonFiniteInput):
        from_callable(lambda t: np.array([np.nan, 1.0]))
    bad_later = from_callable(lambda t: np.array([1.0, 1.0 / (1.0 - t)]) if t < 0.9
                              else np.array([np.inf, 0.0]))
    with pytest.raises(InputError):
        bad_later(2.0)
    wrong_size = from_callable(lambda t: (np.zeros(2), np.zeros(2), np.zeros(2 if t < 1 else 4)))
    with pytest.raises(ShapeError):
        wrong_size(2.0)


def test_invalid_parameters():
    with pytest.raises(InvalidTiming):
        Circle((1, 2), 3, period=0.0)
    with pytest.raises(InvalidTiming):
        MinimumJerk([0, 0], [1, 1], duration=-1.0)
    with pytest.raises(ShapeError):
        Ellipse([[1, 2], [3, 4]], radii=[1, 2, 3], period=1.0)
    with pytest.raises(ShapeError):
        Ellipse([[1, 2], [3, 4]], radii=1.0, period=1.0, phase=[0, 1, 2])
    with pytest.raises(ShapeError):
        MinimumJerk([0, 0], [1, 1, 2, 2], duration=1.0)
    with pytest.raises(ShapeError):
        Constant([1.0, 2.0, 3.0])
    with pytest.raises(NonFiniteInput):
        Constant([np.nan, 1.0])


def test_sample():
    tr = PaperCircle()
    x, dx, ddx = tr.sample([0.0, 1.5, 3.0])
    assert x.shape == dx.shape == ddx.shape == (3, 2)
    np.testing.assert_allclose(x[1], [53, 100])


def test_check_in_image():
    cam = PinholeCamera.look_at(eye=[2, 0, 1], target=[0, 0, 0.5], width=640, height=480)
    check_in_image(Circle((320, 240), 100, 5.0), cam, duration=10.0)
    check_in_image(Stacked(Circle((320, 240), 100, 5.0), Constant([10, 10])), cam, 5.0)
    with pytest.raises(TrajectoryOutsideImage) as info:
        check_in_image(Circle((320, 240), 250, 8.0), cam, duration=8.0)
    err = info.value
    assert 0.0 < err.t < 8.0 and (err.x[1] < 0 or err.x[1] > 480)
    assert err.width == 640 and err.height == 480
    with pytest.raises(TrajectoryOutsideImage):  # leaves only near the end
        check_in_image(MinimumJerk([320, 240], [700, 240], 1.0, t0=2.0), cam, duration=3.5)
    check_in_image(MinimumJerk([320, 240], [700, 240], 1.0, t0=2.0), cam, duration=1.9)
    with pytest.raises(TrajectoryOutsideImage):
        check_in_image(Circle((320, 240), 100, 5.0), cam, duration=10.0, margin=150)
    unbounded = PinholeCamera(fx=192.0, fy=192.0)
    check_in_image(Circle((1e6, 1e6), 1e5, 1.0), unbounded, duration=1.0)


def test_a_blend_into_a_fixed_point_has_the_bits_of_the_general_sums():
    """The blend into a Constant skips its zero velocity and acceleration terms: every
    coordinate (signed zeros too) equals the general formula's, before, during and after."""
    rng = np.random.default_rng(0)
    for trial in range(200):
        xs = rng.uniform(-500, 500, 4)
        xt = xs.copy() if trial % 5 == 0 else rng.uniform(-500, 500, 4)  # (e = 0: zeros)
        T, t0 = rng.uniform(0.1, 3.0), rng.uniform(-1.0, 1.0)
        b = Blend(xs, Constant(xt), T, t0)
        assert b._fixed
        for t in (*rng.uniform(t0 - 1.0, t0 + T + 1.0, 4), t0, t0 + T):
            fast = b(t)
            b._fixed = False
            general = b(t)
            b._fixed = True
            for u, v in zip(fast, general, strict=True):
                assert np.array_equal(u.view(np.int64), v.view(np.int64)), (trial, t)
