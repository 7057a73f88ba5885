"""Run methods side by side on one scenario (and on seeded random starts) and measure them.

Every method runs on the same scenario object: the same arm, camera, target, initial
estimates, timing, plant, sensors and bounds (:func:`visadapt.experiments.scenarios.base.run`'s
simulator); only the controller differs. Metrics per run (:func:`metrics`):

* the task's initial error |x(q0) - x_d(0)| before robust mode's blend, and the error at
  t = 0 (after it) [px];
* final error, RMS over the last 5 s, max error [px] (``SimulationResult.summary``);
* peak torque: max |tau_i| over joints and time [N m] (NaN for velocity commands);
* settling time: the first instant after which |Delta x| / sqrt(N) (the error per feature
  point, N points) stays below :data:`SETTLED_PX` [s];
* success: the run ended "ok" with an RMS per feature point over the last 5 s at or below
  :data:`SETTLED_PX` (:func:`visadapt.runtime.convergence.converged`, without noise allowance);
* step cost: median wall time of the public ``step`` over recorded states [us].

Random starts reuse :func:`visadapt.experiments.sweep.build_scenario` (start configuration solved on the
true camera for a given initial image error, seeded wrong estimates) and run on local
processes or a Dask cluster, one task per start with every method in it.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from ...errors import InputError, Interrupted
from ...model.robot import load_robot
from ...runtime.convergence import converged, convergence_limit_px
from ...runtime.options import LoopOptions
from ...sim import simulate
from ..baselines.base import ImageModel
from ..parallel import map_parallel, raise_if_interrupted
from ..scenarios.base import record_scenario
from ..scenarios.generic import arm_scenario
from ..scenarios.paper import D_C_HAT, paper_scenario
from ..scenarios.start_pose import home_configuration
from ..sweep import SampleSpec, build_scenario
from .methods import method
from .points import pose_trajectory

#: the per-point mark [px] of settling and success (:mod:`visadapt.runtime.convergence`)
SETTLED_PX = convergence_limit_px(0.0)
CSV_COLUMNS = ("sample", "method", "seed", "task_initial_error_px", "initial_error_px",
               "final_error_px",
               "rms_error_last_5s_px", "max_error_px", "peak_torque_Nm", "settling_time_s",
               "success", "step_cost_us", "min_z_hat_m", "status", "wall_time_s")


@dataclass(frozen=True)
class CaseSpec:
    """A comparison case as plain data (pickles to any worker).

    Attributes:
        robot: example-robot-data name, URDF path or "paper_3dof".
        mode: "paper" or "robust"; duration [s]; seed of the wrong estimates.
        d_c_hat: the paper arm's initial d_C estimate [m] (None: the paper's 3.2).
        z_hat0: initial estimated depth of the first point [m] (None: as built); set by
            shifting the constant depth parameter (:func:`with_initial_depth`).
        features: feature offsets on the tool [m] (None: the default of the arm).
        trajectory: "circle" (the arm's default) or "pose" (a realizable pose motion, for
            several points: :func:`visadapt.experiments.compare.points.pose_trajectory`; with 2N > n the
            scaled Gamma_d is then bounded at every joint at its joint speed,
            :func:`visadapt.laws.tuning.dynamic_adaptation_gain`).
    """

    robot: str
    mode: str = "robust"
    duration: float = 20.0
    seed: int = 0
    d_c_hat: float | None = None
    z_hat0: float | None = None
    features: tuple | None = None
    ee_frame: str | None = None
    lock: tuple | None = None
    trajectory: str = "circle"
    sample: int = -1
    target_error_px: float | None = None
    extra: dict = field(default_factory=dict)


def _load(spec: CaseSpec):
    feats = None if spec.features is None else np.asarray(spec.features, float)
    return load_robot(spec.robot, ee_frame=spec.ee_frame, lock=spec.lock,
                      features=feats if feats is not None else [[0.0, 0.0, 0.1]])


def nominal_scenario(spec: CaseSpec):
    """The scenario of a case (no random start)."""
    if spec.robot == "paper_3dof":
        sc = paper_scenario(mode=spec.mode, duration=spec.duration,
                            d_c_hat=D_C_HAT if spec.d_c_hat is None else spec.d_c_hat)
    else:
        robot = _load(spec)
        traj = None
        if spec.trajectory == "pose":
            q0 = home_configuration(robot, spec.seed)
            sc0 = arm_scenario(robot, q0=q0, mode="paper", duration=spec.duration, seed=spec.seed)
            traj = pose_trajectory(robot, sc0.camera, q0)
            sc = arm_scenario(robot, camera=sc0.camera, q0=q0, mode=spec.mode,
                              duration=spec.duration, seed=spec.seed, trajectory=traj)
        else:
            sc = arm_scenario(robot, mode=spec.mode, duration=spec.duration, seed=spec.seed)
    return with_initial_depth(sc, spec.z_hat0)


def sample_scenario(spec: CaseSpec):
    """The scenario of a random start (``spec.sample >= 0``) via the sweep's construction."""
    feats = spec.features if spec.features is not None else (
        ((0.0, 0.0, 0.0),) if spec.robot == "paper_3dof" else ((0.0, 0.0, 0.1),))
    ss = SampleSpec(spec.sample, spec.robot, "kinematic", spec.mode, float(spec.target_error_px),
                    spec.seed, spec.duration, spec.ee_frame, spec.lock, tuple(map(tuple, feats)))
    sc = build_scenario(ss)
    if spec.robot == "paper_3dof" and spec.d_c_hat not in (None, D_C_HAT):
        sc = paper_scenario(q0=sc.robot.angles(sc.q0), mode=spec.mode, duration=spec.duration,
                            d_c_hat=spec.d_c_hat)
    return with_initial_depth(sc, spec.z_hat0)


def with_initial_depth(scenario, z_hat0: float | None):
    """``scenario`` with the initial estimated depth of its first point set to ``z_hat0`` [m]
    by shifting the parameter of a_z that is a pure constant offset of the depth (the paper's
    d_C, the generic ``H[2,3]``), nothing else changed.

    Raises:
        InputError: the parameterisation has no such parameter.
    """
    if z_hat0 is None:
        return scenario

    c = scenario.image.law_constants()
    idx = [i for i in range(c.Ez.shape[1]) if not np.any(c.Ez[:, i]) and c.bz_row[i] != 0.0]
    if not idx:
        raise InputError("this parameterisation has no constant depth offset to shift")
    m = ImageModel(scenario.image, backend="numpy")
    A = m.features(scenario.q0)[0]
    z_now = m.depth(A, m.weights(scenario.a_z_hat0, scenario.a_zperp_hat0))[0]
    a = np.array(scenario.a_z_hat0, dtype=float)
    a[idx[0]] += (float(z_hat0) - z_now) / c.bz_row[idx[0]]
    return scenario.with_(a_z_hat0=a)


def settling_time(t: np.ndarray, err: np.ndarray, threshold: float = SETTLED_PX) -> float:
    """First time [s] after which ``err`` stays below ``threshold`` (a non-finite row counts
    as above it; NaN if the last row is above it)."""
    bad = ~(np.isfinite(err) & (err < threshold))
    if not bad.any():
        return float(t[0])
    last = int(np.flatnonzero(bad)[-1])
    return float(t[last + 1]) if last + 1 < t.size else float("nan")


def step_cost_us(controller, result, calls: int = 200) -> float:
    """Median wall time [us] of ``controller.step`` (public, checked) on ``calls`` recorded
    states of ``result`` (the controller's estimates are restored afterwards; a robust-mode
    controller is started on the run's first state first, as the run did)."""
    n = result.t.size
    if n < 2:
        return float("nan")
    rows = np.unique(np.linspace(0, n - 1, min(calls, n)).astype(int))
    est = controller.estimates
    if not getattr(controller, "started", True):  # robust mode: its thresholds come from a start
        try:
            controller.start(float(result.t[0]), q=result.q[0], x=result.x[0], x_d=result.x_d[0])
        except Interrupted:
            raise
        except Exception:  # a start the law refuses (its run said why): not timed
            return float("nan")
    times = []
    zeros = np.zeros(result.x.shape[1])
    for k in rows:
        args = dict(q=result.q[k], dq=result.dq[k], x=result.x_meas[k], dx=result.dx_meas[k],
                    x_d=result.x_d[k], dx_d=result.dx_d[k], ddx_d=zeros)
        if not all(np.all(np.isfinite(v)) for v in args.values()):
            continue
        if np.all(np.isfinite(result.estimates[k])):
            controller.set_estimates(result.estimates[k])
        t0 = time.perf_counter()
        try:
            controller.step(float(result.t[k]), **args)
        except Interrupted:
            raise
        except Exception:  # a state the law cannot evaluate (a diverged run): not timed
            continue
        times.append(time.perf_counter() - t0)
    controller.set_estimates(est)
    return float(np.median(times) * 1e6) if times else float("nan")


def metrics(result, controller=None) -> dict:
    """The comparison's metrics of one run (see the module docstring)."""
    s = result.summary()
    torque = getattr(controller, "command_kind", "torque") == "torque"
    tau = result.tau
    peak = float(np.nanmax(np.abs(tau))) if torque and np.any(np.isfinite(tau)) else float("nan")
    rms = s["rms_error_last_5s_px"]
    z_hat = result.z_hat[np.isfinite(result.z_hat)]
    return {
        "initial_error_px": s["initial_error_px"], "final_error_px": s["final_error_px"],
        "rms_error_last_5s_px": rms, "max_error_px": s["max_error_px"], "peak_torque_Nm": peak,
        "settling_time_s": (settling_time(result.t, result.error_norm / math.sqrt(result.n_points))
                            if s["status"] == "ok" else float("nan")),
        "success": bool(s["status"] == "ok" and converged(rms, result.n_points)),
        "min_z_hat_m": float(z_hat.min()) if z_hat.size else float("nan"),
        "status": s["status"],
    }


def loop_options(scenario, name: str) -> LoopOptions:
    """The loop method ``name`` runs in on ``scenario``: the scenario's for the paper's laws
    and their variants (:attr:`~visadapt.experiments.compare.methods.Method.scenario_loop`),
    the plain loop (all off) for the baselines."""
    return scenario.loop_options if method(name).scenario_loop else LoopOptions()


def run_method(scenario, name: str, timing: str = "sampled", sensors=None, time_steps=True):
    """Run method ``name`` on ``scenario``; returns ``(row, result, controller)``."""
    ctrl = method(name).build(scenario)
    t0 = time.perf_counter()
    sc = scenario
    result = simulate(sc.robot, sc.camera, ctrl, sc.trajectory, sc.q0, sc.dq0,
                      duration=sc.duration, control_period=sc.control_period,
                      integrator_step=sc.integrator_step, mode=timing, sensors=sensors,
                      torque_limits=sc.torque_limits, loop=loop_options(sc, name))
    wall = time.perf_counter() - t0
    record_scenario(result, sc)  # the task behind robust mode's blend: |Δx(0)|, x_d_task
    row = {"method": name, **metrics(result, ctrl), "wall_time_s": wall,
           "task_initial_error_px": result.metadata["task_initial_error_px"]}
    row["step_cost_us"] = step_cost_us(ctrl, result) if time_steps else float("nan")
    return row, result, ctrl


def run_case(spec: CaseSpec, names, timing="sampled", time_steps=False, sensors=None) -> list[dict]:
    """All methods on one random start (or the nominal case); never raises."""
    rows = []
    try:
        sc = sample_scenario(spec) if spec.sample >= 0 else nominal_scenario(spec)
    except Interrupted:
        raise
    except Exception as exc:  # a start that cannot be built is a row per method
        return [failed(spec, n, exc) for n in names]
    for n in names:
        try:
            row, result, _ = run_method(sc, n, timing, sensors, time_steps=time_steps)
            raise_if_interrupted(result)
        except Interrupted:
            raise
        except Exception as exc:
            row = failed(spec, n, exc)
        row.update(sample=spec.sample, seed=spec.seed)
        rows.append(row)
    return rows


def failed(spec, name, exc) -> dict:
    """The CSV row of a run lost to the exception ``exc`` (NaN metrics, status ``error: ...``)."""
    nan = float("nan")
    row = dict.fromkeys(CSV_COLUMNS, nan)
    row.update(sample=spec.sample, method=name, seed=spec.seed, success=False,
               status=f"error: {type(exc).__name__}: {exc}".replace("\n", " ")[:300])
    return row


def sample_specs(base: CaseSpec, samples: int, max_error_px: float, seed: int) -> list[CaseSpec]:
    """Seeded random starts: initial errors evenly spread on [0, max_error_px]."""
    rng = np.random.default_rng(seed)
    errors = rng.permutation(np.linspace(0.0, max_error_px, samples)) if samples > 1 else [max_error_px]
    return [replace(base, sample=i, seed=int(seed * 100003 + i), target_error_px=float(e))
            for i, e in enumerate(errors)]


def run_samples(specs, names, workers: int | None = None, dask_address: str | None = None,
                timing: str = "sampled", sensors=None, stop=None) -> list[dict]:
    """Every spec with every method, on local processes or a Dask cluster (``sensors``: a
    :class:`~visadapt.sim.SensorModel` or None, the same for every run); rows in the
    order of ``specs``. A start whose task is lost (a crashed worker) is a failed row per
    method (status ``error: ...``), never a lost comparison. ``stop``: ends the comparison
    early with the starts done (:func:`~visadapt.experiments.parallel.map_parallel`)."""
    from functools import partial


    if not specs:
        return []
    names = list(names)
    try:
        parts = map_parallel(partial(run_case, names=names, timing=timing, sensors=sensors), specs,
                             workers, dask_address,
                             on_error=lambda spec, exc: [failed(spec, n, exc) for n in names], stop=stop)
    except Interrupted as exc:  # the starts done so far, as rows
        exc.rows = _flat(exc.rows)
        raise
    return _flat(parts)


def _flat(parts) -> list[dict]:
    """The rows of ``parts`` (one list per start), in the order of the starts."""
    parts = sorted(parts, key=lambda part: part[0]["sample"] if part else -1)
    return [row for part in parts for row in part]


def success_rates(rows) -> dict[str, float]:
    """Fraction of successful samples per method."""
    out: dict[str, list] = {}
    for r in rows:
        out.setdefault(r["method"], []).append(bool(r["success"]))
    return {k: float(np.mean(v)) for k, v in out.items()}


def fmt(v, spec: str) -> str:
    """A number for the table ('-' for None/NaN)."""
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    return format(v, spec)
