"""The prediction's state is a value: a step returns a new :class:`Observer` and leaves the
one it was given as it was, so a loop that threads it cannot be changed behind its back."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from visadapt.runtime.phases import sense
from visadapt.runtime.prediction import Observer, Prediction

J = np.array([[30.0, 0.0], [0.0, -12.0]])
MODEL = SimpleNamespace(J_hat=J, z_hat=np.array([2.0]))  # a step's J*^ and depths


def _run(pred, frames):
    out, obs, model = [], pred.initial(), None
    for k, frame in enumerate(frames):
        x, dx, obs = pred.at(obs, model, k, np.ones(2), frame, np.zeros(2),
                             None if frame is None else k)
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
