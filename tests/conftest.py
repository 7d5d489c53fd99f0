"""Shared fixtures: the bundled UR5 description and kinematics (loaded once per session)."""

from __future__ import annotations

import pytest

from qpflip.config import RobotConfig, load_robot_config
from qpflip.robot import FingerRobot


@pytest.fixture(scope="session")
def ur5_config() -> RobotConfig:
    return load_robot_config()


@pytest.fixture(scope="session")
def ur5_robot(ur5_config: RobotConfig) -> FingerRobot:
    return FingerRobot(ur5_config)
