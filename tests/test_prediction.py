"""The prediction's state is a value: a step returns a new :class:`Observer` and leaves the
one it was given as it was, so a loop that threads it cannot be changed behind its back."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from visadapt.runtime.phases import sense
from visadapt.runtime.prediction import BIAS_TAU, Observer, Prediction

J = np.array([[30.0, 0.0], [0.0, -12.0]])
MODEL = SimpleNamespace(J_hat=J, z_hat=np.array([2.0]))  # a step's J*^ and depths


def _run(pred, frames, lost=()):
    """Each instant k the latest frame (``frames[k]``, or held from before when None), as the
    loops hand it; at the instants ``lost`` none (the camera lost it)."""
    out, obs, model, held = [], pred.initial(), None, (None, None)
    for k, frame in enumerate(frames):
        if frame is not None:
            held = (frame, k)
        x_f, k_c = (None, None) if k in lost else held
        x, dx, obs = pred.at(obs, model, k, np.ones(2), x_f, np.zeros(2), k_c)
        model = MODEL
        out.append((x.copy(), dx.copy()))
    return out, obs


def test_a_step_returns_a_new_observer_and_leaves_the_old_one():
    pred = Prediction(1e-3, 64, compensate=True, tau=0.01, bias=True)
    frames = [np.array([1.0, 2.0]) if k % 5 == 0 else None for k in range(20)]
    first, obs = _run(pred, frames)
    before = obs._replace(history=None)
    x, dx, after = pred.at(obs, MODEL, 20, np.ones(2), np.array([1.5, 2.5]), np.zeros(2), 20)
    assert all(a is b for a, b in zip(before, obs._replace(history=None), strict=True))
    assert after.frame.k_c == 20 and obs.frame.k_c == 15
    assert after.bias is not obs.bias and after.noise_px is not None
    again, _ = _run(pred, frames)  # a fresh start: the same numbers
    assert all(np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
               for a, b in zip(first, again, strict=True))
    # the model velocity (J dq)_i / z_i, and (no observer) a lost frame moved forward by it
    assert np.allclose(first[-1][1], J @ np.ones(2) / 2.0)
    plain, _ = _run(Prediction(1e-3, 64, compensate=True), frames)
    assert np.allclose(plain[7][0], frames[5] + 2e-3 * J @ np.ones(2) / 2.0)


def test_the_sense_phase_threads_the_observer_and_hands_the_law_its_noise():
    pred = Prediction(1e-3, 16, compensate=True)
    state = SimpleNamespace(noise_px=None, with_image_noise=lambda s: None)
    x, dx, obs, st = sense(pred, pred.initial(), None, state, 0, np.ones(2),
                           np.array([3.0, 4.0]), np.array([0.5, 0.5]), 0)
    assert st is state and isinstance(obs, Observer)
    assert np.array_equal(x, [3.0, 4.0]) and np.array_equal(dx, [0.5, 0.5])  # no model yet
    x1, dx1, obs1, _ = sense(pred, obs, MODEL, state, 1, np.ones(2))  # lost: moved forward
    assert np.allclose(x1, x) and np.allclose(dx1, J @ np.ones(2) / 2.0) and obs.k == 0
    noisy = obs._replace(noise_px=0.3)
    told = SimpleNamespace(noise_px=None, with_image_noise=lambda s: ("told", s))
    assert sense(pred, noisy, MODEL, told, 1, np.ones(2))[3] == ("told", 0.3)


def test_a_reacquired_frame_reaches_the_law_smoothly_over_the_gap():
    """Frames every 5 instants, 40 instants lost, then frames 30 px off the prediction: the
    observer takes it (its estimate jumps) while the law's point moves on continuously and
    meets the estimate after the gap's length (40 instants); the bias does not learn the
    gap's drift and fades over the gap with BIAS_TAU; without a lost frame, no offset."""
    pred = Prediction(1e-3, 256, compensate=True, tau=0.01, bias=True)
    v = J @ np.ones(2) / 2.0 + 5.0  # the true image velocity: the model's misses 5 px/s
    frames = [np.array([1.0, 2.0]) + 1e-3 * k * v if k % 5 == 0 else None for k in range(200)]
    jump, gap = 100, 40
    frames[jump:] = [None if f is None else f + 30.0 for f in frames[jump:]]  # (the target moved)
    lost = set(range(jump - gap, jump))
    _, clean = _run(pred, frames)
    assert clean.reacquired is None and clean.lost_s == 0.0
    _, before = _run(pred, frames[:jump - gap])  # the last instant with a frame
    _, gapped = _run(pred, frames[:jump], lost)  # the last lost instant
    _, at = _run(pred, frames[:jump + 1], lost)  # the re-acquisition
    assert np.allclose(gapped.bias, before.bias * np.exp(-gap * 1e-3 / BIAS_TAU), rtol=1e-9)
    assert np.array_equal(at.bias, gapped.bias) and at.noise_px == gapped.noise_px
    assert np.abs(at.x - gapped.x).max() > 20.0  # the observer's estimate took the frame
    seen, after = _run(pred, frames, lost)
    x = np.array([p[0] for p in seen])
    step = np.abs(np.diff(x, axis=0)).max(axis=1)  # [px per instant]
    assert step[jump - 1] < 0.1  # the law's point: no step at the re-acquisition
    assert step[jump:jump + gap].max() < 1.875 * 30.0 / gap + 0.1  # the quintic's peak rate
    _, done = _run(pred, frames[:jump + gap + 1], lost)
    assert done.reacquired is None and after.reacquired is None
    _, over = _run(pred, frames[:jump + gap + 2], lost)
    assert np.array_equal(x[jump + gap + 1], over.x)  # offset removed: the estimate itself


def test_the_model_image_velocity_is_j_dq_over_each_points_depth():
    from visadapt.runtime.prediction import _velocity

    rng = np.random.default_rng(5)
    for n_points in (1, 1, 3):
        for _ in range(20):
            J = rng.normal(size=(2 * n_points, 7)) * 300.0
            z = rng.uniform(0.1, 3.0, n_points)
            dq = rng.normal(size=7)
            want = J.dot(dq) / z.repeat(2)  # (the formula: (J*^ dq)_i / z_hat_i)
            got = _velocity(SimpleNamespace(J_hat=J, z_hat=z), dq)
            assert np.array_equal(got, want)
    bad = SimpleNamespace(J_hat=np.ones((2, 7)), z_hat=np.array([-0.1]))
    assert _velocity(bad, np.ones(7)) is None  # (a depth <= 0: not evaluated)
    assert _velocity(SimpleNamespace(J_hat=None, z_hat=np.ones(1)), np.ones(7)) is None
