"""The run's convergence mark is per feature point: the same for one point and for four."""

from __future__ import annotations

import math

import numpy as np
import pytest

from visadapt.errors import InputError
from visadapt.runtime.convergence import converged, convergence_limit_px, per_point_rms, stacked_limit_px
from visadapt.runtime.result import SimulationResult


def _result(n_points: int, stacked_px: float, duration: float = 12.0, noise_px: float = 0.0):
    """A finished run of ``n_points`` whose stacked image error has the constant norm
    ``stacked_px`` [px], shared equally by the points (a synthetic record, 10 Hz)."""
    t = np.arange(0.0, duration + 1e-9, 0.1)
    T, m, nv = t.size, 2 * n_points, 3
    per_coord = stacked_px / math.sqrt(m)
    x_d = np.full((T, m), 300.0)
    nan = np.full((T, nv), np.nan)
    z = np.full((T, n_points), 1.0)
    return SimulationResult(
        t=t, q=np.zeros((T, nv)), dq=np.zeros((T, nv)), tau=nan, tau_applied=nan,
        dq_cmd=np.zeros((T, nv)), x=x_d + per_coord, dx=np.zeros((T, m)), x_meas=x_d + per_coord,
        dx_meas=np.zeros((T, m)), x_d=x_d, dx_d=np.zeros((T, m)), z=z, z_hat=z,
        estimates=np.zeros((T, 2)), a_d_hat=np.zeros((T, 1)), a_z_hat=np.zeros((T, 1)),
        a_zperp_hat=np.zeros((T, 0)), sigma_min=np.ones(T), s=np.zeros((T, nv)),
        damped=np.zeros(T, bool), saturated=np.zeros((T, nv), bool),
        outside_image=np.zeros((T, n_points), bool), joint_limit_violation=np.zeros(T, bool),
        metadata={"controller": "kinematic", "robot": "test", "duration_s": duration,
                  "control_period_s": 0.1, "command_kind": "velocity",
                  "sensors": {"noise_px": noise_px}})


def test_four_corners_are_judged_per_corner():
    """1.03 px stacked over four corners is 0.515 px per corner: converged; 2.1 px stacked
    (1.05 px per corner) is not, and the status says the per-point figure and its mark."""
    s = _result(4, 1.03).summary()
    assert s["rms_error_last_5s_px"] == pytest.approx(1.03)
    assert s["rms_per_point_last_5s_px"] == pytest.approx(0.515)
    assert s["status"] == "ok"
    s = _result(4, 2.1).summary()
    assert s["rms_per_point_last_5s_px"] == pytest.approx(1.05)
    assert s["status"] == "degraded: not converged (RMS last 5 s per point 1.05 px > 1 px)"


def test_one_point_keeps_its_mark_and_wording():
    ok, bad = _result(1, 0.99).summary(), _result(1, 1.03).summary()
    assert ok["status"] == "ok"
    assert ok["rms_per_point_last_5s_px"] == ok["rms_error_last_5s_px"]
    assert bad["status"] == "degraded: not converged (RMS last 5 s 1.03 px > 1 px)"
    # the noise allowance: max(1 px, 3 sigma)
    assert _result(1, 1.45, noise_px=0.5).summary()["status"] == "ok"
    assert _result(1, 1.55, noise_px=0.5).summary()["status"].startswith("degraded: not converged")
    assert _result(1, 0.99, noise_px=0.2).summary()["status"] == "ok"
    assert _result(1, 1.05, noise_px=0.2).summary()["status"].startswith("degraded: not converged")


def test_short_runs_are_not_judged_on_convergence():
    assert _result(4, 50.0, duration=5.0).summary()["status"] == "ok"


def test_the_mark_in_numbers():
    assert convergence_limit_px(0.0) == 1.0 and convergence_limit_px(0.5) == 1.5
    assert stacked_limit_px(4) == 2.0 and stacked_limit_px(1, 1.0) == 3.0 and stacked_limit_px(1, 0.2) == 1.0
    assert per_point_rms(3.0, 9) == pytest.approx(1.0) and per_point_rms(None, 4) is None
    assert converged(2.0, 4) and not converged(2.0001, 4)
    assert not converged(None, 1) and not converged(float("nan"), 1)
    with pytest.raises(InputError, match="feature points"):
        per_point_rms(1.0, 0)
