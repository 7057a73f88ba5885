"""Exit codes that tell the truth (visadapt.cli.outcome): 0 converged, 2 bad input, 3 degraded,
4 aborted, 5 a sweep/envelope/compare run lost to an error, 128 + signal interrupted; and
non-finite flags are one-line errors at parse time."""

from __future__ import annotations

import json
import os

import pytest

from visadapt.cli import outcome
from visadapt.cli.main import build_parser, main


@pytest.mark.parametrize("status, code", [
    ("ok", 0),
    ("degraded: 2 torque-saturation steps", 3),
    ("aborted: joint speed 100 rad/s above max_joint_speed 50 at t = 0.6750 s", 4),
    ("error: RuntimeError: x", 5),
    ("something new", 5),
    ("interrupted: SIGINT at t = 1.0000 s", 130),
    ("interrupted: SIGTERM at t = 1.0000 s", 143),
])
def test_status_codes(status, code):
    assert outcome.status_code(status) == code


def test_the_worst_law_decides():
    assert outcome.exit_code([]) == 0
    assert outcome.exit_code(["ok", "degraded: x", "ok"]) == 3
    assert outcome.exit_code(["degraded: x", "aborted: y", "ok"]) == 4
    assert outcome.exit_code(["aborted: y", "interrupted: SIGTERM at t = 1 s"]) == 143
    assert outcome.batch_exit_code(["ok", "aborted: y", "degraded: x"]) == 0  # data, not loss
    assert outcome.batch_exit_code(["ok", "error: ValueError: z"]) == 5


def test_codes_avoid_the_shell_and_python_codes():
    codes = {outcome.OK, outcome.USAGE, outcome.DEGRADED, outcome.ABORTED, outcome.LOST}
    assert len(codes) == 5 and 1 not in codes and not codes & set(range(126, 256))
    assert outcome.signal_code("SIGINT") == 130 and outcome.signal_code("SIGTERM") == 143


def test_epilog_documents_every_code(capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args(["--help"])
    text = capsys.readouterr().out
    for code in ("0 ", "2 ", "3 ", "4 ", "5 ", "130", "143"):
        assert f"\n  {code}" in text


def _paper(tmp_path, *argv):
    out = tmp_path / "o"
    rc = main(["paper", "--duration", "1", "--no-plots", "--quiet", "--out", str(out), *argv])
    return rc, json.loads((out / "run.json").read_text())


def test_converged_paper_run_exits_0(tmp_path):
    rc, manifest = _paper(tmp_path, "--controller", "kinematic")
    assert rc == 0 and manifest["exit_code"] == 0 and manifest["laws"] == {"kinematic": "ok"}


def test_degraded_run_exits_3(tmp_path):
    rc, manifest = _paper(tmp_path, "--controller", "transpose-jacobian", "--torque-scale", "0.05")
    assert rc == 3 and manifest["laws"]["transpose-jacobian"].startswith("degraded: ")
    assert manifest["status"] == "finished" and manifest["exit_code"] == 3


def test_aborted_run_exits_4(tmp_path):
    rc, manifest = _paper(tmp_path, "--controller", "inverse-jacobian", "--d-c-hat", "-8",
                          "--duration", "2")
    assert rc == 4 and manifest["laws"]["inverse-jacobian"].startswith("aborted: ")


def test_run_command_exits_with_the_worst_law(tmp_path):
    out = tmp_path / "o"
    rc = main(["run", "--robot", "paper_3dof", "--duration", "0.5", "--no-plots", "--quiet",
               "--out", str(out)])
    laws = json.loads((out / "run.json").read_text())["laws"]
    assert sorted(laws) == ["inverse-jacobian", "kinematic", "transpose-jacobian"]
    assert rc == outcome.exit_code(laws.values()) == 0


# -- sweep, envelope, compare: a lost run is non-zero, a non-converged one is data -------------

def test_sweep_exits_5_only_when_a_sample_is_lost(tmp_path, monkeypatch, capsys):
    from visadapt.experiments import sweep

    argv = ["sweep", "--robot", "paper_3dof", "--controller", "kinematic", "--samples", "2",
            "--duration", "1", "--workers", "1", "--quiet", "--out", str(tmp_path / "s")]
    assert main(argv) == 0  # 1 s runs do not converge below 1 px: that is the sweep's data
    rows = sweep.read_csv(str(tmp_path / "s" / "sweep.csv"))
    assert len(rows) == 2 and not all(r["converged"] for r in rows)
    real = sweep.build_scenario

    def flaky(spec):
        if spec.sample == 1:
            raise RuntimeError("boom")
        return real(spec)

    monkeypatch.setattr(sweep, "build_scenario", flaky)
    capsys.readouterr()
    assert main(argv) == 5
    assert "1 of 2 samples lost to an error" in capsys.readouterr().err
    rows = sweep.read_csv(str(tmp_path / "s" / "sweep.csv"))
    assert sorted(r["status"] for r in rows)[0] == "error: RuntimeError: boom"


def test_a_crashed_worker_is_a_lost_row_not_a_lost_sweep():
    from visadapt.experiments.parallel import map_parallel

    rows = map_parallel(os._exit, [3, 3], workers=2,
                        on_error=lambda item, exc: {"item": item, "status": f"error: {type(exc).__name__}"})
    assert [r["status"] for r in rows] == ["error: BrokenProcessPool"] * 2


def test_envelope_exits_5_only_when_a_cell_is_lost(tmp_path, monkeypatch):
    from visadapt.experiments import envelope

    def fake(cell, lose=False):
        row = envelope.blank_row(cell)
        row.update(status="error: RuntimeError: x" if lose else "aborted: y at t = 1 s",
                   rms_error_last_5s_px=float("nan"), wall_time_s=0.0)
        return row

    argv = ["envelope", "--robot", "paper_3dof", "--controller", "kinematic", "--quick",
            "--workers", "1", "--quiet", "--out", str(tmp_path / "e")]
    monkeypatch.setattr(envelope, "run_cell", fake)
    assert main(argv) == 0  # every cell aborted: the map says so, the command ran
    monkeypatch.setattr(envelope, "run_cell",
                        lambda c: fake(c, lose=c.camera_hz == 15.0 and c.row == "grid"))
    assert main(argv) == 5


def test_compare_exits_5_only_when_a_run_is_lost(tmp_path, monkeypatch, capsys):
    from visadapt.experiments.compare import harness

    argv = ["compare", "--paper", "--methods", "kinematic,transpose-jacobian", "--duration", "1",
            "--no-plots", "--out", str(tmp_path / "c")]
    assert main(argv) == 0
    real = harness.run_method

    def flaky(sc, name, *a, **kw):
        if name == "kinematic":
            raise RuntimeError("boom")
        return real(sc, name, *a, **kw)

    monkeypatch.setattr(harness, "run_method", flaky)
    capsys.readouterr()
    assert main(argv) == 5
    assert "1 of 2 runs lost to an error" in capsys.readouterr().err
    assert "error: RuntimeError: boom" in (tmp_path / "c" / "compare.csv").read_text()


# -- non-finite flags: one typed line at parse time, never a traceback -------------------------

@pytest.mark.parametrize("argv", [
    ["sweep", "--robot", "paper_3dof", "--max-initial-error", "inf"],
    ["sweep", "--robot", "paper_3dof", "--max-initial-error", "nan"],
    ["sweep", "--robot", "paper_3dof", "--duration", "inf"],
    ["sweep", "--robot", "paper_3dof", "--samples", "0"],
    ["sweep", "--robot", "paper_3dof", "--workers", "0"],
    ["envelope", "--robot", "paper_3dof", "--duration", "nan"],
    ["envelope", "--robot", "paper_3dof", "--seed", "-1"],
    ["compare", "--paper", "--z-hat0", "inf"],
    ["compare", "--paper", "--d-c-hat", "nan"],
    ["compare", "--paper", "--samples", "1", "--max-initial-error", "inf"],
    ["compare", "--paper", "--duration", "inf"],
    ["run", "--robot", "panda", "--vision", "aruco", "--image-noise", "nan"],
    ["run", "--robot", "panda", "--vision", "aruco", "--marker-side", "inf"],
    ["run", "--robot", "paper_3dof", "--latency-frames", "-1"],
    ["paper", "--latency-frames", "100000000000"],
])
def test_non_finite_or_out_of_range_flags_are_one_line(argv, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"visadapt: error: {argv[0]}: argument {argv[-2]}: ")
