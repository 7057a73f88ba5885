"""Robot loading (URDF path / example-robot-data name, locks, frames) and the pinhole camera."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pinocchio as pin
import pytest
from conftest import robot

from visadapt.camera.pinhole import PinholeCamera
from visadapt.errors import (
    FloatingBase,
    FrameNotFound,
    InputError,
    InvalidURDF,
    JointNotFound,
    NonFiniteInput,
    PointBehindCamera,
    RobotFileNotFound,
    ShapeError,
    TooFewJoints,
    UnsupportedJoint,
    VisadaptError,
)
from visadapt.model.catalog import UnknownRobotName
from visadapt.model.robot import load_robot

LINK = '<link name="{0}"><inertial><mass value="1"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial></link>'


def urdf(tmp_path, joints, name="arm"):
    """Write a chain URDF: joints = [(type, axis)] -> links l0..ln."""
    links = [LINK.format(f"l{i}") for i in range(len(joints) + 1)]
    js = [
        f'<joint name="j{i + 1}" type="{t}"><parent link="l{i}"/><child link="l{i + 1}"/>'
        f'<origin xyz="0 0 0.3"/><axis xyz="{a}"/><limit lower="-3" upper="3" effort="10" velocity="2"/></joint>'
        for i, (t, a) in enumerate(joints)
    ]
    path = tmp_path / f"{name}.urdf"
    path.write_text(f'<robot name="{name}">' + "".join(links + js) + "</robot>")
    return str(path)


def test_import_is_light():
    code = "import visadapt, sys; print(any(m.split('.')[0] in ('meshcat', 'matplotlib') for m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_panda_fingers_locked_and_features():
    r = robot("panda")
    assert r.nv == 7 and r.locked_joints == ("panda_finger_joint1", "panda_finger_joint2")
    assert r.ee_frame == "panda_hand" and len(r.chain) == 7
    r3 = robot("panda", 3)
    q = r3.neutral()
    data = r3.model.createData()
    pin.framesForwardKinematics(r3.model, data, q)
    M = data.oMf[r3.frame_id]
    np.testing.assert_allclose(r3.feature_positions(q), M.translation + r3.features @ M.rotation.T)


def test_load_from_path_and_custom_frame(tmp_path):
    path = urdf(tmp_path, [("revolute", "0 0 1"), ("revolute", "0 1 0"), ("continuous", "0 1 0")])
    r = load_robot(path, ee_frame="l3")
    assert r.nv == 3 and r.nq == 4 and r.ee_frame == "l3" and r.name == "arm"
    ang = np.array([0.3, -0.2, 1.1])
    np.testing.assert_allclose(r.angles(r.configuration(ang)), ang, atol=1e-12)
    r2 = load_robot(path, lock=["j3"])
    assert r2.nv == 2


def test_paper_arm_gravity_and_fk(rng):
    r = robot("paper_3dof")
    np.testing.assert_allclose(r.model.gravity.linear, [0, 0, -9.8])
    for _ in range(5):
        q = rng.uniform(-np.pi, np.pi, 3)
        rho = 2.1 * np.cos(q[1]) + 1.9 * np.cos(q[1] + q[2])
        expect = [np.cos(q[0]) * rho, np.sin(q[0]) * rho,
                  2.1 + 2.1 * np.sin(q[1]) + 1.9 * np.sin(q[1] + q[2])]
        np.testing.assert_allclose(r.feature_positions(q)[0], expect, atol=1e-12)


@pytest.mark.parametrize("kind", ["missing", "garbage", "badlink", "frame", "lock", "name"])
def test_robot_errors(tmp_path, kind):
    good = urdf(tmp_path, [("revolute", "0 0 1"), ("revolute", "0 1 0")])
    if kind == "missing":
        with pytest.raises(RobotFileNotFound, match="not found: '.*nope.urdf'"):
            load_robot(str(tmp_path / "nope.urdf"))
    elif kind == "garbage":
        p = tmp_path / "bad.urdf"
        p.write_text("<robot name='x'><link name='a'>")
        with pytest.raises(InvalidURDF, match="invalid URDF"):
            load_robot(str(p))
    elif kind == "badlink":
        p = tmp_path / "bad2.urdf"
        p.write_text('<robot name="x">' + LINK.format("a") + '<joint name="j" type="revolute"><parent link="a"/>'
                     '<child link="zz"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>')
        with pytest.raises(InvalidURDF, match="unknown child link 'zz'"):
            load_robot(str(p))
    elif kind == "frame":
        with pytest.raises(FrameNotFound, match="frame 'hand' not found; frames in the model: .*'l2'") as e:
            load_robot(good, ee_frame="hand")
        assert "l2" in e.value.available
    elif kind == "lock":
        with pytest.raises(JointNotFound, match="joint 'j9' not found; joints in the model: 'j1', 'j2'"):
            load_robot(good, lock=["j9"])
    elif kind == "name":
        with pytest.raises(UnknownRobotName, match="unknown robot 'robby'.*'panda'"):
            load_robot("robby")


def test_too_few_dof_prismatic_and_floating(tmp_path):
    with pytest.raises(TooFewJoints, match="at least 2"):
        load_robot(urdf(tmp_path, [("revolute", "0 0 1")], "one"))
    with pytest.raises(UnsupportedJoint, match="joint 'j2' has type JointModelPZ"):
        load_robot(urdf(tmp_path, [("revolute", "0 0 1"), ("prismatic", "0 0 1")], "pri"))
    with pytest.raises(FloatingBase, match="floating base"):
        load_robot(urdf(tmp_path, [("floating", "0 0 1"), ("revolute", "0 0 1"), ("revolute", "0 1 0")], "fl"))


def test_features_shape_error():
    with pytest.raises(ShapeError, match="'features' must have shape"):
        robot("ur5").with_features(np.zeros((2, 2)))


# -- camera -------------------------------------------------------------------------------------


def test_camera_matrices_and_projection(rng):
    cam = PinholeCamera.look_at([2.0, 0.5, 1.0], [0, 0, 0.3], fx=800, fy=760, skew=1.5)
    assert cam.u0 == 320 and cam.v0 == 240
    np.testing.assert_allclose(cam.H, cam.K @ np.hstack([cam.rotation, cam.translation[:, None]]))
    np.testing.assert_allclose(cam.position, [2.0, 0.5, 1.0], atol=1e-12)
    # the target projects to the principal point, and depth = distance along the axis
    np.testing.assert_allclose(cam.project([0, 0, 0.3]), [320, 240], atol=1e-9)
    r = rng.standard_normal((5, 3)) * 0.3
    pc = r @ cam.rotation.T + cam.translation
    u = (cam.fx * pc[:, 0] + cam.skew * pc[:, 1]) / pc[:, 2] + cam.u0
    v = cam.fy * pc[:, 1] / pc[:, 2] + cam.v0
    np.testing.assert_allclose(cam.project(r), np.column_stack([u, v]), rtol=1e-12)
    np.testing.assert_allclose(cam.depth(r), pc[:, 2], rtol=1e-12)
    # eq. 4: dx = N(x) dr / z
    r0, dr = r[0], rng.standard_normal(3)
    h = 1e-6
    fd = (cam.project(r0 + h * dr) - cam.project(r0 - h * dr)) / (2 * h)
    x = cam.project(r0)
    np.testing.assert_allclose(cam.interaction_matrix(x) @ dr / cam.depth(r0), fd, rtol=1e-7)
    assert cam.in_image([320, 240]) and not cam.in_image([700, 10])


def test_camera_errors():
    cam = PinholeCamera(fx=500, fy=500, translation=[0, 0, 1.0])
    with pytest.raises(PointBehindCamera, match="depth -1 m"):
        cam.project([0, 0, -2.0])
    with pytest.raises(PointBehindCamera, match=r"point 1 .*\(depth 0 m\)"):
        cam.project([[0, 0, 0.0], [0, 0, -1.0]])
    with pytest.raises(InputError, match="rotation matrix"):
        PinholeCamera(fx=1, fy=1, rotation=np.diag([1, 1, -1.0]))
    with pytest.raises(InputError, match="nonzero"):
        PinholeCamera(fx=0, fy=1)
    with pytest.raises(InputError, match="coincide"):
        PinholeCamera.look_at([0, 0, 0], [0, 0, 0])
    with pytest.raises(InputError, match="parallel"):
        PinholeCamera.look_at([0, 0, 1], [0, 0, 0], up=(0, 0, 1))
    with pytest.raises(ShapeError, match="'translation' must have shape"):
        PinholeCamera(fx=1, fy=1, translation=[0, 1])
    with pytest.raises(NonFiniteInput):
        PinholeCamera(fx=1, fy=1, translation=[0, np.nan, 1])
    assert issubclass(PointBehindCamera, VisadaptError)


def test_camera_perturbed_is_wrong_by_the_stated_amount(rng):
    cam = PinholeCamera.look_at([1.5, 0, 0.5], [0, 0, 0.4], fx=800)
    bad = cam.perturbed(rng, intrinsics=0.2, position=0.05, angle_deg=5)
    np.testing.assert_allclose(abs(bad.fx / cam.fx - 1), 0.2)
    np.testing.assert_allclose(np.linalg.norm(bad.position - cam.position), 0.05)
    ang = np.degrees(np.arccos((np.trace(bad.rotation @ cam.rotation.T) - 1) / 2))
    np.testing.assert_allclose(ang, 5.0, rtol=1e-9)
