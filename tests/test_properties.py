"""Hypothesis properties of the regressors on randomly generated arms.

Each example is a serial arm with 2 to 7 revolute (or continuous) joints: random joint axes
(axis-aligned or arbitrary unit vectors), random placement offsets and rotations, random
inertias, a fixed ``tip`` link and 1 to 3 feature points on it. The arm is built as a
``yourdfpy.URDF`` object, written to a temporary file with yourdfpy's writer and loaded back
through :func:`visadapt.model.robot.load_robot`, so the whole pipeline URDF -> Pinocchio ->
regressors is exercised. A fixed camera looks at the base from 3 x the arm's reach, so every
feature point has depth >= 2 x reach > 0 in every configuration.

Properties (relative error <= 1e-9: max |a - b| over the magnitude of the quantity compared,
with a floor of 1e-3 of its a-priori bound for velocities that may be near zero):

* depth from the generic regressors == camera depth of the forward-kinematics points (eq. 7);
* J_perp xi and J_z xi == Dbar rdot and d3^T rdot with rdot from the frame Jacobian (eqs. 5-6);
* Y_d(q, dq, zeta, dzeta) a_d == M(q) dzeta + C(q, dq) zeta + g(q) with M, C, g from
  ``pin.crba``, ``pin.computeCoriolisMatrix`` and ``pin.computeGeneralizedGravity`` (eq. 28).
"""

from __future__ import annotations

import os
import tempfile

import numpy as np
import pinocchio as pin
import yourdfpy
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation
from yourdfpy.urdf import Inertial, Joint, Limit, Link, Robot

from visadapt.camera.pinhole import PinholeCamera
from visadapt.model.robot import load_robot
from visadapt.regressors import image as im
from visadapt.regressors import unknowns as P
from visadapt.regressors.dynamic import DynamicRegressor
from visadapt.regressors.image import ImageRegressor

RTOL = 1e-9
SETTINGS = settings(max_examples=25, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

# -- strategies ----------------------------------------------------------------------------------


def _grid(lo: float, hi: float, step: float):
    """Floats on a grid (exact zeros included, no subnormals): offsets that a URDF would hold."""
    return st.integers(int(round(lo / step)), int(round(hi / step))).map(lambda k: k * step)


def _vec3(lo, hi, step):
    return st.tuples(_grid(lo, hi, step), _grid(lo, hi, step), _grid(lo, hi, step))


ALIGNED = [(1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0), (0.0, 0.0, -1.0), (0.0, -1.0, 0.0)]
unit_axis = st.one_of(
    st.sampled_from(ALIGNED),
    _vec3(-1.0, 1.0, 1e-3).filter(lambda v: np.linalg.norm(v) > 0.1),
)

joint_spec = st.fixed_dictionaries({
    "type": st.sampled_from(["revolute", "revolute", "revolute", "continuous"]),
    "axis": unit_axis,
    "xyz": _vec3(-0.5, 0.5, 1e-3),
    "rpy": _vec3(-np.pi, np.pi, 1e-3),
    "mass": _grid(0.1, 5.0, 1e-3),
    "box": _vec3(0.02, 0.6, 1e-3),  # inertia of a box of these sides (physically consistent)
    "com": _vec3(-0.3, 0.3, 1e-3),
    "com_rpy": _vec3(-np.pi, np.pi, 1e-3),
})

arm_spec = st.fixed_dictionaries({
    "joints": st.lists(joint_spec, min_size=2, max_size=7),
    "tip": _vec3(-0.4, 0.4, 1e-3),
    "features": st.lists(_vec3(-0.2, 0.2, 1e-3), min_size=1, max_size=3),
    "seed": st.integers(0, 2**31 - 1),
})


# -- building the arm ----------------------------------------------------------------------------


def _pose(xyz, rpy) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()
    T[:3, 3] = xyz
    return T


def build_urdf(spec: dict, path: str) -> None:
    """Write the arm of ``spec`` with yourdfpy's writer."""
    links = [Link("base")]
    joints = []
    for i, js in enumerate(spec["joints"]):
        a, b, c = js["box"]
        m = js["mass"]
        inertia = m / 12.0 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
        links.append(Link(f"link{i + 1}", inertial=Inertial(
            origin=_pose(js["com"], js["com_rpy"]), mass=m, inertia=inertia)))
        axis = np.asarray(js["axis"], dtype=float)
        limit = Limit(effort=50.0, velocity=5.0,
                      lower=-3.0 if js["type"] == "revolute" else None,
                      upper=3.0 if js["type"] == "revolute" else None)
        joints.append(Joint(
            f"joint{i + 1}", type=js["type"], parent="base" if i == 0 else f"link{i}",
            child=f"link{i + 1}", origin=_pose(js["xyz"], js["rpy"]),
            axis=axis / np.linalg.norm(axis), limit=limit))
    n = len(spec["joints"])
    links.append(Link("tip"))
    joints.append(Joint("tip_joint", type="fixed", parent=f"link{n}", child="tip",
                        origin=_pose(spec["tip"], (0.0, 0.0, 0.0))))
    urdf = yourdfpy.URDF(robot=Robot("random_arm", links=links, joints=joints),
                         build_scene_graph=False, load_meshes=False)
    urdf.write_xml_file(path)


def load_arm(spec: dict, events: bool = True):
    """(robot, camera, rng): the arm loaded through visadapt, a camera at 3 x its reach
    (``events``: report the arm's structure to Hypothesis' statistics)."""
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "random_arm.urdf")
        build_urdf(spec, path)
        robot = load_robot(path, ee_frame="tip", features=np.array(spec["features"]))
    assert robot.nv == len(spec["joints"])
    if events:
        event(f"n = {robot.nv}, {robot.n_features} point(s)")
        event(f"{robot.nq - robot.nv} continuous joint(s)")
        unaligned = sum(robot.model.joints[j].shortname().endswith("Unaligned")
                        for j in robot.chain)
        event(f"{unaligned} unaligned axis joint(s)")
    reach = sum(np.linalg.norm(b) for b in P.robot_translations(robot))
    reach = max(float(reach), 0.1)
    direction = np.array([0.62, -0.48, 0.55])
    direction /= np.linalg.norm(direction)
    camera = PinholeCamera.look_at(3.0 * reach * direction, np.zeros(3), fx=820.0, fy=780.0,
                                   skew=1.5)
    return robot, camera, np.random.default_rng(spec["seed"])


def rel(a, b, scale: float) -> float:
    """max |a - b| relative to the magnitude ``scale`` of the compared quantity."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.abs(a - b).max()) / max(float(np.abs(b).max()), scale, 1e-300)


# -- properties ----------------------------------------------------------------------------------


@SETTINGS
@given(arm_spec)
def test_depth_matches_camera_depth_of_fk_points(spec):
    robot, camera, rng = load_arm(spec)
    reg = ImageRegressor(robot, P.camera_generic(), P.kinematics_generic(robot))
    a_z, _ = reg.coordinates(camera)
    for _ in range(3):
        q = robot.random_configuration(rng)
        z_true = camera.depth(robot.feature_positions(q))
        assert np.all(z_true > 0)
        z = im.depth(reg.evaluate(q), a_z)
        assert rel(z, z_true, 0.0) <= RTOL


@SETTINGS
@given(arm_spec)
def test_J_perp_and_J_z_against_frame_jacobian(spec):
    robot, camera, rng = load_arm(spec)
    reg = ImageRegressor(robot, P.camera_generic(), P.kinematics_generic(robot))
    a_z, a_perp = reg.coordinates(camera)
    model, data = robot.model, robot.model.createData()
    D = camera.D
    reach = max(float(sum(np.linalg.norm(b) for b in P.robot_translations(robot))), 0.1)
    for _ in range(3):
        q = robot.random_configuration(rng)
        xi = rng.standard_normal(robot.nv)
        terms = reg.evaluate(q)
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        J6 = pin.getFrameJacobian(model, data, robot.frame_id, pin.LOCAL_WORLD_ALIGNED)
        R = data.oMf[robot.frame_id].rotation
        Jp, Jz = im.J_perp(terms, a_perp), im.J_z(terms, a_z)
        # floors of the relative error: 1e-3 of the bound |D_rows| reach |xi| of the quantity
        bound = reach * np.linalg.norm(xi) * 1e-3
        scale_p, scale_z = np.linalg.norm(D[:2]) * bound, np.linalg.norm(D[2]) * bound
        for k, c in enumerate(robot.features):
            rdot = J6[:3] @ xi + np.cross(J6[3:] @ xi, R @ c)
            assert rel(Jp[k] @ xi, D[:2] @ rdot, scale_p) <= RTOL
            assert rel(Jz[k] @ xi, D[2] @ rdot, scale_z) <= RTOL
        # the regressor form of eq. 10: J_perp xi = Jp0 xi + Y_perp(q, xi) a_perp (m2 = 0, an
        # arm whose every translation is zero, is test_regressors_with_no_unknowns below)
        if reg.m2:
            lhs = (terms.Jp0 @ xi).ravel() + im.Y_z_perp(terms, xi) @ a_perp
            assert rel(lhs, (Jp @ xi).ravel(), scale_p) <= RTOL


@SETTINGS
@given(arm_spec)
def test_dynamic_regressor_against_crba_coriolis_gravity(spec):
    robot, _, rng = load_arm(spec)
    model, data = robot.model, robot.model.createData()
    dyn = DynamicRegressor(model)
    a_d = dyn.true_parameters(model)
    for _ in range(3):
        q = robot.random_configuration(rng)
        dq, zeta, dzeta = rng.standard_normal((3, robot.nv))
        M = pin.crba(model, data, q).copy()
        M = np.triu(M) + np.triu(M, 1).T  # crba fills the upper triangle
        C = pin.computeCoriolisMatrix(model, data, q, dq).copy()
        g = pin.computeGeneralizedGravity(model, data, q).copy()
        expect = M @ dzeta + C @ zeta + g
        scale = max(np.abs(M @ dzeta).max(), np.abs(C @ zeta).max(), np.abs(g).max())
        assert rel(dyn.compute(q, dq, zeta, dzeta) @ a_d, expect, scale) <= RTOL


def test_regressors_with_no_unknowns():
    """Zero-size parameter vectors: Y_z_perp must be (2N, 0), not raise."""
    spec = {"joints": [{"type": "revolute", "axis": (1.0, 0.0, 0.0), "xyz": (0.0, 0.0, 0.0),
                        "rpy": (0.0, 0.0, 0.0), "mass": 0.1, "box": (0.02, 0.02, 0.02),
                        "com": (0.0, 0.0, 0.0), "com_rpy": (0.0, 0.0, 0.0)}] * 2,
            "tip": (0.0, 0.0, 0.0), "features": [(0.0, 0.0, 0.0)], "seed": 0}
    robot, camera, _ = load_arm(spec, events=False)
    reg = ImageRegressor(robot, P.camera_generic(), P.kinematics_generic(robot))
    assert reg.m2 == 0
    terms = reg.evaluate(robot.neutral())
    assert im.Y_z_perp(terms, np.ones(robot.nv)).shape == (2, 0)
