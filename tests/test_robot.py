"""Finger kinematics: FK = tool0 * offset; the LOCAL Jacobian matches finite differences."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from qpflip.config import parse_robot_config
from qpflip.servo.robot import FingerRobot, finger_placement


def test_finger_fk_is_tool0_composed_with_the_configured_offset(ur5_config, ur5_robot):
    rng = np.random.default_rng(1)
    offset = finger_placement(ur5_config)
    assert np.allclose(offset.translation, [0, 0, 0.15])
    for _ in range(20):
        q = rng.uniform(ur5_config.limits.q_min, ur5_config.limits.q_max)
        expected = ur5_robot.tool_pose(q) * offset
        got = ur5_robot.finger_pose(q)
        assert np.allclose(got.homogeneous, expected.homogeneous, atol=1e-12)
        pose, _ = ur5_robot.kinematics(q)
        assert np.allclose(pose.homogeneous, expected.homogeneous, atol=1e-12)


def test_offset_and_rotation_from_the_file_are_applied(ur5_config):
    import tomllib

    from qpflip.config import ROBOTS_DIR

    doc = tomllib.loads((ROBOTS_DIR / "ur5.toml").read_text())
    doc["finger"]["stick_length"] = 0.2
    doc["finger"]["pad_offset"] = [0.01, -0.02, 0.003]
    doc["finger"]["rpy"] = [0.0, 0.0, np.pi / 2]
    robot = FingerRobot(parse_robot_config(doc))
    q = ur5_config.q_nominal
    rel = robot.tool_pose(q).inverse() * robot.finger_pose(q)
    assert np.allclose(rel.translation, [0.01, -0.02, 0.203], atol=1e-12)
    assert np.allclose(rel.rotation, pin.rpy.rpyToMatrix(0, 0, np.pi / 2), atol=1e-12)


def test_nominal_posture_points_the_finger_down(ur5_config, ur5_robot):
    pose = ur5_robot.finger_pose(ur5_config.q_nominal)
    assert pose.rotation[:, 2] == pytest.approx([0, 0, -1], abs=1e-6)  # z_F (pressing) = -z_W
    assert pose.translation[2] > 0.05  # above the table


def test_local_jacobian_matches_finite_differences(ur5_config, ur5_robot):
    rng = np.random.default_rng(2)
    q = ur5_config.q_nominal + rng.uniform(-0.3, 0.3, 6)
    pose0, J = ur5_robot.kinematics(q)
    pose0 = pin.SE3(pose0)
    J = J.copy()
    eps = 1e-7
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = eps
        pose1 = ur5_robot.finger_pose(q + dq)
        twist = pin.log6(pose0.inverse() * pose1).vector / eps  # body (LOCAL) twist
        assert np.allclose(J[:, i], twist, atol=1e-5)


def test_taxel_layout_is_row_major_from_top_left(ur5_robot):
    p = ur5_robot.taxel_positions()
    assert p.shape == (16, 3)
    assert p[0, 1] < 0 and p[3, 1] > 0  # first row: left to right along +y_F
    assert p[0, 0] > p[12, 0]  # rows run along -x_F
    assert np.allclose(p[:, 1].reshape(4, 4)[:, 0], -1.5 * 0.0047)


def test_clone_shares_the_model_but_not_the_workspace(ur5_config, ur5_robot):
    other = ur5_robot.clone()
    assert other.model is ur5_robot.model and other.data is not ur5_robot.data
    q = ur5_config.q_nominal + 0.1
    assert np.allclose(other.finger_pose(q).homogeneous, ur5_robot.finger_pose(q).homogeneous)
