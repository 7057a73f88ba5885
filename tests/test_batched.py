"""Maps run as batches (visadapt.experiments.batched): sweep.csv and envelope.csv are the same
batched and one at a time, a sample that fails to build is a row, the tasks keep one family."""

from __future__ import annotations

import csv

import pytest

from visadapt.errors import InputError
from visadapt.experiments import envelope, sweep
from visadapt.experiments.batched import Batch, batches, lost_batch, run_batch


def _csv_without_wall_time(path) -> list[dict]:
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        assert float(r.pop("wall_time_s")) > 0
    return rows


def test_sweep_csv_is_the_same_batched(tmp_path):
    specs = sweep.make_specs("paper_3dof", ["inverse-jacobian"], "robust", 2, 120.0, seed=0,
                             duration=0.5)
    one = sweep.write_csv(sweep.run_sweep(specs, 1, progress=False), str(tmp_path / "one.csv"))
    many = sweep.write_csv(sweep.run_sweep(specs, 1, progress=False, batch=2),
                           str(tmp_path / "many.csv"))
    a, b = _csv_without_wall_time(one), _csv_without_wall_time(many)
    assert a == b and len(a) == 2
    assert len({r["final_error_px"] for r in a}) == 2  # two different runs, not one repeated


def test_envelope_csv_is_the_same_batched(tmp_path):
    cells = envelope.grid("paper_3dof", ["transpose-jacobian"], "robust", quick=True,
                          duration=0.25)
    cells = [cells[1], cells[-1]]  # 15 Hz with 1 px noise; torque limits at 30 %
    one = envelope.write_csv(envelope.run_envelope(cells, 1, progress=False),
                             str(tmp_path / "one.csv"))
    many = envelope.write_csv(envelope.run_envelope(cells, 1, progress=False, batch=3),
                              str(tmp_path / "many.csv"))
    a, b = _csv_without_wall_time(one), _csv_without_wall_time(many)
    assert a == b and len(a) == 2
    assert len({r["max_error_px"] for r in a}) == 2


def test_a_sample_that_fails_to_build_is_a_row_and_the_batch_goes_on(monkeypatch):
    specs = sweep.make_specs("paper_3dof", ["kinematic"], "robust", 2, 10.0, seed=0,
                             duration=0.2)
    real = sweep.build_scenario

    def flaky(spec):
        if spec.sample == 0:
            raise RuntimeError("boom")
        return real(spec)

    monkeypatch.setattr(sweep, "build_scenario", flaky)
    rows = run_batch(Batch(sweep.__name__, tuple(specs)))
    assert rows[0]["status"] == "error: RuntimeError: boom"
    assert rows[1]["status"] == "ok" and rows[1]["wall_time_s"] > 0
    lost = lost_batch(Batch(sweep.__name__, tuple(specs)), OSError("worker died"))
    assert [r["status"] for r in lost] == ["error: OSError: worker died"] * 2


def test_tasks_keep_one_family_and_a_bounded_size():
    specs = sweep.make_specs("paper_3dof", ["kinematic", "inverse-jacobian"], "robust", 5, 10.0,
                             seed=0)
    tasks = batches(sweep.__name__, specs, 2)
    assert [len(t.items) for t in tasks] == [2, 2, 1, 2, 2, 1]
    assert all(len({s.controller for s in t.items}) == 1 for t in tasks)
    assert [s for t in tasks for s in t.items] == specs  # each once, in order within a law
    for bad in (0, 1001, 2.5, True):
        with pytest.raises(InputError, match="batch size must be an integer"):
            batches(sweep.__name__, specs, bad)
    with pytest.raises(InputError, match="batch engine must be one of"):
        batches(sweep.__name__, specs, 2, engine="gpu")


def test_a_batch_too_big_for_memory_runs_in_smaller_batches(monkeypatch):
    import visadapt.sim.batch as sim_batch

    specs = sweep.make_specs("paper_3dof", ["kinematic"], "robust", 2, 10.0, seed=0,
                             duration=0.1)
    sc = sweep.build_scenario(specs[0])
    record = sim_batch.record_bytes(_prepared_record(sc)) / 1e9
    monkeypatch.setattr(sim_batch, "MAX_RECORD_GB", 1.5 * record)  # one start fits, not two
    with pytest.raises(InputError, match=r"records of a batch of 2 starts \[GB\] is .* above"):
        sim_batch.simulate_batch([batched_start(sc), batched_start(sc)])
    calls = []
    plain = sim_batch.simulate_batch
    monkeypatch.setattr("visadapt.experiments.batched.simulate_batch",
                        lambda starts, *a: calls.append(len(starts)) or plain(starts, *a))
    rows = run_batch(Batch(sweep.__name__, tuple(specs)))
    assert calls == [2, 1, 1]  # refused together, then one by one (as batches)
    assert [r["status"] for r in rows] == ["ok", "ok"]
    assert rows[0]["final_error_px"] != rows[1]["final_error_px"]


def batched_start(sc):
    from visadapt.experiments.batched import batch_start

    return batch_start(sc, "kinematic")


def _prepared_record(sc):
    from visadapt.sim.simulate import prepare_run

    s = batched_start(sc)
    return prepare_run(s.robot, s.camera, s.controller, s.trajectory, s.q0, s.dq0, s.duration,
                       s.control_period, s.integrator_step, "sampled", None, s.torque_limits,
                       None, None, s.loop, False)[0].record


def test_the_envelope_command_passes_its_batch_options(monkeypatch, tmp_path):
    import visadapt.cli.envelope as cli_envelope
    from visadapt.cli.main import main

    seen = {}

    class Stop(Exception):
        pass

    def fake(cells, workers, dask, progress=True, batch=1, engine="exact", stop=None):
        seen.update(batch=batch, engine=engine, cells=len(cells), stop=stop is not None and stop())
        raise Stop

    monkeypatch.setattr(cli_envelope, "run_envelope", fake)
    with pytest.raises(Stop):
        main(["envelope", "--robot", "paper_3dof", "--controller", "kinematic", "--quick",
              "--batch", "7", "--batch-engine", "pool", "--quiet", "--out", str(tmp_path)])
    assert seen == {"batch": 7, "engine": "pool", "cells": 15, "stop": False}  # no signal: go on
