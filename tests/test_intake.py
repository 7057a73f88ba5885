"""URDF intake (issue 13): files from the wild load, fail with one typed line, or warn.

Third-party URDFs come from pybullet's ``pybullet_data`` (zlib licence) and the Robotics
Toolbox's ``rtb-data`` (MIT), both installed by the ``dev`` extra; those tests skip without them.
"""

from __future__ import annotations

import os
import subprocess
import sys
import warnings

import numpy as np
import pytest

from visadapt import errors as E
from visadapt.experiments.scenarios.base import run
from visadapt.experiments.scenarios.generic import arm_scenario
from visadapt.experiments.scenarios.start_pose import HOME, home_configuration, start_pose_score
from visadapt.model.robot import MimicJointWarning, load_robot
from visadapt.model.urdf import MeshWarning

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def chain_urdf(n=3, mass="1.0", inertia="0.01", axis="0 1 0", extra_joint="", visual="",
               name="chain", length=0.4, joint_type="revolute"):
    """A planar chain of n links along z, joints about ``axis``."""
    limit = '<limit lower="-2.9" upper="2.9" effort="100" velocity="5"/>' if joint_type == "revolute" else ""
    links, joints = ['<link name="base"/>'], []
    for i in range(n):
        links.append(
            f'<link name="l{i}"><inertial><origin xyz="0 0 {length / 2}"/><mass value="{mass}"/>'
            f'<inertia ixx="{inertia}" iyy="{inertia}" izz="{inertia}" ixy="0" ixz="0" iyz="0"/>'
            f'</inertial>{visual if i == 0 else ""}</link>')
        parent = "base" if i == 0 else f"l{i - 1}"
        z = 0.0 if i == 0 else length
        joints.append(f'<joint name="j{i}" type="{joint_type}"><parent link="{parent}"/><child link="l{i}"/>'
                      f'<origin xyz="0 0 {z}"/><axis xyz="{axis}"/>{limit}</joint>')
    links.append('<link name="tip"/>')
    joints.append(f'<joint name="tip_joint" type="fixed"><parent link="l{n - 1}"/><child link="tip"/>'
                  f'<origin xyz="0 0 {length}"/></joint>')
    return f'<robot name="{name}">' + "".join(links) + "".join(joints) + extra_joint + "</robot>"


def write(tmp_path, text, name="arm.urdf"):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


# -- validation without yourdfpy ---------------------------------------------------------------

def test_nan_mass_is_an_error_naming_the_link(tmp_path):
    path = write(tmp_path, chain_urdf().replace('<mass value="1.0"/>', '<mass value="nan"/>', 1))
    with pytest.raises(E.InvalidURDF, match=r"link 'l0' <mass value> = 'nan' is not finite"):
        load_robot(path, ee_frame="tip")


@pytest.mark.parametrize("old, new, match", [
    ('<mass value="1.0"/>', '<mass value="-2"/>', r"link 'l0' <mass value> = -2.0 is negative"),
    ('ixx="0.01"', 'ixx="inf"', r"<inertia ixx> = 'inf' is not finite"),
    ('<axis xyz="0 1 0"/>', '<axis xyz="0 1"/>', r"<axis xyz> = '0 1' must be 3 numbers"),
    ('<origin xyz="0 0 0.4"/>', '<origin xyz="0 0 1e999"/>', r"<origin xyz> = '1e999' is not finite"),
    ('upper="2.9"', 'upper="-3"', r"<limit lower> -2.9 > upper -3.0"),
])
def test_bad_numbers_are_typed(tmp_path, old, new, match):
    with pytest.raises(E.InvalidURDF, match=match):
        load_robot(write(tmp_path, chain_urdf().replace(old, new, 1)), ee_frame="tip")


def test_xacro_is_recognised(tmp_path):
    text = chain_urdf().replace('<origin xyz="0 0 0.4"/>', '<origin xyz="0 0 ${l}"/>', 1)
    with pytest.raises(E.XacroFile, match="xacro file"):
        load_robot(write(tmp_path, text), ee_frame="tip")
    with pytest.raises(E.XacroFile, match="expand it first"):
        load_robot(write(tmp_path, chain_urdf(), "arm.urdf.xacro"), ee_frame="tip")
    macro = chain_urdf().replace("</robot>", '<xacro:arm prefix="a"/></robot>').replace(
        '<robot name="chain">', '<robot name="chain" xmlns:xacro="http://www.ros.org/wiki/xacro">')
    with pytest.raises(E.XacroFile):
        load_robot(write(tmp_path, macro), ee_frame="tip")
    # xacro left in a comment of an expanded file (example-robot-data's xarm7 has one) is fine
    commented = chain_urdf().replace("</robot>", "<!-- <link name='${prefix}x'/> --></robot>")
    assert load_robot(write(tmp_path, commented), ee_frame="tip").nv == 3


def test_validation_does_not_import_yourdfpy_or_trimesh():
    code = ("import sys, visadapt; from visadapt.model.robot import load_robot; load_robot('paper_3dof');"
            "print(sorted(m for m in ('yourdfpy', 'trimesh', 'scipy.spatial') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                         env=dict(os.environ, PYTHONPATH=os.path.join(ROOT, "src")))
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


# -- joints: mimic, off the chain -----------------------------------------------------------------

MIMIC = ('<link name="finger"><inertial><mass value="0.1"/><inertia ixx="1e-4" iyy="1e-4" izz="1e-4" '
         'ixy="0" ixz="0" iyz="0"/></inertial></link>'
         '<link name="finger2"><inertial><mass value="0.1"/><inertia ixx="1e-4" iyy="1e-4" izz="1e-4" '
         'ixy="0" ixz="0" iyz="0"/></inertial></link>'
         '<joint name="drive" type="revolute"><parent link="l2"/><child link="finger"/>'
         '<axis xyz="1 0 0"/><limit lower="0" upper="0.8" effort="5" velocity="2"/></joint>'
         '<joint name="follow" type="revolute"><parent link="l2"/><child link="finger2"/>'
         '<axis xyz="1 0 0"/><limit lower="0" upper="0.8" effort="5" velocity="2"/>'
         '<mimic joint="drive" multiplier="-1"/></joint>')


def test_mimic_and_off_chain_joints_are_locked_with_a_warning(tmp_path):
    path = write(tmp_path, chain_urdf(extra_joint=MIMIC))
    with pytest.warns(MimicJointWarning, match=r"mimic joints \['follow'\].*joints \['drive'\] "
                                               r"\(they do not move 'tip'\)"):
        robot = load_robot(path, ee_frame="tip")
    assert robot.nv == 3 and set(robot.locked_joints) == {"follow", "drive"}
    # an explicit lock list is respected, but a mimic joint is never an independent joint
    with pytest.warns(MimicJointWarning, match="follow"):
        robot = load_robot(path, ee_frame="tip", lock=[])
    assert robot.nv == 4 and robot.locked_joints == ("follow",)


def test_mimic_joint_on_the_chain_is_unsupported(tmp_path):
    text = chain_urdf().replace('<limit lower="-2.9" upper="2.9" effort="100" velocity="5"/></joint>'
                                '<joint name="tip_joint"',
                                '<limit lower="-2.9" upper="2.9" effort="100" velocity="5"/>'
                                '<mimic joint="j0"/></joint><joint name="tip_joint"')
    with pytest.raises(E.UnsupportedJoint, match="mimic"):
        load_robot(write(tmp_path, text), ee_frame="tip")


# -- inertia ------------------------------------------------------------------------------------

@pytest.mark.parametrize("mass", ["0", "1.0"], ids=["massless", "point-masses"])
def test_kinematic_law_runs_without_inertia_torque_laws_are_refused(tmp_path, mass):
    text = chain_urdf(mass=mass, inertia="0", axis="1 0 0")
    # point masses: the last one on its own joint axis, so that joint moves no inertia
    text = text.replace('<link name="l2"><inertial><origin xyz="0 0 0.2"/>',
                        '<link name="l2"><inertial><origin xyz="0 0 0"/>')
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        robot = load_robot(write(tmp_path, text), ee_frame="tip", features=[[0, 0, 0.1]])
    assert robot.inertia_problem is not None
    sc = arm_scenario(robot, duration=3.0)
    res = run(sc, "kinematic")
    assert res.status == "ok" and res.error_norm[-1] < 1.0
    for law in ("inverse-jacobian", "transpose-jacobian"):
        with pytest.raises(E.NoUsableInertia, match=r"links 'l0', 'l1', 'l2'.*--controller kinematic"):
            sc.controller(law)


def test_cli_refuses_torque_law_without_inertia_before_simulating(tmp_path, capsys):
    from visadapt.cli.main import main

    path = write(tmp_path, chain_urdf(mass="0", inertia="0", axis="1 0 0"))
    out = tmp_path / "o"  # (massless links: the mass matrix is zero)
    rc = main(["run", "--urdf", path, "--ee-frame", "tip", "--controller", "all", "--out", str(out),
               "--quiet", "--no-plots"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "NoUsableInertia" not in err[0]
    assert err[0].startswith("visadapt: error: the torque laws need the arm's inertia")
    assert not out.exists()  # refused before the output folder was even made


# -- start pose -----------------------------------------------------------------------------------

def test_planar_chain_starts_bent_not_stretched(tmp_path):
    """The point Jacobian of a planar chain has sigma_min = 0 everywhere; the image Jacobian's
    conditioning still tells a bent start from a stretched one."""
    robot = load_robot(write(tmp_path, chain_urdf(n=5, joint_type="continuous")), ee_frame="tip")
    stretched = robot.configuration(np.zeros(5))
    q0 = home_configuration(robot)
    assert start_pose_score(robot, stretched) < 1e-6
    assert start_pose_score(robot, q0) > 0.05
    tip = robot.feature_positions(q0)[0]
    assert np.linalg.norm(tip) < 0.9 * 5 * 0.4  # well inside the 2 m reach


def test_builtin_defaults_by_builtin_name_not_file_name(tmp_path):
    from visadapt.model.catalog import erd_urdf

    src, _ = erd_urdf("panda")
    copy = tmp_path / "panda.urdf"
    copy.write_text(open(src, encoding="utf-8").read())
    builtin = load_robot("panda")
    user = load_robot(str(copy), ee_frame="panda_hand", lock=["panda_finger_joint1", "panda_finger_joint2"],
                      package_dirs=[str(tmp_path)])
    assert builtin.builtin == "panda" and user.builtin is None
    np.testing.assert_allclose(home_configuration(builtin), HOME["panda"])
    assert not np.allclose(home_configuration(user), HOME["panda"])


# -- meshes -------------------------------------------------------------------------------------

def test_missing_and_escaping_meshes_become_placeholders(tmp_path):
    secret = tmp_path / "secret.stl"
    secret.write_text("solid secret\nendsolid secret\n")
    pkg = tmp_path / "pkg"
    (pkg / "arm").mkdir(parents=True)
    visual = ('<visual><geometry><mesh filename="package://arm/missing.dae"/></geometry></visual>'
              '<visual><geometry><mesh filename="package://../secret.stl"/></geometry></visual>'
              '<visual><geometry><mesh filename="../secret.stl"/></geometry></visual>')
    path = write(pkg / "arm", chain_urdf(visual=visual))
    robot = load_robot(path, ee_frame="tip", package_dirs=[str(pkg)])
    with pytest.warns(MeshWarning) as rec:
        geom = robot.geometry("visual")
    msg = str(rec[0].message)
    assert "missing.dae" in msg and "not found" in msg and "outside the package folders" in msg
    assert geom.ngeoms == 3
    assert all(str(secret) not in g.meshPath for g in geom.geometryObjects)


def test_package_dirs_must_be_folders(tmp_path):
    with pytest.raises(E.InputError, match="is not an existing folder"):
        load_robot(write(tmp_path, chain_urdf()), ee_frame="tip", package_dirs=[str(tmp_path / "nope")])
    with pytest.raises(E.InputError, match="must be a list of folders"):
        load_robot(write(tmp_path, chain_urdf()), ee_frame="tip", package_dirs=5)


# -- third-party URDFs --------------------------------------------------------------------------

THIRD_PARTY = [
    ("kuka_iiwa/model.urdf", "lbr_iiwa_link_7", "lbr_iiwa", 7),
    ("franka_panda/panda.urdf", "panda_hand", "panda", 7),
    ("xarm/xarm6_robot.urdf", "link6", "xarm6", 6),
    ("xarm/xarm6_with_gripper.urdf", "link6", "xarm6_with_gripper", 6),
    ("pendulum5.urdf", "link4", "pendulum", 5),
]


@pytest.mark.slow
@pytest.mark.parametrize("rel, ee, name, n", THIRD_PARTY, ids=[c[0] for c in THIRD_PARTY])
def test_third_party_urdfs_converge(rel, ee, name, n):
    pybullet_data = pytest.importorskip("pybullet_data")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MimicJointWarning)
        robot = load_robot(os.path.join(pybullet_data.getDataPath(), rel), ee_frame=ee,
                           features=[[0, 0, 0.1]])
    assert robot.name == name and robot.nv == n  # the <robot name>, not the file name
    sc = arm_scenario(robot, duration=20.0)
    for law in ("kinematic", "inverse-jacobian"):
        s = run(sc, law).summary()
        assert s["status"] == "ok" and s["rms_error_last_5s_px"] < 1.0, (law, s["status"])


RTB = [  # (file under rtbdata/xacro, usable inertia)
    ("kuka_description/kuka_kr16/urdf/kr16_2.urdf", True),
    ("kuka_description/kuka_lbr_iiwa/urdf/lbr_iiwa_14_r820.urdf", False),
    ("unimation_puma560_description/urdf/puma560_robot.urdf", False),
]


@pytest.mark.slow
@pytest.mark.parametrize("rel, inertia", RTB, ids=[os.path.basename(c[0]) for c in RTB])
def test_robotics_toolbox_urdfs(rel, inertia):
    """Industrial arms described without inertia run the kinematic law; the torque laws get
    the typed error before any simulation; arms with inertia run them."""
    rtbdata = pytest.importorskip("rtbdata")
    robot = load_robot(os.path.join(os.path.dirname(rtbdata.__file__), "xacro", rel),
                       features=[[0, 0, 0.1]])
    sc = arm_scenario(robot, duration=20.0)
    laws = ["kinematic", "inverse-jacobian"]
    for law in laws if inertia else laws[:1]:
        s = run(sc, law).summary()
        assert s["status"] == "ok" and s["rms_error_last_5s_px"] < 1.0, (law, s["status"])
    if not inertia:
        with pytest.raises(E.NoUsableInertia, match="links 'link"):
            sc.controller("transpose-jacobian")


def test_start_pose_chosen_for_the_scenario_files_camera():
    """A camera fixed by the file (eye + target) is the one the start pose is chosen for: the
    start image keeps the 60 px margin the desired circle needs."""
    from visadapt.experiments.scenarios.config import scenario_from_dict

    sc, _ = scenario_from_dict({"robot": {"name": "z1", "features": [[0, 0, 0.1]]},
                                "camera": {"eye": [1.18, -0.23, 1.01], "target": [-0.28, 0.24, 0.56]}})
    x0 = sc.camera.project(sc.robot.feature_positions(sc.q0))[0]
    assert 60 <= x0[0] <= 640 - 60 and 60 <= x0[1] <= 480 - 60
    np.testing.assert_allclose(sc.camera.position, [1.18, -0.23, 1.01])
    # (the start pose chosen for the default camera projects at v = 423 px in this one)
