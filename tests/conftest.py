"""Shared fixtures: the bundled UR5 description and kinematics (loaded once per session)."""

from __future__ import annotations

from collections.abc import Callable, Iterator

import pytest

from qpflip.config import RobotConfig, load_robot_config
from qpflip.servo.robot import FingerRobot


@pytest.fixture(scope="session")
def ur5_config() -> RobotConfig:
    return load_robot_config()


@pytest.fixture(scope="session")
def ur5_robot(ur5_config: RobotConfig) -> FingerRobot:
    return FingerRobot(ur5_config)


@pytest.fixture
def fake_ur() -> Iterator[Callable[..., object]]:
    """Start loopback fake UR controllers on demand (``fake_ur(FakeURConfig(...))``); every one
    is ended, and checked gone, afterwards."""
    from qpflip.testing import FakeUR

    started: list[FakeUR] = []

    def start(config) -> FakeUR:
        f = FakeUR(config).start()
        started.append(f)
        return f

    yield start
    for f in started:
        f.close()
        assert f.returncode is not None, "fake controller process left behind"
