"""The prediction's state is a value: a step returns a new :class:`Observer` and leaves the
one it was given as it was, so a loop that threads it cannot be changed behind its back."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from visadapt.runtime.phases import observe, sense
from visadapt.runtime.prediction import Observer, Prediction


def _run(pred, obs, frames, J):
    out = []
    for k, frame in enumerate(frames):
        x, dx, obs = pred.at(obs, k, np.ones(2), frame, np.zeros(2), None if frame is None else k)
        obs = pred.with_step(obs, SimpleNamespace(J_hat=J, z_hat=np.array([2.0])))
        out.append((x.copy(), dx.copy()))
    return out, obs


def test_a_step_returns_a_new_observer_and_leaves_the_old_one():
    pred = Prediction(1e-3, 64, compensate=True, tau=0.01, bias=True)
    J = np.array([[30.0, 0.0], [0.0, -12.0]])
    frames = [np.array([1.0, 2.0]) if k % 5 == 0 else None for k in range(20)]
    first, obs = _run(pred, pred.initial(), frames, J)
    before = obs._replace(history=None)
    x, dx, after = pred.at(obs, 20, np.ones(2), np.array([1.5, 2.5]), np.zeros(2), 20)
    assert all(a is b for a, b in zip(before, obs._replace(history=None), strict=True))  # obs unchanged
    assert after.frame.k_c == 20 and obs.frame.k_c == 15
    assert after.bias is not obs.bias and after.noise_px is not None
    again, _ = _run(pred, pred.initial(), frames, J)  # a fresh start: the same numbers
    assert all(np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
               for a, b in zip(first, again, strict=True))
    # the model velocity (J dq)_i / z_i, and (no observer) a lost frame moved forward by it
    assert np.allclose(first[-1][1], J @ np.ones(2) / 2.0)
    plain, _ = _run(Prediction(1e-3, 64, compensate=True), Prediction(1e-3).initial(), frames, J)
    assert np.allclose(plain[7][0], frames[5] + 2e-3 * J @ np.ones(2) / 2.0)


def test_the_sense_and_observe_phases_thread_the_observer():
    pred = Prediction(1e-3, 16, compensate=True)
    state = SimpleNamespace(noise_px=None, with_image_noise=lambda s: None)
    x, dx, obs, st = sense(pred, pred.initial(), state, 0, np.ones(2), np.array([3.0, 4.0]),
                           np.array([0.5, 0.5]), 0)
    assert st is state and isinstance(obs, Observer)
    assert np.array_equal(x, [3.0, 4.0]) and np.array_equal(dx, [0.5, 0.5])  # no model yet
    res = SimpleNamespace(J_hat=np.eye(2), z_hat=np.array([1.0]))
    assert observe(None, res) is None
    modelled = observe(obs, res)
    assert modelled.J is res.J_hat and obs.J is None
