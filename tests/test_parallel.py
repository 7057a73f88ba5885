"""Maps over many runs (sweep, envelope, compare): a signal stops them and keeps what they did."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys

import pytest

from visadapt.cli.interrupts import SignalGuard, run_map
from visadapt.errors import Interrupted
from visadapt.experiments.parallel import map_parallel, raise_if_interrupted

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_stop_ends_the_map_with_the_rows_done():
    seen = []
    rows = map_parallel(abs, [-1, -2, -3, -4, -5], workers=1, on_result=seen.append,
                        stop=lambda: len(seen) >= 2)
    assert rows == seen == [1, 2]
    assert map_parallel(abs, [-1, -2, -3], workers=1, stop=lambda: False) == [1, 2, 3]


def test_stop_on_local_processes_starts_nothing_new():
    """Two workers, stop after the first row: at most the items already running end, and
    only the collected row is returned."""
    rows = map_parallel(abs, list(range(-40, 0)), workers=2, stop=lambda: True)
    assert len(rows) == 1 and rows[0] in range(1, 41)


def _interrupting(item):
    if item == 3:
        raise Interrupted("SIGTERM")
    return item


def test_an_interruption_is_never_a_row_and_carries_the_rows_done():
    lost = []
    with pytest.raises(Interrupted) as info:
        map_parallel(_interrupting, [1, 2, 3, 4], workers=1,
                     on_error=lambda item, exc: lost.append(item) or -item)
    assert info.value.rows == [1, 2] and lost == []


def test_a_run_the_simulator_stopped_for_a_signal_is_raised():
    class Result:
        status = "aborted: Interrupted: SIGINT received"

    with pytest.raises(Interrupted, match="SIGINT"):
        raise_if_interrupted(Result())
    Result.status = "aborted: joint speed above max_joint_speed"
    raise_if_interrupted(Result())  # any other status is a row


def test_mapping_phase_notes_the_first_signal_and_raises_on_the_second():
    guard = SignalGuard()
    calls = []

    def work(stop):
        for k in range(5):
            calls.append(k)
            if k == 1:
                guard._handler(signal.SIGTERM, None)  # the first: noted
            if stop():
                return list(calls)
        return list(calls)

    assert run_map(guard, work) == [0, 1] and guard.received == "SIGTERM"
    assert guard.exit_code == 128 + int(signal.SIGTERM)

    second = SignalGuard()

    def twice(stop):
        second._handler(signal.SIGTERM, None)
        try:
            second._handler(signal.SIGTERM, None)  # the second: at once
        except Interrupted as exc:
            exc.rows = ["done"]
            raise
        return []

    assert run_map(second, twice) == ["done"] and second.received == "SIGTERM"


@pytest.mark.slow
def test_sigterm_stops_an_envelope_map_and_writes_the_cells_done(tmp_path):
    """SIGTERM once the first cell is done: the map ends after the cell in progress, its
    envelope.csv holds the cells done, one line says so, and the exit code is 143."""
    out = tmp_path / "env"
    env = dict(os.environ, PYTHONPATH=os.path.join(ROOT, "src"), MPLBACKEND="Agg")
    proc = subprocess.Popen([sys.executable, "-m", "visadapt.cli", "envelope", "--robot", "paper_3dof",
                             "--quick", "--controller", "kinematic", "--workers", "1", "--duration", "10",
                             "--out", str(out)], env=env, stderr=subprocess.PIPE, text=True)
    try:
        progress = ""
        while "envelope 1/15" not in progress:
            ch = proc.stderr.read(1)
            assert ch, "the map ended before its first cell: " + progress
            progress += ch
        proc.send_signal(signal.SIGTERM)
        rest = proc.communicate(timeout=300)[1]
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 128 + int(signal.SIGTERM), rest
    with open(out / "envelope.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert 1 <= len(rows) < 15
    assert all(r["status"] and not r["status"].startswith("error") for r in rows)
    assert f"{len(rows)} of 15 cells done, written to" in rest
