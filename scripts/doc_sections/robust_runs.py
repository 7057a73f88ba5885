"""Tables of docs/robust.md that compare a measure on and off through its option: the
joint-limit term (``limit_band``), the servo lead (``--servo-time-constant`` against
``--servo-lag``) and the dynamic estimates' coordinates (base, or full and projected).

The runs are ``visadapt run`` in this process where the CLI has the option, else the page's
``robust_run`` / ``held_setpoint`` scenarios (docs/robust.md, "Reproducing the numbers")."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .common import LAW_HEADER, LAWS, header, table
from .simulations import summaries

#: 120 s at 30 Hz, one frame late, 0.5 px noise (the joint-limit and coordinates tables)
HZ, FRAMES, NOISE_PX, LONG_S = 30.0, 1, 0.5, 120.0


def scenario(robot: str, duration: float, errors=None, **robust):
    """The arm's robust-mode scenario (``arm_scenario``) with Robustness fields overridden."""
    from visadapt.experiments.scenarios.generic import arm_scenario
    from visadapt.model.robot import load_robot

    kw = {} if errors is None else {"errors": errors}
    sc = arm_scenario(load_robot(robot), duration=duration, mode="robust", **kw)
    return sc.with_(robust=replace(sc.robust, **robust))


def sensors():
    from visadapt.sim.sensors import SensorModel

    return SensorModel(noise_px=NOISE_PX, frame_period=1.0 / HZ, latency_frames=FRAMES)


def _status(s: dict) -> str:
    status = str(s["status"])
    return status.split(":")[0] if status.startswith(("degraded", "aborted")) else status


def limit_margin(res, model) -> float:
    """The smallest distance of any bounded joint to its nearer limit over the run, as a share
    of that joint's range (``res.q`` against the URDF's position limits)."""
    lo, hi = np.asarray(model.lowerPositionLimit), np.asarray(model.upperPositionLimit)
    bounded = np.isfinite(lo) & np.isfinite(hi) & (hi - lo < 1e6)
    q = np.asarray(res.q)[:, bounded]
    lo, hi = lo[bounded], hi[bounded]
    return float(np.min(np.minimum(q - lo, hi - q) / (hi - lo)))


def _limit_cell(res, model) -> str:
    s = res.summary()
    out = f"{_status(s)}, {s['joint_limit_violations']:,} violations"
    if str(s["status"]).startswith("aborted"):
        return out + f", at {res.t[-1]:.1f} s"
    return out + f", margin {100 * limit_margin(res, model):.1f} %, {s['rms_error_last_5s_px']:.3f} px"


@header("law", "`limit_band=0, noise_dead_zone=0`", "defaults (the term and the noise dead zone)")
def joint_limit() -> str:
    """`robust_run("panda", LAW, duration=120, hz=30, frames=1, px=0.5)`, with and without the term."""
    from visadapt.experiments.scenarios.base import run

    rows = []
    for law in LAWS:
        cells = []
        for off in ({"limit_band": 0.0, "noise_dead_zone": 0.0}, {}):
            sc = scenario("panda", LONG_S, **off)
            cells.append(_limit_cell(run(sc, law, sensors=sensors()), sc.robot.model))
        rows.append([LAW_HEADER[LAWS.index(law)], *cells])
    return table(joint_limit.header, rows)


#: (row label, `visadapt run` arguments of the plant) of the servo-lead table
LEAD_PLANTS = (("Pinocchio, 0.5 px noise", ["--noise-px", "0.5"]), ("MuJoCo, no noise", ["--plant", "mujoco"]))
LEAD_LAGS = {"Pinocchio, 0.5 px noise": (0.0, 0.05, 0.2, 0.5), "MuJoCo, no noise": (0.0, 0.2, 0.5)}
LEAD_S = 60.0


def _lag(t: float) -> str:
    return "0 (ideal)" if t == 0 else f"{t:g} s"


def _lead_cell(s: dict, extra: str = "") -> str:
    status = _status(s)
    return (f"{s['rms_error_last_5s_px']:.3f} px ({s['max_error_px']:.2f})"
            + ("" if status == "ok" else f", {status}") + extra)


@header("plant", "servo lag T", "without the lead", "with the lead")
def servo_lead() -> str:
    """`visadapt run --robot panda --controller kinematic --duration 60 [--noise-px 0.5 | --plant
    mujoco] --servo-lag T [--servo-time-constant T]`."""
    rows = []
    for label, plant in LEAD_PLANTS:
        for lag in LEAD_LAGS[label]:
            argv = ["run", "--robot", "panda", "--controller", "kinematic", "--duration", f"{LEAD_S:g}",
                    *plant, "--servo-lag", f"{lag:g}"]
            without = _lead_cell(summaries(argv)["kinematic"])
            led = _lead_cell(summaries([*argv, "--servo-time-constant", f"{lag:g}"])["kinematic"]) if lag else "-"
            rows.append([label, _lag(lag), without, led])
    return table(servo_lead.header, rows)


def held(duration: float, lag: float, lead: float, offset_px: float = 20.0):
    """The Panda holding its image point ``offset_px`` [px] from the start image (the page's
    ``held_setpoint``), kinematic law on a servo of lag ``lag`` [s] leading by ``lead`` [s]."""
    from visadapt.experiments.scenarios.base import run
    from visadapt.experiments.scenarios.generic import arm_scenario
    from visadapt.runtime.trajectories import Constant

    sc = scenario("panda", duration)
    x0 = sc.camera.project(sc.robot.feature_positions(sc.q0), check=False).ravel()
    sc = arm_scenario(sc.robot, duration=duration, trajectory=Constant(x0 + np.array([offset_px, 0.0])))
    return run(sc.with_(servo_time_constant=lead), "kinematic", servo_lag=lag, sensors=sensors())


def _held_cell(lag: float, lead: float) -> str:
    s = held(LEAD_S, lag, lead).summary()
    extra = "" if not s["joint_limit_violations"] else f": {s['joint_limit_violations']:,} joint-limit violations"
    return f"{s['rms_error_last_5s_px']:.3f} px ({s['max_error_px']:.2f}), {_status(s)}{extra}"


#: (servo lag T [s], the lead a wrong declaration gives [s]) rows after the matched ones
HELD_WRONG = ((0.2, 0.1), (0.2, 0.4))


@header("servo lag T", "without the lead", "with the lead (declared T)")
def servo_lead_held() -> str:
    """The page's held set-point, 60 s: `run(sc.with_(servo_time_constant=lead), "kinematic",
    servo_lag=T, sensors=...)`; the last rows declare a wrong T."""
    rows = [[_lag(lag), _held_cell(lag, 0.0), _held_cell(lag, lag) if lag else "-"]
            for lag in (0.0, 0.05, 0.2, 0.5)]
    rows += [[f"{lag:g} s, declared {lead:g} s", "-", _held_cell(lag, lead)] for lag, lead in HELD_WRONG]
    return table(servo_lead_held.header, rows)


#: (arm, law) rows of the coordinates table
COORDINATE_RUNS = (("panda", "transpose-jacobian"), ("panda", "inverse-jacobian"),
                   ("z1", "transpose-jacobian"), ("z1", "inverse-jacobian"))
#: recorded instants at which the full estimates are checked against the consistent set
CHECKED = 200


def _coordinates_cell(robot: str, law: str, coordinates: str) -> str:
    from visadapt.adaptation.consistency import ConsistentSet
    from visadapt.experiments.scenarios.base import run
    from visadapt.experiments.scenarios.generic import EstimateErrors

    sc = scenario(robot, LONG_S, errors=EstimateErrors(coordinates=coordinates))
    res = run(sc, law, sensors=sensors())
    s = res.summary()
    a = np.asarray(res.a_d_hat)
    moved = float(np.max(np.linalg.norm(a - a[0], axis=1)) / np.linalg.norm(a[0]))
    if str(s["status"]).startswith("aborted"):
        return f"aborted at {res.t[-1]:.2f} s, estimates moved {moved:.3g} x their starting norm"
    cell = f"{s['rms_error_last_5s_px']:.3f} px, moved {moved:.3g} x, {s['joint_limit_violations']:,} violations"
    if coordinates == "full":
        cell += ", " + _consistency(ConsistentSet(sc.dynamics), a)
    return cell


def _consistency(inside, a: np.ndarray, picks=None, each: str = "instant") -> str:
    """Whether the estimates ``a`` (T, p) lie in the consistent set at the recorded instants
    ``picks`` (default: ``CHECKED`` of them, evenly spread; ``each`` names them), else their
    largest violation relative to the set's scale ``m_max L²``."""
    picks = np.linspace(0, len(a) - 1, CHECKED).astype(int) if picks is None else picks
    if all(inside.contains(a[k]) for k in picks):
        return f"every {each} consistent"
    scale = np.asarray(inside.m_max * inside.L2, dtype=float)  # a scalar or one per constraint
    worst = max(float(np.max(np.asarray(inside.violation(a[k])) / scale)) for k in picks)
    return f"consistent to {worst:.1e} m_max L²"


@header("arm, law", "base coordinates", "full, projected")
def coordinates() -> str:
    """`robust_run(ROBOT, LAW, duration=120, hz=30, frames=1, px=0.5)` with
    `errors=EstimateErrors(coordinates=C)`, C = base, full."""
    arms = {"panda": "Panda", "z1": "Z1"}
    rows = [[f"{arms[robot]}, {LAW_HEADER[LAWS.index(law)]}",
             *(_coordinates_cell(robot, law, c) for c in ("base", "full"))] for robot, law in COORDINATE_RUNS]
    return table(coordinates.header, rows)


#: (row label, arm, feature points) of the 120 s runs in full coordinates
FULL_RUNS = (("Panda", "panda", None), ("UR5", "ur5", None), ("Kinova", "kinova", None),
             ("Z1", "z1", None), ("xArm7", "xarm7", None), ("Panda, 3 points", "panda", "3"))


def _full_cell(robot: str, features, law: str) -> str:
    """One 120 s robust run in full coordinates: status, RMS per point over the last 5 s,
    joint-limit violations, and the estimates against the consistent set at every recorded
    second."""
    from visadapt.adaptation.consistency import ConsistentSet
    from visadapt.experiments.scenarios.base import run
    from visadapt.experiments.scenarios.generic import EstimateErrors, arm_scenario
    from visadapt.experiments.scenarios.points import feature_points
    from visadapt.model.robot import load_robot

    arm = load_robot(robot, features=feature_points(features) if features else None)
    sc = arm_scenario(arm, duration=LONG_S, mode="robust", errors=EstimateErrors(coordinates="full"))
    res = run(sc, law, sensors=sensors())
    s = res.summary()
    if str(s["status"]).startswith("aborted"):
        return f"aborted at {res.t[-1]:.2f} s"
    t, a = np.asarray(res.t), np.asarray(res.a_d_hat)
    seconds = np.searchsorted(t, np.arange(0.0, t[-1] + 1e-9, 1.0))
    return (f"{_status(s)}, {s['rms_per_point_last_5s_px']:.3f} px, "
            f"{s['joint_limit_violations']:,} violations, "
            + _consistency(ConsistentSet(sc.dynamics), a, seconds, each="second"))


@header("arm", "inverse-Jacobian", "transpose-Jacobian")
def full_coordinates() -> str:
    """The torque laws, 120 s at 30 Hz, one frame late, 0.5 px noise, robust mode with
    `errors=EstimateErrors(coordinates="full")` (``FULL_RUNS``)."""
    rows = [[label, *(_full_cell(robot, features, law) for law in ("inverse-jacobian", "transpose-jacobian"))]
            for label, robot, features in FULL_RUNS]
    return table(full_coordinates.header, rows)
