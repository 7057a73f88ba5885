"""Outputs that never lie (issue 13): atomic, locked, never mixed, interrupts keep the data,
damaged files give typed errors, compact results, Meshcat on 127.0.0.1."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from proc_net import listening

from visadapt import errors as E
from visadapt.cli.main import main
from visadapt.cli.outputs import LOCK, OutputFolder
from visadapt.experiments.scenarios.base import run
from visadapt.experiments.scenarios.paper import paper_scenario
from visadapt.sim import load

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ENV = dict(os.environ, PYTHONPATH=os.path.join(ROOT, "src"), MPLBACKEND="Agg")
CLI = [sys.executable, "-c", "import sys; from visadapt.cli.main import main; sys.exit(main())"]


@pytest.fixture(scope="module")
def short_run():
    return run(paper_scenario(duration=1.0), "kinematic")


# -- result files -------------------------------------------------------------------------------

def test_save_is_atomic_and_consistent(short_run, tmp_path):
    folder = short_run.save(str(tmp_path / "r"))
    assert sorted(os.listdir(folder)) == ["result.npz", "summary.json"]  # no temporary left
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    back = load(folder)
    assert summary["run_id"] == back.metadata["run_id"] and len(summary["run_id"]) == 32
    assert oct(os.stat(os.path.join(folder, "result.npz")).st_mode & 0o777) != "0o600"


def test_compact_round_trip_within_float32(short_run, tmp_path):
    back = load(short_run.save(str(tmp_path / "c"), compact=True))
    for name, arr in short_run.arrays().items():
        got = getattr(back, name)
        assert got.shape == arr.shape and got.dtype.kind == arr.dtype.kind, name
        if arr.dtype.kind == "f":
            np.testing.assert_allclose(got, arr, rtol=2e-7, atol=1e-30, err_msg=name)
        else:
            np.testing.assert_array_equal(got, arr, err_msg=name)
    np.testing.assert_array_equal(back.t, short_run.t)  # time stays exact
    assert back.summary()["status"] == short_run.summary()["status"]


def test_a_saved_non_finite_metadata_value_summarises_after_loading(short_run, tmp_path):
    """A NaN in the metadata is saved as null; the loaded result summarises it as null again
    (the vision runs' ``integrator_step_s`` raised a TypeError here)."""
    res = dataclasses.replace(short_run, metadata={**short_run.metadata,
                                                   "integrator_step_s": float("nan")})
    assert res.summary()["integrator_step_s"] is None
    back = load(res.save(str(tmp_path / "n")))
    assert back.metadata["integrator_step_s"] is None
    got, want = back.summary(), res.summary()
    assert got["integrator_step_s"] is None
    assert got["rms_error_last_5s_px"] == pytest.approx(want["rms_error_last_5s_px"], rel=1e-12)


def test_decimated_save_keeps_times_right(short_run, tmp_path):
    back = load(short_run.save(str(tmp_path / "d"), compact=True, decimate=10))
    assert back.t.size == (short_run.t.size + 9) // 10
    k = back.at(0.5)
    assert back.t[k] == pytest.approx(0.5)
    with pytest.raises(E.InputError, match="decimate"):
        short_run.save(str(tmp_path / "x"), decimate=0)


@pytest.mark.parametrize("damage", ["truncate", "garbage", "empty", "not-ours", "other-summary"])
def test_damaged_result_is_a_typed_error(short_run, tmp_path, damage):
    folder = short_run.save(str(tmp_path / "r"), compact=True)
    npz = os.path.join(folder, "result.npz")
    data = open(npz, "rb").read()
    if damage == "truncate":
        open(npz, "wb").write(data[: len(data) // 2])
    elif damage == "garbage":
        open(npz, "wb").write(os.urandom(1000))
    elif damage == "empty":
        open(npz, "wb").close()
    elif damage == "not-ours":
        np.savez(npz, q=np.zeros(3))
    else:  # a summary.json of another run beside the npz (a kill between the two renames)
        other = short_run.save(str(tmp_path / "other"))
        os.replace(os.path.join(other, "summary.json"), os.path.join(folder, "summary.json"))
    with pytest.raises(E.ResultFileDamaged, match="damaged result"):
        load(folder)


@pytest.mark.slow
def test_panda_20s_result_is_at_most_5_mb(tmp_path):
    rc = main(["run", "--robot", "panda", "--controller", "inverse-jacobian", "--duration", "20",
               "--out", str(tmp_path / "p"), "--quiet", "--no-plots"])
    assert rc == 0
    size = os.path.getsize(tmp_path / "p" / "inverse-jacobian" / "result.npz")
    assert size <= 5e6, size
    assert load(str(tmp_path / "p" / "inverse-jacobian")).t.size == 20001


def test_summary_status_degraded_when_flagged(short_run):
    s = short_run.summary()
    assert s["status"] == "ok"
    flagged = run(paper_scenario(duration=1.0), "kinematic")
    flagged.joint_limit_violation[:5] = True
    assert flagged.summary()["status"] == "degraded: 5 joint-limit violations"
    flagged.damped[:] = True
    assert "damped steps (100 %)" in flagged.outcome()


# -- output folders -----------------------------------------------------------------------------

def test_out_is_a_file_or_inside_a_file(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(E.OutputError, match="is a file"):
        OutputFolder(str(f)).__enter__()
    with pytest.raises(E.OutputError, match="lies inside .* which is a file"):
        OutputFolder(str(f / "sub")).__enter__()
    with pytest.raises(E.OutputError, match="must be a folder path"):
        OutputFolder(5)


def test_read_only_out(tmp_path, monkeypatch):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    if os.geteuid() == 0:  # root passes permission bits: deny them where the check asks (os.access)
        real = os.access
        monkeypatch.setattr(os, "access", lambda p, mode, **kw: False
                            if os.path.abspath(p).startswith(str(ro)) else real(p, mode, **kw))
    with pytest.raises(E.OutputError, match="not writable"):
        OutputFolder(str(ro / "x")).__enter__()


def _fake_run(out, command="paper", law="kinematic", marker="old"):
    """A finished visadapt run of ``command`` in ``out`` (its summary says ``marker``)."""
    with OutputFolder(str(out), command=command) as o:
        os.makedirs(o.sub(law))
        with open(os.path.join(o.sub(law), "summary.json"), "w") as fh:
            fh.write(json.dumps({"marker": marker}))
        with open(o.sub("comparison.png"), "wb") as fh:
            fh.write(b"png")


def _marker(out, law="kinematic"):
    return json.loads((out / law / "summary.json").read_text())["marker"]


def test_rerun_of_the_same_command_replaces_the_previous_run(tmp_path, capsys):
    out = tmp_path / "o"
    _fake_run(out, marker="first")
    for n in ("second", "third"):  # rerun twice: each replaces the one before, nothing mixes
        _fake_run(out, law="inverse-jacobian", marker=n)
        assert sorted(os.listdir(out)) == ["comparison.png", "inverse-jacobian", "run.json"]
        assert _marker(out, "inverse-jacobian") == n
        manifest = json.loads((out / "run.json").read_text())
        assert manifest["status"] == "finished" and manifest["command"] == "paper"
        assert manifest["replaced"]["command"] == "paper"
        assert manifest["replaced"]["status"] == "finished"
        assert "replacing the previous 'visadapt paper' run" in capsys.readouterr().err
    assert sorted(os.listdir(tmp_path)) == ["o"]  # no staging folder left behind
    assert not (out / LOCK).exists()


def test_rerun_keeps_the_old_result_readable_until_complete(tmp_path):
    out = tmp_path / "o"
    _fake_run(out, marker="old")
    with OutputFolder(str(out), command="paper") as o:
        assert o.staged and not o.sub("x").startswith(str(out) + os.sep)
        os.makedirs(o.sub("kinematic"))
        assert _marker(out) == "old"  # while the new run is written
        assert json.loads((out / "run.json").read_text())["status"] == "finished"
        assert (out / LOCK).exists()  # still locked against a second writer
        (out / "kinematic" / "summary.json").read_text()
    assert not (out / "kinematic" / "summary.json").exists()  # the new run has no summary


@pytest.mark.parametrize("exc, kept", [(E.Interrupted("SIGINT"), True), (RuntimeError("x"), False)])
def test_interrupted_or_failed_rerun_leaves_the_old_result(tmp_path, capsys, exc, kept):
    out = tmp_path / "o"
    _fake_run(out, marker="old")
    capsys.readouterr()
    with pytest.raises(type(exc)):
        with OutputFolder(str(out), command="paper") as o:
            os.makedirs(o.sub("kinematic"))
            with open(os.path.join(o.sub("kinematic"), "summary.json"), "w") as fh:
                fh.write('{"marker": "new"}')
            raise exc
    assert _marker(out) == "old" and json.loads((out / "run.json").read_text())["status"] == "finished"
    assert not (out / LOCK).exists()
    partial = tmp_path / ".o.visadapt-interrupted"
    assert partial.exists() == kept and "is unchanged" in capsys.readouterr().err
    if kept:
        assert _marker(partial) == "new"
        assert json.loads((partial / "run.json").read_text())["status"] == "interrupted"
    assert sorted(os.listdir(tmp_path)) == sorted(["o"] + ([partial.name] if kept else []))


def test_foreign_files_and_another_command_are_refused(tmp_path):
    out = tmp_path / "o"
    _fake_run(out, command="run", marker="run")
    with pytest.raises(E.OutputError, match="holds a 'visadapt run' run, not a 'visadapt paper' "
                                            "run: choose another --out, or add --overwrite"):
        OutputFolder(str(out), command="paper").__enter__()
    assert _marker(out) == "run" and not (out / LOCK).exists()
    with OutputFolder(str(out), overwrite=True, command="paper"):  # --overwrite: replaces it
        pass
    assert sorted(os.listdir(out)) == ["run.json"]
    with pytest.raises(E.OutputError, match="holds a 'visadapt paper' run"):
        OutputFolder(str(out), command="run").__enter__()
    (out / "notes.txt").write_text("mine")
    for overwrite in (False, True):  # files visadapt did not write: refused, even with --overwrite
        with pytest.raises(E.OutputError, match="did not write.*notes.txt"):
            OutputFolder(str(out), overwrite=overwrite, command="run").__enter__()
    assert (out / "notes.txt").read_text() == "mine"


def test_results_without_run_json_need_overwrite(tmp_path):
    out = tmp_path / "o" / "kinematic"
    out.mkdir(parents=True)
    (out / "summary.json").write_text("{}")
    with pytest.raises(E.OutputError, match="without a run.json.*--overwrite"):
        OutputFolder(str(out.parent), command="paper").__enter__()
    with OutputFolder(str(out.parent), overwrite=True, command="paper"):
        pass
    assert sorted(os.listdir(out.parent)) == ["run.json"]


def test_lock_refuses_a_live_run_and_takes_over_a_dead_one(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (out / LOCK).write_text(str(os.getppid()))  # a live process
    with pytest.raises(E.OutputError, match=r"another visadapt run \(pid \d+\) is writing"):
        OutputFolder(str(out)).__enter__()
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (out / LOCK).write_text(str(dead.pid))
    with OutputFolder(str(out)):
        assert (out / LOCK).read_text() == str(os.getpid())
    assert not (out / LOCK).exists()


def test_bad_out_fails_before_any_simulation(tmp_path, capsys, monkeypatch):
    import visadapt.cli.main as cli_main

    ran = []
    monkeypatch.setattr(cli_main, "run_and_report", lambda *a, **k: ran.append(a))
    f = tmp_path / "file"
    f.write_text("x")
    rc = main(["paper", "--duration", "30", "--out", str(f), "--quiet", "--no-plots"])
    err = capsys.readouterr()
    assert rc == 2 and "is a file" in err.err and "controller" not in err.out
    assert ran == []  # refused before the runs start


@pytest.mark.parametrize("argv, message", [
    (["paper", "--duration", "0"], "must be > 0.0"),
    (["paper", "--duration", "nan"], "finite"),
    (["run", "--robot", "ur5", "--seed", "-1"], "must be >= 0"),
    (["run", "--robot", "ur5", "--sensor-seed", "x"], "expected an integer"),
    (["run", "--robot", "ur5", "--decimate", "0"], "must be >= 1"),
])
def test_bad_flags_are_clean_errors(argv, message, capsys):
    rc = main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("visadapt: error: ") and message in err[0]


def test_huge_duration_refused_before_allocating(tmp_path, capsys):
    rc = main(["run", "--robot", "paper_3dof", "--duration", "1e9", "--out", str(tmp_path / "o"),
               "--quiet", "--no-plots"])
    assert rc == 2 and "above the limit" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


# -- signals and concurrency (subprocesses) --------------------------------------------------------

def _start(out, *extra):
    proc = subprocess.Popen([*CLI, "paper", "--controller", "inverse-jacobian", "--duration", "3000",
                             "--out", str(out), "--no-plots", *extra], env=ENV, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    deadline, seen = time.time() + 120, ""
    while time.time() < deadline:  # the progress bar shows the simulation is running
        seen += proc.stderr.read(1)  # one character at a time: the word can't straddle two reads
        if "simulate" in seen[-len("simulate"):]:
            return proc
        if proc.poll() is not None:
            break
    proc.kill()
    raise AssertionError("the run did not start")


def _pause(proc):
    """Stop the run where it is (SIGSTOP): a 3000 s run may finish in ~30 s, and under load the
    checks between start and signal could outlast it."""
    assert proc.poll() is None, "the run ended before the test could signal it"
    proc.send_signal(signal.SIGSTOP)


def _resume(proc, sig):
    """Deliver ``sig`` to the stopped run, then let it continue: it acts on the signal in the
    middle of its simulation."""
    proc.send_signal(sig)
    proc.send_signal(signal.SIGCONT)


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_saves_the_partial_result_and_exits_non_zero(tmp_path, sig):
    out = tmp_path / "o"
    proc = _start(out)
    try:
        time.sleep(1.0)
        _pause(proc)  # mid-simulation, however slow the machine: the signal below lands there
        second = subprocess.run([*CLI, "paper", "--duration", "1", "--out", str(out), "--quiet",
                                 "--no-plots", "--overwrite"], env=ENV, capture_output=True, text=True,
                                timeout=120)
        assert second.returncode == 2 and "another visadapt run" in second.stderr
        _resume(proc, sig)
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 128 + int(sig)
    s = json.loads((out / "inverse-jacobian" / "summary.json").read_text())
    assert s["status"].startswith(f"interrupted: {signal.Signals(sig).name} at t = ")
    back = load(str(out / "inverse-jacobian"))
    assert back.status == s["status"] and 0 < back.t.size < 600_001
    assert np.all(np.isfinite(back.q))
    assert json.loads((out / "run.json").read_text())["status"] == "interrupted"
    assert not (out / LOCK).exists()


@pytest.mark.slow
def test_interrupted_rerun_keeps_the_old_result_readable(tmp_path):
    out = tmp_path / "o"
    assert main(["paper", "--controller", "inverse-jacobian", "--duration", "1", "--no-plots",
                 "--quiet", "--out", str(out)]) == 0
    old = json.loads((out / "inverse-jacobian" / "summary.json").read_text())
    proc = _start(out)  # a rerun of the same command: no --overwrite needed
    try:
        time.sleep(1.0)
        _pause(proc)
        assert json.loads((out / "inverse-jacobian" / "summary.json").read_text()) == old
        assert load(str(out / "inverse-jacobian")).status == "ok"  # readable while it runs
        _resume(proc, signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130
    assert json.loads((out / "inverse-jacobian" / "summary.json").read_text()) == old
    assert json.loads((out / "run.json").read_text())["status"] == "finished"
    kept = tmp_path / ".o.visadapt-interrupted"
    assert f"the previous run in {out} is unchanged" in err and str(kept) in err
    assert load(str(kept / "inverse-jacobian")).status.startswith("interrupted: SIGINT at t = ")
    assert not (out / LOCK).exists() and sorted(os.listdir(tmp_path)) == [kept.name, "o"]


# -- meshcat ------------------------------------------------------------------------------------

@pytest.mark.skipif(not os.path.exists("/proc/net/tcp"), reason="needs Linux /proc")
def test_meshcat_server_listens_on_loopback_only():
    pytest.importorskip("meshcat")
    from visadapt.viz import server

    proc, zmq_url = server.start_server()
    try:
        import meshcat

        window = meshcat.Visualizer(zmq_url=zmq_url).window
        port = int(window.web_url.rsplit(":", 1)[1].split("/")[0])
        window.zmq_socket.close(linger=0)
        addrs = list(listening(port).values())
        assert addrs and all(a == "0100007F" for a in addrs), addrs  # 127.0.0.1, nothing else
    finally:
        server.stop_server(proc)
    assert proc.poll() is not None


def _children(pid: int) -> list[int]:
    kids = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    if int(f.read().rsplit(")", 1)[1].split()[1]) == pid:
                        kids.append(int(entry))
            except OSError:
                continue
    return kids


@pytest.mark.slow
@pytest.mark.skipif(not os.path.exists("/proc/net/tcp"), reason="needs Linux /proc")
@pytest.mark.parametrize("delay", [0.0, 0.15, 0.3, 0.6])
def test_sigterm_stops_the_live_meshcat_server(tmp_path, delay):
    """SIGTERM at any moment of the live viewer (scene being sent: imports of trimesh, ZMQ
    requests; or waiting for the user) exits 143 and leaves no server behind. Before the scene
    set-up held signals back, a signal inside trimesh's import was swallowed (the run hung), or
    surfaced as a TypeError traceback, or crashed the interpreter at exit (-11)."""
    pytest.importorskip("meshcat")
    proc = subprocess.Popen([*CLI, "run", "--robot", "paper_3dof", "--duration", "0.5", "--out",
                             str(tmp_path / "o"), "--quiet", "--no-plots", "--meshcat"], env=ENV,
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.time() + 120
        line = ""
        while "meshcat viewer at" not in line and time.time() < deadline and proc.poll() is None:
            line = proc.stdout.readline()
        assert "http://127.0.0.1:" in line, line
        port = int(line.rsplit(":", 1)[1].split("/")[0])
        servers = _children(proc.pid)
        sockets = listening(port)
        assert servers and list(sockets.values()) == ["0100007F"]
        time.sleep(delay)
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 128 + int(signal.SIGTERM)
    time.sleep(0.5)
    assert not [p for p in servers if os.path.exists(f"/proc/{p}")]
    assert not set(sockets) & set(listening(port)), "the server's socket is still listening"
