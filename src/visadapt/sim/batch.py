"""Many starts of one scenario family simulated together, in lock-step.

A batch is B runs of :func:`~visadapt.sim.simulate` (sampled mode) that share the arm's
size, the controller's command kind and the timing, and differ in anything else: the start
configuration, the target, the estimates' initial errors, the sensor seed, the controller
itself. Each start is assembled exactly as its single run (:func:`~visadapt.sim.simulate.prepare_run`)
and keeps its own parts: its law and state, camera sensor, guard, recorder and result. At
every control instant each live start runs the single run's own phases (measure, check,
control, hold, adapt: :func:`~visadapt.sim.loop.sampled_instants`, the same code), then the
plants of all live starts advance over the period together
(:class:`~visadapt.sim.batch_plant.TorqueBatch`: each plant's own RK4 of Pinocchio's ABA, or
one compiled RK4 stage over all starts with ``abaInParallel`` over a ``ModelPool`` with
``engine="pool"``).
A start that leaves its bounds stops alone with its ``"aborted: ..."`` status, the others go
on; a start whose run raises returns that exception in its place.

With ``engine="exact"`` (the default) every start's result equals its single run's bit for
bit (the law is the same code on the same values and the RK4 is the same arithmetic);
``engine="pool"`` differs from it by rounding (:mod:`visadapt.sim.batch_plant`).

What does not fit a batch runs alone: the continuous mode (the law is evaluated inside every
RK4 stage), and plants other than the Pinocchio torque plant of a vector-space arm (velocity
servos, MuJoCo, a real arm) are advanced one by one inside the lock-step loop.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import InputError, Interrupted, ResourceLimit
from ..runtime.guard import Abort
from ..runtime.result import SimulationResult
from .batch_plant import TorqueBatch, batchable
from .loop import aborted, sampled_instants
from .sensors import SensorModel
from .simulate import Bounds, finish_run, prepare_run

__all__ = ["BatchStart", "simulate_batch", "record_bytes", "MAX_BATCH", "MAX_RECORD_GB"]

#: most starts in one batch
MAX_BATCH = 100_000
#: most memory the records of one batch may take [GB] (:func:`simulate_batch`)
MAX_RECORD_GB = 2.0


@dataclass(frozen=True)
class BatchStart:
    """One start of a batch: the arguments of :func:`~visadapt.sim.simulate` (same meaning and
    units; the mode is ``"sampled"``). ``duration``, ``control_period`` and
    ``integrator_step`` [s] must be the same for every start of a batch."""

    robot: object
    camera: object
    controller: object
    trajectory: object
    q0: object
    dq0: object = None
    duration: float = 30.0
    control_period: float = 0.005
    integrator_step: float = 0.001
    sensors: SensorModel | None = None
    torque_limits: object = None
    bounds: Bounds | None = None
    plant: object = None
    loop: object = None


@dataclass
class _Member:
    """One start of a running batch: its loop, its law's state box, its instants, its end."""

    loop: object
    box: list
    instants: object
    start: tuple
    case: tuple
    wall: float = 0.0
    status: str | None = None
    error: BaseException | None = None


def simulate_batch(starts: Sequence[BatchStart], engine: str = "exact", threads: int = 1,
                   max_record_gb: float | None = None) -> list[SimulationResult | BaseException]:
    """Simulate every start of ``starts`` in lock-step (module doc).

    Args:
        starts: the starts (1 to :data:`MAX_BATCH` :class:`BatchStart`), one scenario
            family: the same timing, command kind and arm size.
        engine: ``"exact"`` (bit-identical to single runs) or ``"pool"`` (``abaInParallel``;
            equal to rounding; one true arm for every start).
        threads: OpenMP threads of the ``"pool"`` engine.
        max_record_gb: most memory the starts' records may take together [GB] (default
            :data:`MAX_RECORD_GB`; each start records its whole run, allocated at its start:
            a 20 s Panda run at 1 kHz takes about 41 MB).

    Returns:
        One entry per start, in order: its :class:`SimulationResult` (``wall_time_s`` [s] is the
        time spent on that start: its own phases plus its share of the batched plant), or
        the exception its run raised (the other starts are not affected).

    Raises:
        ResourceLimit: the records would take more than ``max_record_gb`` (checked on the
            first start, before the others are allocated).
        InputError: an empty or oversized batch, a start that is not a :class:`BatchStart`,
            starts of different families (timing, command kind, arm size), or any argument
            :func:`~visadapt.sim.simulate` would refuse (naming the start).
    """
    starts = _checked(starts)
    first = _prepare(0, starts[0])
    limit = MAX_RECORD_GB if max_record_gb is None else float(max_record_gb)
    need = record_bytes(first.loop.record) * len(starts) / 1e9
    if need > limit:
        raise ResourceLimit(f"the records of a batch of {len(starts)} starts [GB]",
                            float(f"{need:.4g}"), float(f"{limit:.4g}"),
                            "simulate fewer starts together (a smaller --batch)")
    members = [first] + [_prepare(i, s) for i, s in enumerate(starts) if i > 0]
    _same_family(members)
    batched = [i for i, m in enumerate(members) if batchable(m.loop.plant)]
    together = TorqueBatch([members[i].loop.plant for i in batched], engine, threads)
    row_of = {i: r for r, i in enumerate(batched)}
    period = members[0].loop.period
    live = list(range(len(members)))
    clock = time.perf_counter
    with np.errstate(all="ignore"):
        while live:
            moving = [i for i in live if _instant(members[i], clock)]
            rows = [row_of[i] for i in moving if i in row_of]
            t0 = clock()
            together.advance(rows, period)
            share = (clock() - t0) / max(len(rows), 1)  # each batched start's part
            for i in moving:
                m = members[i]
                if i in row_of:
                    m.wall += share
                    continue
                t1 = clock()
                m.loop.plant.advance(period)  # a plant that does not batch: alone
                m.wall += clock() - t1
            live = moving
    return [_outcome(m) for m in members]


def record_bytes(record) -> int:
    """Bytes of the arrays of a :class:`~visadapt.runtime.recorder.Recorder`."""
    return sum(v.nbytes for v in vars(record).values() if isinstance(v, np.ndarray))


def _checked(starts) -> list[BatchStart]:
    """``starts`` as a list, checked for size and type."""
    if isinstance(starts, BatchStart) or not isinstance(starts, Sequence):
        raise InputError("a batch is a sequence of BatchStart, got "
                         f"{type(starts).__name__}")
    starts = list(starts)
    if not starts:
        raise InputError("a batch needs at least one start (got an empty sequence)")
    if len(starts) > MAX_BATCH:
        raise InputError(f"a batch holds at most {MAX_BATCH} starts, got {len(starts)}")
    for i, s in enumerate(starts):
        if not isinstance(s, BatchStart):
            raise InputError(f"batch start {i} must be a BatchStart, got {type(s).__name__}")
    return starts


def _prepare(i: int, s: BatchStart) -> _Member:
    """Start ``i`` assembled as its single run would be (its errors name it)."""
    try:
        loop, state0, start = prepare_run(s.robot, s.camera, s.controller, s.trajectory, s.q0,
                                          s.dq0, s.duration, s.control_period,
                                          s.integrator_step, "sampled", s.sensors,
                                          s.torque_limits, s.bounds, s.plant, s.loop, False)
    except InputError as exc:
        raise InputError(f"batch start {i}: {exc}") from None
    box = [state0]
    return _Member(loop, box, sampled_instants(loop, box), start,
                   (s.robot, s.camera, s.trajectory, "sampled"))


def _same_family(members: list[_Member]) -> None:
    """Refuse starts that cannot advance in lock-step with start 0 (one line naming what
    differs)."""
    ref = members[0].loop
    want = {"control period [s]": ref.period, "integrator step [s]": ref.integrator_step,
            "control periods": ref.n_periods, "command kind": ref.plant.kind,
            "arm nq": ref.plant.model.nq, "arm nv": ref.plant.model.nv}
    for i, m in enumerate(members[1:], start=1):
        lp = m.loop
        got = {"control period [s]": lp.period, "integrator step [s]": lp.integrator_step,
               "control periods": lp.n_periods, "command kind": lp.plant.kind,
               "arm nq": lp.plant.model.nq, "arm nv": lp.plant.model.nv}
        for key, value in want.items():
            if got[key] != value:
                raise InputError(f"batch start {i} is of another scenario family: {key} "
                                 f"{got[key]!r}, start 0 has {value!r} (one batch runs one "
                                 "timing, command kind and arm size)")


def _instant(m: _Member, clock) -> bool:
    """Run ``m``'s next control instant; whether its plant must now advance (False: it
    ended, with its status or its error set)."""
    t0 = clock()
    try:
        next(m.instants)
        return True
    except StopIteration:
        m.status = "ok"
    except Abort as ab:
        m.status = aborted(m.loop, m.box, ab)
    except Interrupted:  # a signal stops the whole batch, not one start
        raise
    except Exception as exc:  # noqa: BLE001 -- one start's failure must not stop the batch
        m.error = exc
    finally:
        m.wall += clock() - t0
    return False


def _outcome(m: _Member) -> SimulationResult | BaseException:
    """The result of the ended start ``m`` (or its error)."""
    if m.error is not None:
        return m.error
    return finish_run(m.loop, m.case, m.start, m.status, m.wall, m.box[0])
