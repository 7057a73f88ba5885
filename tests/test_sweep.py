"""Robustness sweeps: seeded specs, a failed sample is a row, local pool and a Dask cluster,
CSV + PNG outputs, and the robust mode's answer to the paper's 36 px limit."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from visadapt.cli.main import main
from visadapt.experiments.scenarios.base import run
from visadapt.experiments.scenarios.paper import Q0_HARD, paper_scenario
from visadapt.experiments.sweep import (
    CSV_COLUMNS,
    SampleSpec,
    build_scenario,
    make_specs,
    read_csv,
    run_sample,
    run_sweep,
    success_table,
)


def test_specs_are_seeded_and_spread():
    a = make_specs("paper_3dof", ["kinematic", "inverse-jacobian"], "robust", 5, 80.0, seed=3)
    b = make_specs("paper_3dof", ["kinematic", "inverse-jacobian"], "robust", 5, 80.0, seed=3)
    assert a == b and len(a) == 10
    errs = sorted(s.target_error_px for s in a if s.controller == "kinematic")
    np.testing.assert_allclose(errs, np.linspace(0, 80, 5))
    assert len({s.seed for s in a if s.controller == "kinematic"}) == 5


def test_start_is_solved_for_the_requested_error():
    spec = make_specs("paper_3dof", ["kinematic"], "paper", 3, 30.0, seed=1, duration=1.0)[2]
    sc = build_scenario(spec)
    x0 = sc.camera.project(sc.robot.feature_positions(sc.q0)).ravel()
    assert np.linalg.norm(x0 - sc.trajectory(0.0)[0]) == pytest.approx(spec.target_error_px, abs=0.5)


def test_failed_sample_is_a_row():
    bad = SampleSpec(0, "no_such_robot", "kinematic", "robust", 10.0, 0, 1.0)
    row = run_sample(bad)
    assert row["status"].startswith("error: UnknownRobotName") and row["converged"] is False
    assert set(CSV_COLUMNS) <= set(row)


def test_dask_cluster_runs_the_same_sweep():
    distributed = pytest.importorskip("distributed")  # part of the dev extra
    specs = make_specs("paper_3dof", ["kinematic"], "robust", 2, 20.0, seed=0, duration=2.0)
    local = run_sweep(specs, workers=1, progress=False)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        remote = run_sweep(specs, dask_address=cluster.scheduler_address, progress=False)
    for a, b in zip(local, remote, strict=True):
        assert a["status"] == b["status"]
        assert a["rms_error_last_5s_px"] == pytest.approx(b["rms_error_last_5s_px"], rel=1e-9)


def test_cli_sweep(tmp_path, capsys):
    # both samples in one lock-step batch in this process (the worker pool:
    # test_exit_codes.py; batched rows equal single ones: test_batched.py)
    rc = main(["sweep", "--robot", "paper_3dof", "--controller", "kinematic", "--samples", "2",
               "--max-initial-error", "10", "--duration", "7", "--workers", "1", "--batch", "2",
               "--out", str(tmp_path), "--quiet"])
    assert rc == 0
    assert (tmp_path / "sweep.csv").exists() and (tmp_path / "sweep.png").stat().st_size > 5000
    assert "success 100.0 %" in capsys.readouterr().out
    with open(tmp_path / "sweep.csv") as fh:
        assert tuple(next(csv.reader(fh))) == CSV_COLUMNS
    back = read_csv(str(tmp_path / "sweep.csv"))  # RMS last 5 s: 0.47 px
    assert [r["sample"] for r in back] == [0, 1]
    assert all(r["status"] == "ok" and r["converged"] for r in back)
    specs = make_specs("paper_3dof", ["kinematic"], "robust", 2, 10.0, seed=0, duration=7.0)
    assert sorted(r["initial_error_px"] for r in back) == pytest.approx(
        sorted(s.target_error_px for s in specs), abs=0.5)
    table = success_table(back)
    assert table[-1]["bin"] == "all" and table[-1]["success"] == 1.0
    assert main(["sweep", "--samples", "2"]) == 2
    assert main(["sweep", "--robot", "ur5", "--samples", "0"]) == 2
    assert main(["sweep", "--robot", "ur5", "--batch", "0"]) == 2
    assert "--batch: must be >= 1, got 0" in capsys.readouterr().err


@pytest.mark.parametrize("law", ["inverse-jacobian", "transpose-jacobian", "kinematic"])
def test_robust_mode_survives_the_36px_start(law):
    """Paper mode diverges from q(0) = [pi/4, pi/4, -pi/2] (test_paper.py); robust mode
    (scaled gains, normalised gradient, blended reference, rank guard) converges."""
    res = run(paper_scenario(q0=Q0_HARD, duration=20.0, mode="robust"), law)
    s = res.summary()
    assert res.status == "ok" and s["task_initial_error_px"] == pytest.approx(36.2, abs=0.2)
    assert s["rms_error_last_5s_px"] < 0.5
