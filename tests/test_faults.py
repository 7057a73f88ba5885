"""Fault and bad-input catalogue (the reliability issue).

One parametrised test, :func:`test_fault`, over :data:`CASES`. A case either

* expects a typed error: ``pytest.raises(Type, match=...)`` on the message (every type is a
  :class:`visadapt.errors.VisadaptError`), or
* runs the closed loop and checks its outcome: a stated error bound, no NaN, and the expected
  status (``"ok"``, or ``"aborted: ..."`` with the data kept and saved).

Runs use the paper case (``paper_scenario``) with short durations. Bounds were measured on
this code (see docs/reliability.md for the full table) and carry a margin of about 2x.
:func:`test_long_run_under_camera_imperfections` is the 120 s run of the reliability issue.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import os
import re
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest

from visadapt import errors as E
from visadapt.adaptation.parameter_sets import KinematicBox
from visadapt.camera.pinhole import PinholeCamera
from visadapt.cli.main import main as cli_main
from visadapt.experiments.scenarios.base import run
from visadapt.experiments.scenarios.config import scenario_from_dict
from visadapt.experiments.scenarios.paper import Q0_HARD, paper_camera, paper_scenario
from visadapt.laws import Gains, Robustness
from visadapt.model.robot import load_robot
from visadapt.regressors.dynamic import DynamicRegressor
from visadapt.runtime.options import LoopOptions
from visadapt.runtime.trajectories import Circle, Constant, PaperCircle, check_in_image, from_callable
from visadapt.sim import SensorModel, VelocityPlant, load, simulate

# -- fixtures shared by the cases -----------------------------------------------------------------

LINK = ('<link name="{0}"><inertial><mass value="1"/><inertia ixx="0.1" ixy="0" ixz="0" '
        'iyy="0.1" iyz="0" izz="0.1"/></inertial></link>')


def _joint(name, parent, child, typ="revolute", xyz="0 0 0.5", axis="0 0 1"):
    return (f'<joint name="{name}" type="{typ}"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="{xyz}"/><axis xyz="{axis}"/>'
            '<limit lower="-3" upper="3" effort="10" velocity="5"/></joint>')


def _robot_xml(links, joints):
    body = "".join(LINK.format(n) for n in links) + "".join(joints)
    return f'<robot name="x">{body}</robot>'


GOOD_URDF = _robot_xml("abc", [_joint("j1", "a", "b"), _joint("j2", "b", "c", axis="0 1 0")])


def _urdf(tmp, text: str, name: str = "arm.urdf") -> str:
    path = os.path.join(tmp, name)
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(text)
    return path


@functools.cache
def paper(duration: float = 10.0, hard: bool = False):
    """The paper case in paper mode (cached: scenarios are immutable; every run makes a fresh
    controller). ``hard``: from q(0) = [pi/4, pi/4, -pi/2]."""
    return paper_scenario(q0=Q0_HARD if hard else None, duration=duration)


def _z2():
    return np.zeros(2)


#: A 60 Hz camera needs a control period dividing 1/60 s (5 ms does not: 3.33 periods per
#: frame): 1/240 s (4 periods per frame) with a 1/960 s RK4 step (4 steps per period).
CAMERA_60HZ = {"control_period": 1 / 240, "integrator_step": 1 / 960}
#: The reliability issue's camera: 0.5 px noise, 60 Hz, one frame of latency, image velocity
#: by filtered difference of the delivered frames.
LONG_RUN_SENSOR = {"noise_px": 0.5, "frame_period": 1 / 60, "latency_frames": 1,
                   "velocity": "difference", "seed": 0}


def assert_bounded(res, bound_px: float, after: float = 3.0) -> None:
    """status ok, nothing non-finite, max |x - x_d| after ``after`` seconds below the bound."""
    assert res.status == "ok", res.status
    for name in ("q", "dq", "x", "x_meas", "estimates", "sigma_min"):
        assert np.all(np.isfinite(getattr(res, name))), name
    late = res.error_norm[res.t >= after - 1e-9]
    assert late.size and late.max() <= bound_px, f"max error after {after} s: {late.max():.3f} px"


def assert_aborted_and_saved(res, tmp, prefix: str) -> dict:
    """status 'aborted: <prefix>...', every recorded array has the same rows, files round-trip."""
    assert res.status.startswith(f"aborted: {prefix}"), res.status
    n = res.t.size
    assert n >= 1 and all(a.shape[0] == n for a in res.arrays().values())
    assert np.all(np.isfinite(res.q)) and np.all(np.isfinite(res.estimates))
    folder = res.save(os.path.join(tmp, "run"))
    assert os.path.isfile(os.path.join(folder, "result.npz"))
    with open(os.path.join(folder, "summary.json"), encoding="utf-8") as fh:
        summary = json.load(fh)  # strict JSON
    assert summary["status"] == res.status
    back = load(folder)
    assert back.status == res.status and back.t.size == n
    np.testing.assert_array_equal(back.q, res.q)
    return summary


# -- the catalogue --------------------------------------------------------------------------------


@dataclass(frozen=True)
class Case:
    """One entry: ``call(tmp)`` raises ``raises`` with a message matching ``match``, or its
    result passes ``check(result, tmp)``."""

    id: str
    call: Callable
    raises: type | None = None
    match: str | None = None
    check: Callable | None = None
    marks: tuple = ()


CASES: list[Case] = []


def error(id: str, raises: type, match: str, marks: tuple = ()):
    def deco(call):
        CASES.append(Case(id, call, raises=raises, match=match, marks=marks))
        return call

    return deco


def outcome(id: str, check: Callable, marks: tuple = ()):
    def deco(call):
        CASES.append(Case(id, call, check=check, marks=marks))
        return call

    return deco


# files and URDFs --------------------------------------------------------------------------------


@error("file-missing", E.RobotFileNotFound, r"URDF file not found: '.*nope\.urdf'")
def _(tmp):
    load_robot(os.path.join(tmp, "nope.urdf"))


@error("file-is-a-directory", E.RobotFileNotFound, r"URDF file not found: ")
def _(tmp):
    load_robot(tmp + os.sep)


@error("scenario-file-missing", E.RobotFileNotFound, r"scenario file not found: '.*none\.toml'")
def _(tmp):
    from visadapt.experiments.scenarios.config import load_scenario_file

    load_scenario_file(os.path.join(tmp, "none.toml"))


@error("robot-name-unknown", E.InputError, r"unknown robot 'robby': give a URDF path or one of "
       r"'paper_3dof', .*'panda'")
def _(tmp):
    load_robot("robby")


@error("urdf-unknown-parent-link", E.InvalidURDF, r"joint 'j' names unknown parent link 'zz'")
def _(tmp):
    load_robot(_urdf(tmp, _robot_xml("ab", [_joint("j", "zz", "b")])))


@error("urdf-not-a-tree", E.InvalidURDF, r"a link is the child of two joints \(not a tree\)")
def _(tmp):
    load_robot(_urdf(tmp, _robot_xml("abc", [_joint("j1", "a", "c"), _joint("j2", "b", "c")])))


@error("urdf-two-roots", E.InvalidURDF, r"expected one root link, found \['a', 'c'\]")
def _(tmp):
    load_robot(_urdf(tmp, _robot_xml("abc", [_joint("j1", "a", "b")])))


@error("urdf-no-links", E.InvalidURDF, r"invalid URDF '.*arm\.urdf': no <link> elements")
def _(tmp):
    load_robot(_urdf(tmp, '<robot name="x"></robot>'))


@error("urdf-bad-number", E.InvalidURDF, r"could not convert string to float: 'zero'")
def _(tmp):
    load_robot(_urdf(tmp, _robot_xml("abc", [_joint("j1", "a", "b", xyz="0 zero 1"),
                                             _joint("j2", "b", "c")])))


@error("urdf-unknown-joint-type", E.InvalidURDF, r"does not contain a valid URDF model")
def _(tmp):
    load_robot(_urdf(tmp, _robot_xml("abc", [_joint("j1", "a", "b", typ="weird"),
                                             _joint("j2", "b", "c")])))


@error("urdf-truncated-xml", E.InvalidURDF, r"invalid URDF '.*arm\.urdf'")
def _(tmp):
    load_robot(_urdf(tmp, "<robot name='x'><link name='a'>"))


@error("urdf-zero-joint-axis", E.InvalidURDF, r"joint 'j1'.*axis")
def _(tmp):
    load_robot(_urdf(tmp, _robot_xml("abc", [_joint("j1", "a", "b", axis="0 0 0"),
                                             _joint("j2", "b", "c")])))


@error("urdf-not-xml-reason", E.InvalidURDF, r"arm\.urdf': .*(?i:xml|start tag)")
def _(tmp):
    load_robot(_urdf(tmp, "hello world"))


@error("urdf-one-dof", E.TooFewJoints, r"the arm has 1 degree\(s\) of freedom; at least 2")
def _(tmp):
    load_robot(_urdf(tmp, _robot_xml("ab", [_joint("j1", "a", "b")])))


@error("urdf-prismatic-on-chain", E.UnsupportedJoint, r"joint 'j2' has type JointModelPZ; only "
       r"1-DOF revolute joints")
def _(tmp):
    load_robot(_urdf(tmp, _robot_xml("abc", [_joint("j1", "a", "b"),
                                             _joint("j2", "b", "c", typ="prismatic")])))


@error("urdf-floating-base", E.FloatingBase, r"floating base \(JointModelFreeFlyer\) is not "
       r"supported")
def _(tmp):
    load_robot(_urdf(tmp, _robot_xml("wabc", [_joint("f", "w", "a", typ="floating"),
                                              _joint("j1", "a", "b"), _joint("j2", "b", "c")])))


# frame and joint names ----------------------------------------------------------------------------


@error("ee-frame-unknown", E.FrameNotFound, r"frame 'hand' not found; frames in the model: "
       r"'universe', 'a', 'j1', 'b', 'j2', 'c'$")
def _(tmp):
    load_robot(_urdf(tmp, GOOD_URDF), ee_frame="hand")


@error("lock-joint-unknown", E.JointNotFound, r"joint 'j9' not found; joints in the model: "
       r"'j1', 'j2'$")
def _(tmp):
    load_robot(_urdf(tmp, GOOD_URDF), lock=["j9"])


@error("lock-leaves-one-dof", E.TooFewJoints, r"at least 2 are needed")
def _(tmp):
    load_robot(_urdf(tmp, GOOD_URDF), lock=["j1"])


# array shapes -------------------------------------------------------------------------------------


@error("shape-features", E.ShapeError, r"'features' must have shape \(-1, 3\), got \(2, 2\)")
def _(tmp):
    load_robot("paper_3dof", features=np.zeros((2, 2)))


@error("shape-q0", E.ShapeError, r"'q0' must have shape \(3,\), got \(2,\)")
def _(tmp):
    run(paper(1.0).with_(q0=np.zeros(2)), "kinematic")


@error("shape-initial-estimate", E.ShapeError, r"'a_z_hat' must have shape \(3,\), got \(2,\)")
def _(tmp):
    paper().controller("kinematic", a_z_hat=np.zeros(2))


@error("shape-measurement", E.ShapeError, r"'x' must have shape \(2,\), got \(3,\)")
def _(tmp):
    paper().controller("inverse-jacobian").step(0.0, q=np.zeros(3), dq=np.zeros(3), x=np.zeros(3),
                                                dx=_z2(), x_d=_z2(), dx_d=_z2(), ddx_d=_z2())


@error("shape-trajectory", E.ShapeError, r"'trajectory x_d' must have shape \(2,\), got \(4,\)")
def _(tmp):
    run(paper(1.0).with_(trajectory=Constant(np.zeros(4))), "kinematic")


@error("shape-torque-limits", E.ShapeError, r"'torque_limits' must have shape \(3,\), got \(2,\)")
def _(tmp):
    run(paper(1.0), "inverse-jacobian", torque_limits=[1.0, 2.0])


# non-finite values --------------------------------------------------------------------------------


@error("nan-q0", E.NonFiniteInput, r"'q0' contains NaN or infinite values")
def _(tmp):
    run(paper(1.0).with_(q0=np.array([np.nan, 0.0, 0.0])), "kinematic")


@error("inf-initial-estimate", E.NonFiniteInput, r"'a_zperp_hat' contains NaN or infinite")
def _(tmp):
    paper().controller("transpose-jacobian", a_zperp_hat=np.array([np.inf, 1.0]))


@error("nan-measurement", E.NonFiniteInput, r"^'x' contains NaN or infinite values")
def _(tmp):
    paper().controller("kinematic").step(0.0, q=np.zeros(3), dq=np.zeros(3), x=np.array([np.nan, 0.0]),
                                         dx=_z2(), x_d=_z2(), dx_d=_z2(), ddx_d=_z2())


@error("nan-desired-trajectory", E.NonFiniteInput, r"^'x_d' contains NaN or infinite values")
def _(tmp):
    paper().controller("inverse-jacobian").step(0.0, q=np.zeros(3), dq=np.zeros(3), x=_z2(), dx=_z2(),
                                                x_d=np.array([np.nan, 0.0]), dx_d=_z2(), ddx_d=_z2())


@error("nan-image-velocity", E.NonFiniteInput, r"^'dx' contains NaN or infinite values")
def _(tmp):
    paper().controller("inverse-jacobian").step(0.0, q=np.zeros(3), dq=np.zeros(3), x=_z2(),
                                                dx=np.array([0.0, np.nan]), x_d=_z2(), dx_d=_z2(),
                                                ddx_d=_z2())


@error("nan-dynamic-regressor-input", E.NonFiniteInput, r"'dq' contains NaN or infinite values")
def _(tmp):
    DynamicRegressor(load_robot("paper_3dof").model).compute(
        np.zeros(3), np.array([0.0, np.nan, 0.0]), np.zeros(3), np.zeros(3))


@error("nan-features", E.InputError, r"'features' contains NaN or infinite values")
def _(tmp):
    load_robot("paper_3dof", features=[[np.nan, 0.0, 0.0]])


@error("nan-features-typed", E.NonFiniteInput, r"'features' contains NaN")
def _(tmp):
    load_robot("paper_3dof", features=[[np.nan, 0.0, 0.0]])


@error("nan-camera-focal", E.InputError, r"camera 'fx' must be finite, got nan")
def _(tmp):
    PinholeCamera(fx=np.nan, fy=100.0)


@error("nan-trajectory-mid-run", E.InputError, r"'x_d' is not finite at t = 0\.2 s")
def _(tmp):
    circle = PaperCircle()
    traj = from_callable(lambda t: circle(t)[0] * (np.nan if t >= 0.2 else 1.0))
    run(paper(1.0).with_(trajectory=traj), "kinematic")


# gains (positive definiteness) --------------------------------------------------------------------


@error("gain-K-negative", E.InvalidGain, r"invalid gain 'K': must be positive definite "
       r"\(smallest eigenvalue -1\)")
def _(tmp):
    paper().with_(gains=Gains(K=-1.0)).controller("inverse-jacobian")


@error("gain-K-indefinite", E.InvalidGain, r"invalid gain 'K': must be positive definite "
       r"\(smallest eigenvalue -1\)")
def _(tmp):
    paper().with_(gains=Gains(K=[[1, 2, 0], [2, 1, 0], [0, 0, 1]])).controller("inverse-jacobian")


@error("gain-K-not-symmetric", E.InvalidGain, r"invalid gain 'K': must be symmetric")
def _(tmp):
    paper().with_(gains=Gains(K=[[40, 1, 0], [0, 40, 0], [0, 0, 40]])).controller(
        "inverse-jacobian")


@error("gain-K1-zero", E.InvalidGain, r"invalid gain 'K1': must be positive definite "
       r"\(smallest eigenvalue 0\)")
def _(tmp):
    paper().with_(gains=Gains(K1=0.0)).controller("transpose-jacobian")


@error("gain-Gamma_z-negative", E.InvalidGain, r"invalid gain 'Gamma_z': must be positive "
       r"semidefinite \(smallest eigenvalue -0\.1\)")
def _(tmp):
    paper().with_(gains=Gains(Gamma_z=-0.1)).controller("kinematic")


@error("gain-alpha-zero", E.InvalidGain, r"invalid gain 'alpha': must be a positive number, got 0")
def _(tmp):
    paper().with_(gains=Gains(alpha=0)).controller("kinematic")


@error("gain-K-wrong-size", E.InvalidGain, r"invalid gain 'K': expected 3 diagonal entries, got 2")
def _(tmp):
    paper().with_(gains=Gains(K=[1.0, 2.0])).controller("inverse-jacobian")


@error("gain-nan", E.InvalidGain, r"invalid gain 'Gamma_perp': contains NaN or infinite values")
def _(tmp):
    paper().with_(gains=Gains(Gamma_perp=[260.0, np.nan])).controller("kinematic")


# sampling periods ---------------------------------------------------------------------------------


@error("timing-control-not-multiple-of-step", E.InvalidTiming, r"control_period 0\.005 s must "
       r"be an integer multiple of integrator_step 0\.002 s \(ratio 2\.5\)")
def _(tmp):
    run(paper(1.0), "kinematic", control_period=0.005, integrator_step=0.002)


@error("timing-step-zero", E.InvalidTiming, r"integrator_step must be a positive finite number "
       r"of seconds, got 0\.0")
def _(tmp):
    run(paper(1.0), "kinematic", integrator_step=0.0)


@error("timing-duration-too-short", E.InvalidTiming, r"duration 0\.001 s is shorter than one "
       r"control period 0\.005 s")
def _(tmp):
    run(paper(1.0), "kinematic", duration=0.001)


@error("sensor-dropout-fraction", E.InputError, r"sensor dropout must be a fraction in \[0, 1\), "
       r"got 1\.5")
def _(tmp):
    run(paper(1.0), "kinematic", sensors=SensorModel(dropout=1.5))


@error("timing-servo-lag-vs-step", E.InvalidTiming, r"integrator_step 0\.001 s must not exceed "
       r"the servo time constant 0\.0005 s")
def _(tmp):
    sc = paper(1.0)
    run(sc, "kinematic", plant=VelocityPlant(sc.robot, 0.0005, sc.integrator_step))


@error("timing-trajectory-period", E.InvalidTiming, r"'period' must be a positive finite number "
       r"of seconds, got 0\.0")
def _(tmp):
    Circle((50.0, 50.0), 10.0, 0.0)


# the image: trajectory outside it, points behind the camera -------------------------------------


@error("trajectory-leaves-image", E.TrajectoryOutsideImage, r"desired trajectory leaves the "
       r"image at t = 0\.8\d\d s: x_d = .* px, valid: 0 <= u <= 80, 0 <= v <= 95$")
def _(tmp):
    cam = paper_camera()
    small = dataclasses.replace(cam, width=80, height=95)  # the circle reaches v = 100 px
    check_in_image(PaperCircle(), small, 6.0)


@error("point-at-camera-plane", E.PointBehindCamera, r"feature point 0 is at or behind the "
       r"camera \(depth 0 m\); depth must be > 0")
def _(tmp):
    paper_camera().project([-6.0, 1.0, 1.0])  # on the camera plane X0 = -d_C


@error("point-behind-camera-index", E.PointBehindCamera, r"feature point 1 is at or behind the "
       r"camera \(depth -1 m\)")
def _(tmp):
    paper_camera().project(np.array([[1.0, 0.0, 2.0], [-7.0, 0.0, 2.0]]))


@outcome("run-start-behind-camera", lambda res, tmp: assert_aborted_and_saved(
    res, tmp, "feature point 0 at or behind the camera (depth -2.32 m) at t = 0.0000 s"))
def _(tmp):
    sc = paper(1.0).with_(camera=paper_camera(d_c=1.0))
    return run(sc.with_(q0=sc.robot.configuration([np.pi, np.pi / 4, -np.pi / 3])), "kinematic")


@outcome("simulate-start-behind-camera", lambda res, tmp: assert_aborted_and_saved(
    res, tmp, "feature point 0 at or behind the camera (depth -2.32 m) at t = 0.0000 s"))
def _(tmp):
    sc = paper(1.0)
    q0 = sc.robot.configuration([np.pi, np.pi / 4, -np.pi / 3])
    return simulate(sc.robot, paper_camera(d_c=1.0), sc.controller("kinematic"), sc.trajectory,
                    q0, duration=1.0)


# scenario files -----------------------------------------------------------------------------------


@error("scenario-unknown-key", E.ScenarioError, r"scenario key 'run.durration': unknown key; "
       r"valid: control_hz, control_period, duration, integrator_step, out, timing, torque_scale")
def _(tmp):
    scenario_from_dict({"robot": {"name": "paper_3dof"}, "run": {"durration": 3.0}})


@error("sensor-negative-noise", E.InputError, r"sensor noise_px must be >= 0, got -1")
def _(tmp):
    SensorModel(noise_px=-1)


@error("sensor-realism-needs-sampled", E.InputError, r"needs mode='sampled'")
def _(tmp):
    run(paper(1.0), "kinematic", timing="continuous", sensors=SensorModel(noise_px=1.0))


# runtime faults: rank loss, divergence, and what is counted ---------------------------------------


def _strict_check(res, tmp):
    s = assert_aborted_and_saved(res, tmp, "controller RankDeficientJacobian: estimated "
                                           "Jacobian J*^ is rank deficient: sigma_min = ")
    assert re.search(r"< threshold 700 at t = \d\.\d{4} s$", res.status), res.status
    # sigma_min(J*^) starts at 820 and falls below 700 (at 1.38 s kinematic, 0.37 s inverse)
    assert 0.1 < res.t[-1] < 2.0
    assert s["min_sigma_Jstar_hat"] >= 690


for _law in ("kinematic", "inverse-jacobian"):
    outcome(f"strict-rank-{_law}", _strict_check)(
        functools.partial(lambda tmp, law: run(paper(3.0), law, controller_options={
            "strict": True, "rank_threshold": 700.0}), law=_law))


def _diverged_check(res, tmp):
    s = assert_aborted_and_saved(res, tmp, "joint speed ")
    assert res.t[-1] < 0.5
    assert s["initial_error_px"] == pytest.approx(36.2, abs=0.1)


for _law in ("kinematic", "inverse-jacobian", "transpose-jacobian"):
    outcome(f"diverges-paper-mode-hard-start-{_law}", _diverged_check)(
        functools.partial(lambda tmp, law: run(paper(3.0, hard=True), law), law=_law))


def _saturation_check(res, tmp):
    s = res.summary()
    saturated_rows = int(np.count_nonzero(np.any(np.abs(res.tau) > 5.0, axis=1)))
    assert s["torque_saturation_events"] == saturated_rows > 0
    assert np.nanmax(np.abs(res.tau_applied)) <= 5.0 + 1e-12
    assert np.nanmax(np.abs(res.tau)) > 5.0


@outcome("torque-saturation-counted", _saturation_check)
def _(tmp):
    return run(paper(1.0), "inverse-jacobian", torque_limits=5.0)


def _outside_check(res, tmp):
    s = res.summary()
    cam = dataclasses.replace(paper_camera(), width=70, height=200)
    outside = int(np.count_nonzero(~cam.in_image(res.x)))
    assert s["features_outside_image"] == outside > 0  # u_d reaches 74 px > 70
    assert res.status == "ok"


@outcome("features-outside-image-counted", _outside_check)
def _(tmp):
    sc = paper(3.0)
    return run(sc.with_(camera=dataclasses.replace(sc.camera, width=70, height=200)), "kinematic")


def _limits_check(res, tmp):
    s = res.summary()
    assert s["joint_limit_violations"] == int(np.count_nonzero(res.q[:, 0] > np.pi / 3 + 0.02)) > 0
    assert res.status == "ok"


@outcome("joint-limit-violations-counted", _limits_check)
def _(tmp):
    sc = paper(3.0)
    model = sc.robot.model.copy()
    model.upperPositionLimit[0] = np.pi / 3 + 0.02  # q1(0) = pi/3: the circle turns joint 1
    return run(sc.with_(robot=dataclasses.replace(sc.robot, model=model)), "kinematic")


# the CLI: one line, exit code 2 -------------------------------------------------------------------

CLI_CASES = [
    ("cli-urdf-missing", ["run", "--urdf", "/nonexistent/arm.urdf", "--ee-frame", "tip"],
     r"URDF file not found: '/nonexistent/arm\.urdf'"),
    ("cli-ee-frame-unknown", ["run", "--robot", "paper_3dof", "--ee-frame", "hand"],
     r"frame 'hand' not found; frames in the model: 'universe', .*'tip'"),
    ("cli-q0-length", ["paper", "--q0", "1,2"], r"--q0: expected 3 comma-separated numbers, got 2"),
    ("cli-dropout-burst", ["paper", "--dropout-burst", "5", "--controller", "kinematic"],
     r"dropout burst must be START,DURATION in seconds \(e\.g\. 5,0\.5\), got '5'"),
    ("cli-negative-noise", ["paper", "--noise-px", "-1", "--controller", "kinematic"],
     r"sensor noise_px must be >= 0, got -1\.0"),
    ("cli-scenario-missing", ["run", "--scenario", "/nonexistent/s.toml"],
     r"scenario file not found: '/nonexistent/s\.toml'"),
]


class CliResult:
    def __init__(self, code, err):
        self.code, self.err = code, err


def _cli_call(argv):
    def call(tmp):
        import contextlib
        import io

        err = io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            code = cli_main([*argv, "--quiet", "--no-plots", "--out", os.path.join(tmp, "o")]
                            if argv[0] == "paper" else argv)
        return CliResult(code, err.getvalue())

    return call


def _cli_check(pattern):
    def check(res, tmp):
        lines = res.err.strip().splitlines()
        assert res.code == 2, (res.code, res.err)
        assert len(lines) == 1 and "Traceback" not in res.err, res.err
        assert re.fullmatch(r"visadapt: error: .*", lines[0])
        assert re.search(pattern, lines[0]), lines[0]

    return check


for _id, _argv, _pattern in CLI_CASES:
    outcome(_id, _cli_check(_pattern))(_cli_call(_argv))


# bounded runs under camera imperfections (bound = measured max x ~2) --------------------------


def _bounded(bound, after=3.0):
    return lambda res, tmp: assert_bounded(res, bound, after)


@outcome("bounded-noise-0.5px-kinematic", _bounded(2.0))  # measured 0.89 px
def _(tmp):
    return run(paper(), "kinematic", sensors=SensorModel(noise_px=0.5, seed=0))


@outcome("bounded-noise-0.5px-inverse-jacobian", _bounded(2.0))  # 0.77 px
def _(tmp):
    return run(paper(), "inverse-jacobian", sensors=SensorModel(noise_px=0.5, seed=0))


@outcome("bounded-quantised-transpose-jacobian", _bounded(2.5))  # 1.05 px
def _(tmp):
    return run(paper(), "transpose-jacobian", sensors=SensorModel(quantize=True))


@outcome("bounded-60hz-camera-transpose-jacobian", _bounded(1.5))  # 0.66 px
def _(tmp):
    return run(paper(), "transpose-jacobian", sensors=SensorModel(frame_period=1 / 60),
               **CAMERA_60HZ)


@outcome("bounded-60hz-latency-1-inverse-jacobian", _bounded(2.0))  # 0.80 px
def _(tmp):
    return run(paper(), "inverse-jacobian",
               sensors=SensorModel(frame_period=1 / 60, latency_frames=1), **CAMERA_60HZ)


@outcome("bounded-60hz-latency-3-kinematic", _bounded(3.0))  # 1.54 px
def _(tmp):
    return run(paper(), "kinematic", sensors=SensorModel(frame_period=1 / 60, latency_frames=3),
               **CAMERA_60HZ)


@outcome("bounded-difference-velocity-inverse-jacobian", _bounded(1.5))  # 0.64 px
def _(tmp):
    return run(paper(), "inverse-jacobian", sensors=SensorModel(velocity="difference"))


@outcome("bounded-60hz-difference-velocity-transpose-jacobian", _bounded(1.5))  # 0.65 px
def _(tmp):
    return run(paper(), "transpose-jacobian",
               sensors=SensorModel(frame_period=1 / 60, velocity="difference"), **CAMERA_60HZ)


@outcome("bounded-all-imperfections-kinematic", _bounded(3.0))  # 1.44 px
def _(tmp):
    return run(paper(), "kinematic", sensors=SensorModel(**LONG_RUN_SENSOR), **CAMERA_60HZ)


# leakage and dead zone under 1 px noise (paper mode drifts into rank loss) -----------------------

NOISE_1PX = SensorModel(noise_px=1.0, seed=0)


def _drift_check(res, tmp):
    """Paper mode, 1 px noise: a_zperp_hat drifts until J*^ loses rank, then the run aborts."""
    assert_aborted_and_saved(res, tmp, "joint speed ")
    assert 5.0 < res.t[-1] < 20.0  # measured 9.24 s
    assert np.nanmin(res.sigma_min) < 100.0  # measured 19 (820 at the start)


@outcome("noise-1px-paper-mode-drifts-kinematic", _drift_check)
def _(tmp):
    return run(paper(20.0), "kinematic", sensors=NOISE_1PX)


def _robust_check(bound):
    def check(res, tmp):
        assert_bounded(res, bound)
        assert np.nanmin(res.sigma_min) > 250.0  # no drift into rank loss (measured >= 402)

    return check


def _robust(**options):
    return paper(20.0).with_(mode="robust", robust=Robustness(ramp_tau=0.0, **options))


def _bounded_paper(sc):
    """``sc`` with a parameter box holding its initial estimates and the truth, widened by 10 %
    of the truth (the projection and the switching leakage on)."""
    a0 = np.concatenate([sc.a_z_hat0, sc.a_zperp_hat0])
    a = np.concatenate([sc.a_z, sc.a_zperp])
    lo, hi = np.minimum(a0, a) - 0.1 * np.abs(a), np.maximum(a0, a) + 0.1 * np.abs(a)
    m1 = sc.a_z.size
    return sc.with_(parameter_set=KinematicBox(lo[:m1], hi[:m1], lo[m1:], hi[m1:]))


@outcome("bounded-estimates-noisy-kinematic", _robust_check(3.0))
def _(tmp):
    return run(_bounded_paper(_robust()), "kinematic", sensors=NOISE_1PX)


@outcome("dead-zone-noisy-kinematic", _robust_check(3.0))  # 1.26 px
def _(tmp):
    return run(_robust(dead_zone=2.0), "kinematic", sensors=NOISE_1PX)


#: measured: a fixed sigma-modification (0.5 /s towards the initial estimates, everywhere) held
#: these paper-case torque-law runs under noise; the switching leakage acts only outside the
#: sets the truth lies in, and the physical bounds on the paper's a_d are about 15 x its true
#: values: the noise drift (of the depth and dynamic estimates) aborts the run at 18 s (1 px)
#: and at 3.4 s (the long run), with the estimates inside their sets
NOISE_DRIFT = pytest.mark.xfail(strict=True, reason="noise drift inside the sets; no fixed leakage")


@outcome("bounded-estimates-noisy-inverse-jacobian", _robust_check(3.0), marks=(NOISE_DRIFT,))
def _(tmp):
    return run(_bounded_paper(_robust()), "inverse-jacobian", sensors=NOISE_1PX)


@outcome("dead-zone-noisy-inverse-jacobian", _robust_check(3.0))  # 1.18 px
def _(tmp):
    return run(_robust(dead_zone=2.0), "inverse-jacobian", sensors=NOISE_1PX)


# -- the test -------------------------------------------------------------------------------------


@pytest.mark.parametrize("case", [pytest.param(c, id=c.id, marks=c.marks) for c in CASES])
def test_fault(case: Case, tmp_path):
    tmp = str(tmp_path)
    if case.raises is not None:
        assert issubclass(case.raises, E.VisadaptError)
        with pytest.raises(case.raises, match=case.match):
            case.call(tmp)
    else:
        case.check(case.call(tmp), tmp)


def test_catalogue_size():
    assert len(CASES) >= 30
    assert len({c.id for c in CASES}) == len(CASES)


# -- the long run ---------------------------------------------------------------------------------

# the documented measures of docs/reliability.md's long run (measured before issue 12's latency
# compensation, which is off here: with the paper's estimates it was measured worse on this
# run, inverse-Jacobian RMS over the last 30 s 2.88 px against 1.39-1.42 px)
# the paper's own gains: K = 40 I is not sized from M, which the Gram-normalised K1 assumes
# (K = omega_k M(q0)); with it the transpose law reached 307 rad/s at 6.1 s: eq. 35's K1
LONG_RUN_ROBUST = Robustness(ramp_tau=0.0, dead_zone=2.0, normalised_transpose=False)
LONG_RUN_LOOP = LoopOptions.robust(predict_image=False)
LONG_RUNS = [
    # (law, robust measures + velocity filter [s], max after 10 s [px], RMS last 30 s [px])
    # measured over seeds 0-2: max 1.70-1.87, RMS 0.80-0.82
    pytest.param("kinematic", None, 4.0, 1.6, id="paper-kinematic"),
    # bounded estimates, dead zone 2 px and a 0.1 s velocity filter
    pytest.param("inverse-jacobian", 0.1, 6.5, 2.8, id="robust-inverse-jacobian", marks=NOISE_DRIFT),
    # seed 0: max 1.36, RMS 0.51
    pytest.param("transpose-jacobian", 0.1, 5.0, 3.2, id="robust-transpose-jacobian"),
    # (the kinematic law does not use the image velocity) max 1.84-1.86, RMS 1.27-1.28
    pytest.param("kinematic", 0.1, 4.0, 2.6, id="robust-kinematic"),
]


@pytest.mark.parametrize("law", ["inverse-jacobian", "transpose-jacobian"])
def test_paper_mode_torque_laws_abort_under_noise(law):
    """The measured limit, kept honest: with the paper's gains and no robust measure, 0.5 px
    noise with a difference velocity makes the torque laws lose rank of J*^ and abort
    (inverse-Jacobian at 0.68-0.75 s, transpose-Jacobian at 2.76-2.89 s, seeds 0-2); the run
    ends with status "aborted: ..." and keeps its data."""
    res = run(paper(10.0), law, sensors=SensorModel(**LONG_RUN_SENSOR), **CAMERA_60HZ)
    assert res.status.startswith("aborted:"), res.status
    assert res.t[-1] < 6.0 and np.all(np.isfinite(res.x[: res.t.size // 2]))


@pytest.mark.parametrize("law,velocity_filter,max_bound,rms_bound", LONG_RUNS)
def test_long_run_under_camera_imperfections(law, velocity_filter, max_bound, rms_bound):
    """120 s of the paper case (paper gains) with the camera of the reliability issue."""
    sc = paper(120.0)
    sensor = dict(LONG_RUN_SENSOR)
    if velocity_filter is not None:
        sc = _bounded_paper(sc.with_(mode="robust", robust=LONG_RUN_ROBUST, loop=LONG_RUN_LOOP))
        sensor["velocity_filter"] = velocity_filter
    res = run(sc, law, sensors=SensorModel(**sensor), **CAMERA_60HZ)
    assert res.status == "ok", res.status
    assert res.t[-1] == pytest.approx(120.0)
    for name in ("q", "dq", "x", "x_meas", "estimates", "sigma_min", "z_hat"):
        assert np.all(np.isfinite(getattr(res, name))), name
    en, t = res.error_norm, res.t
    assert en[t >= 10.0].max() <= max_bound
    assert np.sqrt(np.mean(en[t >= 90.0] ** 2)) <= rms_bound
