"""The default end-effector frame of a URDF given by path: the last frame on the last revolute
joint, so that a gripper's prismatic fingers are off the chain and locked."""

import os
import warnings

import pytest

from visadapt.model import load_robot
from visadapt.model.robot import MimicJointWarning

ARM_WITH_FINGER = """<robot name="two_link_gripper">
  <link name="base"/>
  <link name="l1"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="l2"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="tcp"/>
  <link name="finger"><inertial><mass value="0.1"/><inertia ixx="0.001" iyy="0.001" izz="0.001" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="10" velocity="2"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0 0 0.3"/>
    <axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="10" velocity="2"/></joint>
  <joint name="tcp_joint" type="fixed"><parent link="l2"/><child link="tcp"/><origin xyz="0 0 0.3"/></joint>
  <joint name="finger_joint" type="prismatic"><parent link="l2"/><child link="finger"/>
    <origin xyz="0 0 0.25"/><axis xyz="0 1 0"/><limit lower="0" upper="0.04" effort="20" velocity="0.2"/></joint>
</robot>
"""


def test_a_trailing_prismatic_finger_is_locked_and_the_tool_frame_chosen(tmp_path):
    path = tmp_path / "arm.urdf"
    path.write_text(ARM_WITH_FINGER)
    with pytest.warns(MimicJointWarning, match="finger_joint"):
        robot = load_robot(str(path))
    assert robot.ee_frame == "tcp"
    assert robot.model.nv == 2 and "finger_joint" in robot.locked_joints


def test_an_explicit_frame_on_the_finger_is_still_refused(tmp_path):
    path = tmp_path / "arm.urdf"
    path.write_text(ARM_WITH_FINGER)
    with pytest.raises(Exception, match="prismatic|JointModelP"):
        load_robot(str(path), ee_frame="finger")


def test_franky_sims_shipped_fr3_loads_without_an_ee_frame():
    import franky_sim  # in the dev extra (a missing one fails, never skips)
    urdf = os.path.join(os.path.dirname(franky_sim.__file__), "assets", "fr3.urdf")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MimicJointWarning)
        robot = load_robot(urdf)
    assert robot.ee_frame == "fr3_hand_tcp" and robot.model.nv == 7
