"""Shared fixtures: the bundled UR5 description and kinematics (loaded once per session), and
the xdist group of the tests that use the fixed loopback ports.

The suite runs on pytest-xdist workers (``-n 3 --dist loadgroup`` in pyproject.toml). ur_rtde
connects to the fixed ports 29999/30003/30004, so every test that starts a fake UR controller,
binds or probes one of those ports, or runs the rig rehearsal is put in the one xdist group
``loopback_ports``: xdist runs a group on a single worker, one test after another, so no two of
them ever hold the ports at the same time. A new test of that kind either lives in one of
``LOOPBACK_PORT_FILES``, uses the ``fake_ur`` fixture, or carries
``@pytest.mark.xdist_group(LOOPBACK_PORT_GROUP)`` itself.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING

import pytest

if TYPE_CHECKING:  # imported in the fixtures: the xdist controller, which loads this file but runs
    # no test, starts its workers without first loading Pinocchio (about 0.3 s)
    from qpflip.config import RobotConfig
    from qpflip.servo.robot import FingerRobot

LOOPBACK_PORT_GROUP = "loopback_ports"
LOOPBACK_PORT_FILES = frozenset(
    {
        "test_fake_ur.py",  # the fake UR controller itself (binds 29999/30003/30004)
        "test_ur_backend.py",  # URBackend on ur_rtde; also binds 30004 bare, and expects refusals
        "test_ur_qp_servo.py",  # the QP servo in closed loop on the fake UR
        "test_run_command.py",  # qpflip run on the fakes; expects a refused 127.0.0.1 robot
        "test_rig_rehearsal.py",  # the rig stand-in (fake UR + XELA + MJPEG) and qpflip run on it
    }
)


WORKER_NICENESS = 19
"""Niceness an xdist worker takes on when it reaches a test outside the group (see below)."""
_NICED = pytest.StashKey[bool]()


def in_loopback_group(item: pytest.Item) -> bool:
    """True if ``item`` is in the xdist group of the fixed loopback ports."""
    return any(
        (m.args[0] if m.args else m.kwargs.get("name")) == LOOPBACK_PORT_GROUP
        for m in item.iter_markers("xdist_group")
    )


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Put every test on the fixed UR ports into the one xdist group (module docstring), and
    those tests first: the group is the longest piece of work one worker has to do in order."""
    for item in items:
        groups = {m.args[0] if m.args else m.kwargs.get("name") for m in item.iter_markers("xdist_group")}
        if item.path.name in LOOPBACK_PORT_FILES or "fake_ur" in getattr(item, "fixturenames", ()):
            if groups - {LOOPBACK_PORT_GROUP}:
                raise pytest.UsageError(
                    f"{item.nodeid} uses the fixed loopback ports and must be in the xdist group "
                    f"{LOOPBACK_PORT_GROUP!r} only, not also in {sorted(groups - {LOOPBACK_PORT_GROUP})}"
                )
            if not groups:
                item.add_marker(pytest.mark.xdist_group(LOOPBACK_PORT_GROUP))
    items.sort(key=lambda item: not in_loopback_group(item))  # stable: the order within each part is kept


def pytest_runtest_setup(item: pytest.Item) -> None:
    """On an xdist worker, a test outside the loopback group runs at a lower CPU priority.

    The group's tests are real time (the fake UR streams at 125/500 Hz, its watchdog and the
    backend's 50 ms stale-data check stop a client that falls behind); the other workers'
    simulations must not take the CPU from them. xdist hands the group, first in the queue, to
    one worker as a whole, so a worker that reaches a test outside it has run every group test it
    will get: the lower priority (which an unprivileged process cannot undo) never slows one.
    """
    on_worker = bool(os.environ.get("PYTEST_XDIST_WORKER")) and hasattr(os, "nice")
    if on_worker and not in_loopback_group(item) and not item.config.stash.get(_NICED, False):
        os.nice(WORKER_NICENESS)
        item.config.stash[_NICED] = True


@pytest.fixture(scope="session")
def ur5_config() -> RobotConfig:
    from qpflip.config import load_robot_config

    return load_robot_config()


@pytest.fixture(scope="session")
def ur5_robot(ur5_config: RobotConfig) -> FingerRobot:
    from qpflip.servo.robot import FingerRobot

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
