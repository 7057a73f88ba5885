"""The paper's simulation reproduced: convergence of all three laws, the negative-depth claim,
the measured limits, and `visadapt paper` end to end."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from visadapt.cli.main import main
from visadapt.experiments.scenarios.base import run
from visadapt.experiments.scenarios.paper import Q0_HARD, paper_scenario

LAWS = ("inverse-jacobian", "transpose-jacobian", "kinematic")


@pytest.fixture(scope="module")
def paper_runs():
    sc = paper_scenario(duration=30.0)
    return {k: run(sc, k) for k in LAWS}


@pytest.mark.parametrize("law", LAWS)
def test_paper_case_converges(paper_runs, law):
    """The error decreases and stays below 1 px after 10 s (paper gains and estimates)."""
    res = paper_runs[law]
    assert res.status == "ok"
    e = res.error_norm
    after10 = e[res.t >= 10.0]
    assert after10.max() < 1.0
    # decreasing: the peak per 6 s period (the trajectory's) goes down
    peaks = [e[(res.t >= a) & (res.t < a + 6.0)].max() for a in (0.0, 6.0, 12.0, 18.0, 24.0)]
    assert peaks[-1] < peaks[1] < peaks[0]
    s = res.summary()
    assert s["rms_error_last_5s_px"] < 0.5
    assert np.isclose(s["initial_error_px"], 2.4252, atol=1e-3)  # paper_3dof_model.md §7
    assert not s["estimated_depth_crossed_zero"]


def test_transpose_jacobian_initial_torque_spike(paper_runs):
    """Measured independently: a few hundred N m in the first milliseconds."""
    tau = paper_runs["transpose-jacobian"].tau
    assert 100.0 < np.abs(tau[:5]).max() < 1000.0
    assert np.abs(paper_runs["inverse-jacobian"].tau[:5]).max() < 100.0


@pytest.mark.parametrize("law", ["inverse-jacobian", "kinematic"])
def test_negative_initial_depth_estimate_still_converges(law):
    """The central claim: d_C^(0) = -4 m makes z_hat(q(0)) about -1.3 m < 0, and the
    inverse-Jacobian-like and kinematic schemes still converge."""
    sc = paper_scenario(d_c_hat=-4.0, duration=30.0)
    res = run(sc, law)
    assert res.status == "ok"
    assert res.z_hat[0, 0] == pytest.approx(-1.3, abs=0.05)
    s = res.summary()
    assert s["estimated_depth_crossed_zero"]
    assert s["rms_error_last_5s_px"] < 1.0


def test_very_negative_depth_estimate_limits():
    """From d_C^(0) = -8 m the inverse-Jacobian-like law diverges (rank-loss mechanism) and the
    run is aborted with its data kept; the kinematic scheme still converges."""
    sc = paper_scenario(d_c_hat=-8.0, duration=30.0)
    ij = run(sc, "inverse-jacobian")
    assert ij.status.startswith("aborted:")
    assert ij.t.size > 10 and np.all(np.isfinite(ij.x[: ij.t.size // 2]))
    kin = run(sc, "kinematic")
    assert kin.status == "ok" and kin.summary()["rms_error_last_5s_px"] < 1.0


def test_paper_mode_diverges_from_36px_start():
    """The honest record of the paper laws' limit: from q(0) = [pi/4, pi/4, -pi/2]
    (|Dx(0)| = 36 px) the inverse-Jacobian-like law blows up within a fraction of a second."""
    sc = paper_scenario(q0=Q0_HARD, duration=2.0)
    res = run(sc, "inverse-jacobian")
    assert res.summary()["initial_error_px"] == pytest.approx(36.2, abs=0.2)
    assert res.status.startswith("aborted:")
    assert res.t[-1] < 0.5


def test_cli_paper_end_to_end(tmp_path, capsys):
    out = tmp_path / "paper"
    rc = main(["paper", "--duration", "2", "--out", str(out), "--quiet"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "a_z = ['l2', 'l3', 'd_C']" in text and "inverse-jacobian" in text
    for law in LAWS:
        folder = out / law
        summary = json.loads((folder / "summary.json").read_text())
        assert summary["status"] == "ok" and summary["controller"] == law
        from visadapt.sim import load

        data = load(str(folder))  # the CLI writes the compact encoding (visadapt.runtime.storage)
        for key in ("t", "q", "dq", "tau", "x", "x_d", "z", "z_hat", "a_d_hat", "a_z_hat",
                    "a_zperp_hat", "sigma_min"):
            assert getattr(data, key).shape[0] == data.t.size > 0
        for png in ("errors.png", "depth.png", "image_path.png", "estimates.png"):
            assert os.path.getsize(folder / png) > 5000
    assert (out / "inverse-jacobian" / "torques.png").exists()
    assert (out / "comparison.png").exists()


def test_cli_paper_continuous_and_bad_input(tmp_path, capsys):
    rc = main(["paper", "--duration", "0.5", "--continuous", "--controller", "kinematic",
               "--out", str(tmp_path), "--no-plots", "--quiet"])
    assert rc == 0
    assert json.loads((tmp_path / "kinematic" / "summary.json").read_text())["status"] == "ok"
    rc = main(["paper", "--q0", "1,2", "--out", str(tmp_path), "--quiet"])
    assert rc == 2
    assert "--q0: expected 3 comma-separated numbers, got 2" in capsys.readouterr().err
