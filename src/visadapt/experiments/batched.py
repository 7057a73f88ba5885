"""The samples of a map (sweep, envelope) run as batches: many starts in one process, in
lock-step (:func:`visadapt.sim.batch.simulate_batch`).

A map module (:mod:`.sweep`, :mod:`.envelope`) names its items' scenario family
(``family(item)``: the same family means the same arm, law, mode and timing) and gives three
functions: ``blank_row(item)`` (the CSV row before the run), ``prepare(item) -> (scenario,
law, sensors)`` and ``fill_row(row, item, scenario, result)``, which its one-at-a-time path
uses too, so a row is the same whichever path ran it (``wall_time_s`` aside: a batched start's
wall time is its build plus its share of the batch). :func:`batches` cuts the items into
:class:`Batch` tasks of one family each; :func:`run_batch` runs one task (on a local process
or a Dask worker, as :func:`~visadapt.experiments.parallel.map_parallel` sends it). A sample
that fails to build is a row with its status; a batch the simulator refuses (its scenarios do
not share a family, e.g. different timings) runs its samples one at a time.
"""

from __future__ import annotations

import importlib
import time
from dataclasses import dataclass

from ..errors import InputError, Interrupted, ResourceLimit
from ..sim.batch import BatchStart, simulate_batch
from ..sim.batch_plant import ENGINES
from .parallel import map_parallel, raise_if_interrupted
from .scenarios.base import record_scenario, run

__all__ = ["Batch", "batches", "run_batch", "batch_start", "map_batches", "lost_batch",
           "MAX_BATCH_SIZE"]

#: most starts of one batch task (each start holds its whole record in memory)
MAX_BATCH_SIZE = 1000


@dataclass(frozen=True)
class Batch:
    """One task: ``items`` of one family, run by the map module named ``module`` with the
    plant engine ``engine`` (:data:`~visadapt.sim.batch_plant.ENGINES`; plain data: it
    pickles to any worker)."""

    module: str
    items: tuple
    engine: str = "exact"


def batches(module: str, items, size: int, engine: str = "exact") -> list[Batch]:
    """``items`` grouped by ``module.family(item)`` (in order of first appearance) and cut into
    tasks of at most ``size`` items (1 to :data:`MAX_BATCH_SIZE`), each run with ``engine``."""
    if isinstance(size, bool) or not isinstance(size, int) or not 1 <= size <= MAX_BATCH_SIZE:
        raise InputError(f"batch size must be an integer in [1, {MAX_BATCH_SIZE}], got {size!r}")
    if engine not in ENGINES:
        raise InputError(f"batch engine must be one of {ENGINES}, got {engine!r}")
    family = importlib.import_module(module).family
    groups: dict = {}
    for item in items:
        groups.setdefault(family(item), []).append(item)
    return [Batch(module, tuple(g[i:i + size]), engine) for g in groups.values()
            for i in range(0, len(g), size)]


def batch_start(scenario, law: str, sensors=None) -> BatchStart:
    """The :class:`~visadapt.sim.batch.BatchStart` of ``run(scenario, law, sensors=sensors)``
    (:func:`visadapt.experiments.scenarios.base.run`, sampled timing, no servo lag): a fresh
    controller and the scenario's timing, torque limits and loop options."""
    return BatchStart(scenario.robot, scenario.camera, scenario.controller(law),
                      scenario.trajectory, scenario.q0, scenario.dq0, scenario.duration,
                      scenario.control_period, scenario.integrator_step, sensors=sensors,
                      torque_limits=scenario.torque_limits, loop=scenario.loop_options)


def run_batch(batch: Batch) -> list[dict]:
    """The rows of ``batch``'s items, in order; never raises for a sample (a failure is a
    row with its status)."""
    mod = importlib.import_module(batch.module)
    from .sweep import error_status, finish_row

    rows, ready = [], []
    for item in batch.items:
        t0 = time.perf_counter()
        row = mod.blank_row(item)
        rows.append(row)
        try:
            sc, law, sensors = mod.prepare(item)
            ready.append((row, item, sc, law, sensors, time.perf_counter() - t0))
        except Interrupted:
            raise
        except Exception as exc:  # noqa: BLE001 -- a broken sample must not lose the batch
            row["status"] = error_status(exc)
            finish_row(row, t0)
    results = _simulated([r[2:5] for r in ready], batch.engine)
    for (row, item, sc, _law, _sensors, built), res in zip(ready, results, strict=True):
        t0 = time.perf_counter()
        try:
            if isinstance(res, BaseException):
                raise res
            raise_if_interrupted(res)
            record_scenario(res, sc)
            mod.fill_row(row, item, sc, res)
        except Interrupted:
            raise
        except Exception as exc:  # noqa: BLE001
            row["status"] = error_status(exc)
        finish_row(row, t0)
        wall = res.metadata["wall_time_s"] if not isinstance(res, BaseException) else 0.0
        row["wall_time_s"] = built + wall + row["wall_time_s"]
    return rows


def lost_batch(batch: Batch, exc: BaseException) -> list[dict]:
    """The rows of ``batch`` whose task was lost (its worker process crashed)."""
    from .sweep import error_status, finish_row

    mod = importlib.import_module(batch.module)
    rows = [mod.blank_row(item) for item in batch.items]
    for row in rows:
        row["status"] = error_status(exc)
        finish_row(row, time.perf_counter())
    return rows


def map_batches(module: str, items, size: int, workers: int | None, dask_address: str | None,
                report, engine: str = "exact", stop=None) -> list[dict]:
    """The rows of ``items`` (of the map module ``module``) run as :func:`batches` of ``size``
    on local processes or a Dask cluster (:func:`~visadapt.experiments.parallel.map_parallel`,
    ``stop`` as there); ``report(row)`` after each row."""
    tasks = batches(module, items, size, engine)
    try:
        done = map_parallel(run_batch, tasks, workers, dask_address,
                            lambda rows: [report(r) for r in rows], lost_batch, stop)
    except Interrupted as exc:  # the rows done so far, one list, as a map returns them
        exc.rows = [row for rows in exc.rows for row in rows]
        raise
    return [row for rows in done for row in rows]


def _simulated(runs: list, engine: str) -> list:
    """The results of ``runs`` (each ``(scenario, law, sensors)``, fresh controllers): one
    batch, or consecutive smaller ones when their records would not fit in memory together,
    or one at a time when they are not of one family."""
    if not runs:
        return []
    try:
        return simulate_batch([batch_start(*r) for r in runs], engine)
    except ResourceLimit as exc:
        size = min(len(runs) - 1, int(len(runs) * exc.limit / exc.value))
        if size < 1:
            return [_alone(*r) for r in runs]
        return [res for i in range(0, len(runs), size)
                for res in _simulated(runs[i:i + size], engine)]
    except InputError:  # not one family: each alone
        return [_alone(*r) for r in runs]


def _alone(scenario, law: str, sensors):
    """``run(scenario, law, sensors=sensors)``, or the exception it raised."""
    try:
        return run(scenario, law, sensors=sensors)
    except Interrupted:
        raise
    except Exception as exc:  # noqa: BLE001
        return exc
