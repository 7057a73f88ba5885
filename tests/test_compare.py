"""visadapt compare: same scenario for every method, the outputs, the samples."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from visadapt.cli.main import main
from visadapt.experiments.compare.harness import (
    CaseSpec,
    nominal_scenario,
    run_samples,
    sample_specs,
    settling_time,
    success_rates,
    with_initial_depth,
)
from visadapt.experiments.compare.methods import DEFAULT_METHODS, METHODS, method
from visadapt.experiments.scenarios.paper import paper_scenario


def test_every_default_method_exists_and_builds_on_the_paper_case():
    sc = paper_scenario(duration=1.0)
    for name in DEFAULT_METHODS:
        c = method(name).build(sc)
        assert c.command_kind in ("torque", "velocity")
    assert set(DEFAULT_METHODS) <= set(METHODS)


def test_compare_cli_writes_csv_table_settings_and_figures(tmp_path, capsys):
    out = tmp_path / "cmp"
    names = "kinematic,depth-dividing,depth-dividing-projected,ibvs,broyden"
    rc = main(["compare", "--paper", "--d-c-hat", "-4", "--methods", names, "--duration", "6",
               "--out", str(out)])
    assert rc == 0
    for f in ("compare.csv", "table.md", "settings.json", "errors.png", "depth.png",
              "torques.png"):
        assert (out / f).exists(), f
    with open(out / "compare.csv") as fh:
        rows = {r["method"]: r for r in csv.DictReader(fh)}
    assert set(rows) == set(names.split(","))
    # the paper's central claim, measured by the harness: from z^(0) < 0 the paper's law
    # converges and the depth-dividing law does not (unless projected)
    assert rows["kinematic"]["status"] == "ok" and float(rows["kinematic"]["final_error_px"]) < 2.0
    assert rows["depth-dividing"]["success"] == "False"
    assert float(rows["depth-dividing"]["min_z_hat_m"]) < 0.0
    assert rows["depth-dividing-projected"]["status"] == "ok"
    st = json.loads((out / "settings.json").read_text())
    assert st["mode"] == "paper" and st["d_c_hat"] == -4.0 and st["duration_s"] == 6.0
    assert "z_min" in st["methods"]["depth-dividing-projected"]["assumes"]
    assert st["gains"]["kinematic"]["alpha"] == 10.0
    table = (out / "table.md").read_text()
    assert table.count("\n") == 2 + 5 and "| depth-dividing |" in table
    assert "| kinematic |" in capsys.readouterr().out


def test_compare_rejects_unknown_methods_and_bad_flags(tmp_path, capsys):
    assert main(["compare", "--paper", "--methods", "nope", "--out", str(tmp_path)]) == 2
    assert "valid:" in capsys.readouterr().err
    assert main(["compare", "--robot", "panda", "--d-c-hat", "-4", "--out", str(tmp_path)]) == 2
    assert main(["compare", "--paper", "--samples", "-1", "--out", str(tmp_path)]) == 2


def test_robust_mode_refuses_a_negative_depth_start_on_the_panda_as_the_docs_quote(tmp_path, capsys):
    """The initial estimates must lie in the declared box (a negative depth is outside every
    camera within the tolerances): exit 2, one line, nothing run; docs/comparison.md quotes
    that line."""
    import os

    code = main(["compare", "--robot", "panda", "--z-hat0", "-0.3", "--samples", "1",
                 "--out", str(tmp_path / "o")])
    err = [line for line in capsys.readouterr().err.strip().splitlines() if "error" in line]
    assert code == 2 and len(err) == 1, err
    assert err[0].startswith("visadapt: error: the initial kinematic estimates are outside the "
                             "declared parameter set: a_z[0] = "), err
    with open(os.path.join(os.path.dirname(__file__), "..", "docs", "comparison.md"), encoding="utf-8") as fh:
        assert err[0] in fh.read().splitlines()


def test_the_step_cost_column_times_robust_mode_laws():
    """A robust-mode law's ``step`` needs a start (its thresholds): the step-cost column starts
    it on the run's first state, so the adaptive laws are timed, not left blank."""
    from visadapt.experiments.compare.harness import run_method

    sc = nominal_scenario(CaseSpec(robot="ur5", duration=0.05))
    for law in ("inverse-jacobian", "kinematic"):
        row, _, ctrl = run_method(sc, law)
        assert ctrl.robust is not None and np.isfinite(row["step_cost_us"]) and row["step_cost_us"] > 0, row


def test_initial_depth_is_set_exactly_and_only_the_depth_offset_moves():
    sc = paper_scenario(duration=1.0)
    moved = with_initial_depth(sc, -1.0)
    c = moved.controller("kinematic")
    x0 = sc.camera.project(sc.robot.feature_positions(sc.q0)).ravel()
    xd = sc.trajectory(0.0)
    out = c.step(0.0, q=sc.q0, dq=np.zeros(3), x=x0, dx=np.zeros(2), x_d=xd[0], dx_d=xd[1],
                 ddx_d=xd[2])
    np.testing.assert_allclose(out.z_hat, [-1.0], atol=1e-12)
    changed = np.flatnonzero(moved.a_z_hat0 != sc.a_z_hat0)
    assert [sc.image.names_z[i] for i in changed] == ["d_C"]
    np.testing.assert_array_equal(moved.a_zperp_hat0, sc.a_zperp_hat0)
    # the paper's own -4 m start is this shift
    ref = paper_scenario(duration=1.0, d_c_hat=-4.0)
    z_ref = ref.controller("kinematic").step(0.0, q=sc.q0, dq=np.zeros(3), x=x0, dx=np.zeros(2),
                                             x_d=xd[0], dx_d=xd[1], ddx_d=xd[2]).z_hat
    np.testing.assert_allclose(with_initial_depth(sc, float(z_ref[0])).a_z_hat0, ref.a_z_hat0)


def test_settling_time():
    t = np.arange(6.0)
    assert settling_time(t, np.array([5, 3, 0.5, 2, 0.5, 0.2])) == 4.0
    assert settling_time(t, np.full(6, 0.1)) == 0.0
    assert np.isnan(settling_time(t, np.array([5, 3, 0.5, 0.2, 0.1, 2])))
    assert settling_time(t, np.array([0.1, 0.1, 0.2, np.nan, 0.5, 0.5])) == 4.0  # NaN: unsettled


def test_random_starts_run_every_method_on_each_start():
    base = CaseSpec(robot="paper_3dof", mode="paper", duration=3.0)
    specs = sample_specs(base, 2, 20.0, seed=3)
    assert [s.sample for s in specs] == [0, 1] and len({s.seed for s in specs}) == 2
    rows = run_samples(specs, ["kinematic", "ibvs"], workers=1)
    assert len(rows) == 4 and {r["method"] for r in rows} == {"kinematic", "ibvs"}
    assert all(r["status"] == "ok" for r in rows), [r["status"] for r in rows]
    rates = success_rates(rows)
    assert set(rates) == {"kinematic", "ibvs"} and all(0 <= v <= 1 for v in rates.values())


@pytest.mark.parametrize("robot", ["panda", "ur5"])
def test_four_points_converge_below_one_pixel_with_the_least_squares_reference(robot):
    """A square marker (4 points, 2N = 8 > n) on the Panda (J*^ 8 x 7 of rank 6) and the UR5
    (8 x 6), realizable pose target, robust mode, 20 s: the kinematic scheme with the
    least-squares reference stays below 1 px RMS over the last 5 s."""
    from visadapt.experiments.compare.harness import run_method
    from visadapt.experiments.compare.points import SQUARE_MARKER

    sc = nominal_scenario(CaseSpec(robot=robot, features=SQUARE_MARKER, trajectory="pose"))
    assert sc.robot.n_features == 4 and 2 * sc.robot.n_features > sc.robot.nv
    row = run_method(sc, "kinematic-ls", time_steps=False)[0]
    assert row["status"] == "ok" and row["rms_error_last_5s_px"] < 1.0, row


@pytest.mark.slow
@pytest.mark.parametrize("robot, law", [("panda", "inverse-jacobian-ls"),
                                         ("ur5", "transpose-jacobian-ls")])
def test_four_points_torque_laws_converge_below_one_pixel(robot, law):
    """The torque laws on the same 4-point task (1 kHz sampled loop), with Gamma_d bounded at
    every joint at the task's joint speed (``dynamic_adaptation_gain``)."""
    from visadapt.experiments.compare.harness import run_method
    from visadapt.experiments.compare.points import SQUARE_MARKER

    sc = nominal_scenario(CaseSpec(robot=robot, features=SQUARE_MARKER, trajectory="pose"))
    row = run_method(sc, law, time_steps=False)[0]
    assert row["status"] == "ok" and row["rms_error_last_5s_px"] < 1.0, row


def test_a_pose_target_only_lowers_gamma_d_and_bounds_the_wrist():
    """UR5, square marker: the scaled Gamma_d once had 1.2e6 on a wrist inertia; the scaled
    gain is now bounded at one state per joint at the source (below 1e4 everywhere), and the
    task's own joint speed (a pose target: ``dynamic_adaptation_gain``'s
    ``task_joint_speed``) only lowers it further."""
    import copy

    from visadapt.experiments.compare.points import SQUARE_MARKER, pose_trajectory
    from visadapt.experiments.scenarios.generic import arm_scenario

    spec = CaseSpec(robot="ur5", features=SQUARE_MARKER, trajectory="circle", duration=2.0)
    sc = nominal_scenario(spec)
    traj = pose_trajectory(sc.robot, sc.camera, sc.q0, duration=1.0)
    raw = np.diag(sc.gains.Gamma_d)
    assert raw.max() < 1e4
    gains_of = lambda t: np.diag(arm_scenario(sc.robot, camera=sc.camera, q0=sc.q0,  # noqa: E731
                                              duration=2.0, trajectory=t).gains.Gamma_d)
    bare = copy.copy(traj)
    bare.joint_speed = float("nan")  # the same target, its joint speed not declared
    without = gains_of(bare)
    out = arm_scenario(sc.robot, camera=sc.camera, q0=sc.q0, duration=2.0, trajectory=traj)
    new = np.diag(out.gains.Gamma_d)
    assert np.all(new <= without * (1 + 1e-12)) and np.all(new > 0) and new.max() < 1e4
    assert np.any(new < 0.99 * without)
    tj = np.diag(out.gains_for("transpose-jacobian").Gamma_d)
    assert out.robust.normalised_transpose  # four corners: the Gram-normalised K1, full Gamma_d
    np.testing.assert_array_equal(tj, new)


def test_the_paper_kinematic_law_cannot_run_four_points_on_the_panda():
    """J*^ (8 x 7) is rank deficient: eq. 22's (J*^ J*^T)^-1 does not exist and the paper's
    law blows up at once; the least-squares variant is what runs it (test above)."""
    from visadapt.experiments.compare.harness import run_method
    from visadapt.experiments.compare.points import SQUARE_MARKER

    sc = nominal_scenario(CaseSpec(robot="panda", features=SQUARE_MARKER, trajectory="pose",
                                   duration=2.0))
    row = run_method(sc, "kinematic", time_steps=False)[0]
    assert row["status"].startswith("aborted")


def test_least_squares_reference_is_eq_22_when_j_star_has_full_row_rank():
    """One point on the paper arm: the least-squares laws reproduce the paper's laws (the
    torque form's differentiated reference against eq. 23's closed form)."""
    from visadapt.experiments.compare.harness import run_method

    sc = paper_scenario(duration=3.0)
    for kind in ("kinematic", "inverse-jacobian", "transpose-jacobian"):
        a = run_method(sc, kind, time_steps=False)[1]
        b = run_method(sc, f"{kind}-ls", time_steps=False)[1]
        np.testing.assert_allclose(b.x, a.x, atol=1e-5)
        np.testing.assert_allclose(b.estimates, a.estimates, rtol=1e-4, atol=1e-4)


def test_random_starts_on_a_dask_cluster_match_the_local_run():
    distributed = pytest.importorskip("distributed")
    base = CaseSpec(robot="paper_3dof", mode="paper", duration=2.0)
    specs = sample_specs(base, 2, 10.0, seed=1)
    local = run_samples(specs, ["kinematic"], workers=1)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        remote = run_samples(specs, ["kinematic"], dask_address=cluster.scheduler_address)
    key = lambda r: r["sample"]  # noqa: E731
    for a, b in zip(sorted(local, key=key), sorted(remote, key=key), strict=True):
        assert a["rms_error_last_5s_px"] == b["rms_error_last_5s_px"]
