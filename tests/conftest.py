"""Shared fixtures: the bundled UR5 description and kinematics (loaded once per session), and
the xdist group of the tests that use the fixed loopback ports.

The suite runs on pytest-xdist workers (``-n 3 --dist loadgroup`` in pyproject.toml). ur_rtde
connects to the fixed ports 29999/30003/30004, so every test that starts a fake UR controller,
binds or probes one of those ports, or runs the rig rehearsal is put in the one xdist group
``loopback_ports``: xdist runs a group on a single worker, one test after another, so no two of
them ever hold the ports at the same time. A new test of that kind either lives in one of
``LOOPBACK_PORT_FILES``, uses the ``fake_ur`` fixture, or carries
``@pytest.mark.xdist_group(LOOPBACK_PORT_GROUP)`` itself.

With ``QPFLIP_TEST_PRIVATE_LOOPBACK=1`` (a Linux network namespace per worker; it needs root:
:mod:`qpflip.testing.private_loopback`) the group is split in two by file
(``PORT_GROUP_HALVES``: ``loopback_ports`` and ``loopback_ports-b``), and a worker enters a
namespace of its own before its first test of either half: the two halves then run at the same
time on two workers, each on its own 127.0.0.1 with its own ports 29999/30003/30004. It is off by
default: on 2 cores the halves' real-time tests disturb each other (two clean-clone CI runs out
of two failed a 500 Hz test with it; docs/benchmarks.md, "The test suite (issue 15, session 8)");
on a machine with cores to spare it takes the port group from ~86 s to ~48 s.
"""

from __future__ import annotations

import contextlib
import gc
import os
import sys
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING

import pytest

if TYPE_CHECKING:  # imported in the fixtures: the xdist controller, which loads this file but runs
    # no test, starts its workers without first loading Pinocchio (about 0.3 s)
    from qpflip.config import RobotConfig
    from qpflip.servo.robot import FingerRobot

BYTECODE_ENV = "QPFLIP_TEST_BYTECODE"


def write_bytecode_for_the_suite() -> None:
    """Where ``PYTHONDONTWRITEBYTECODE`` is set, let the suite's processes write their bytecode.

    With that variable every process of the suite (the xdist workers, and the ~100 subprocesses
    the CLI, figure, sweep and fake-hardware tests start) compiles qpflip and rewrites the test
    modules' asserts from source: ~3 s of CPU per worker before its first test, ~0.3 s per
    ``qpflip`` subprocess. The suite drops the variable for itself and what it starts, so the
    first process writes ``__pycache__`` beside the sources (git-ignored), as Python does by
    default, and the others read it. (Not ``sys.pycache_prefix``: a prefix also hides the
    installed packages' own bytecode, and on a clean clone the first processes then compiled
    numpy, scipy and the rest inside the real-time tests: two 500 Hz runs stalled on CI.) Set
    ``QPFLIP_TEST_BYTECODE=0`` to keep the variable.

    Session 8 dropped this: with it, clean-clone runs failed a real-time test 4 times in 4. With
    the real-time tests at SCHED_FIFO (``pytest_runtest_protocol``), clean-clone ``.ci/run``
    passed 3 times in 3 with it, its tests taking 79.9 / 88.0 / 79.6 s against 95.5 / 86.3 s
    without, alternated (docs/benchmarks.md, "The test suite (issue 15, session 9)").
    """
    if not sys.dont_write_bytecode or os.environ.get(BYTECODE_ENV) == "0":
        return
    sys.dont_write_bytecode = False
    os.environ.pop("PYTHONDONTWRITEBYTECODE", None)


write_bytecode_for_the_suite()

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


PORT_GROUP_HALVES = {
    # About half of the group's real time each (idle machine, -n 0: 86 s in all). The rehearsal
    # and the QP servo at 500 Hz, the two heaviest real-time clients, share half b, so they never
    # run at once: with the QP servo beside the rehearsal instead, its 500 Hz runs failed in 2 of
    # 2 suites (docs/benchmarks.md, "The test suite (issue 15, session 8)").
    "test_ur_backend.py": "a",
    "test_fake_ur.py": "a",
    "test_run_command.py": "a",
    "test_rig_rehearsal.py": "b",
    "test_ur_qp_servo.py": "b",
}
"""Which half of the port group a file's tests join when the workers have private loopbacks:
half ``a`` keeps the name ``loopback_ports`` (so a test of another file that needs the ports,
through ``fake_ur`` or the mark, joins it), half ``b`` is ``loopback_ports-b``."""
PRIVATE_LOOPBACK_ENV = "QPFLIP_TEST_PRIVATE_LOOPBACK"


def private_loopback_split() -> bool:
    """True if the port group runs in two halves, each worker on a loopback of its own."""
    return os.environ.get(PRIVATE_LOOPBACK_ENV) == "1"


def pytest_configure(config: pytest.Config) -> None:
    """On the xdist controller, before the workers start: check an asked-for split.

    ``QPFLIP_TEST_PRIVATE_LOOPBACK=1`` asks for the two halves; a child process tries a private
    loopback once here, and the run stops with a usage error if there is none (the workers only
    read the variable, so they all group the tests alike).
    """
    if os.environ.get("PYTEST_XDIST_WORKER") or not private_loopback_split():
        return
    if not getattr(config.option, "numprocesses", None):  # no workers (-n 0): nothing to split
        return
    from qpflip.testing.private_loopback import private_loopback_available

    if not private_loopback_available():
        raise pytest.UsageError(
            f"{PRIVATE_LOOPBACK_ENV}=1 asks for a private loopback per worker, but network "
            "namespaces are not available here (they need root on Linux); unset it"
        )


def port_group_of(item: pytest.Item) -> str:
    """The xdist group of a test that uses the fixed loopback ports: ``loopback_ports``, or
    ``loopback_ports-b`` for the second half when the group is split."""
    if private_loopback_split() and PORT_GROUP_HALVES.get(item.path.name) == "b":
        return f"{LOOPBACK_PORT_GROUP}-b"
    return LOOPBACK_PORT_GROUP


WORKER_NICENESS = 19
"""Niceness an xdist worker takes on when it reaches a test outside the group (see below)."""
_NICED = pytest.StashKey[bool]()


def in_loopback_group(item: pytest.Item) -> bool:
    """True if ``item`` is in the xdist group of the fixed loopback ports (or one of its halves)."""
    return any(
        str(m.args[0] if m.args else m.kwargs.get("name")).startswith(LOOPBACK_PORT_GROUP)
        for m in item.iter_markers("xdist_group")
    )


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Put every test on the fixed UR ports into the one xdist group (module docstring), and
    those tests first: the group is the longest piece of work one worker has to do in order."""
    for item in items:
        groups = {m.args[0] if m.args else m.kwargs.get("name") for m in item.iter_markers("xdist_group")}
        uses_ports = item.path.name in LOOPBACK_PORT_FILES or "fake_ur" in getattr(item, "fixturenames", ())
        if uses_ports or LOOPBACK_PORT_GROUP in groups:
            if groups - {LOOPBACK_PORT_GROUP}:
                raise pytest.UsageError(
                    f"{item.nodeid} uses the fixed loopback ports and must be in the xdist group "
                    f"{LOOPBACK_PORT_GROUP!r} only, not also in {sorted(groups - {LOOPBACK_PORT_GROUP})}"
                )
            target = port_group_of(item)
            if target not in groups:
                if groups:  # xdist would join the two names into a third group
                    raise pytest.UsageError(
                        f"{item.nodeid}: {item.path.name}'s tests are put in their xdist group by "
                        "tests/conftest.py; drop the explicit xdist_group mark"
                    )
                item.add_marker(pytest.mark.xdist_group(target))
    items.sort(key=lambda item: not in_loopback_group(item))  # stable: the order within each part is kept


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item: pytest.Item) -> None:
    """Where real-time priority is not permitted: on an xdist worker, a test outside the loopback
    group runs at a lower CPU priority.

    The group's tests are real time (the fake UR streams at 125/500 Hz, its watchdog and the
    backend's 50 ms stale-data check stop a client that falls behind); the other workers'
    simulations must not take the CPU from them. Where SCHED_FIFO is permitted the group runs at
    it (``pytest_runtest_protocol``) and no niceness is needed: a nice-19 worker got ~1.5 % of a
    core beside any other busy process (the suite took 242.5 s instead of 84 s beside one CPU hog
    at nice 0). Otherwise xdist hands the group, first in the queue, to one worker as a whole, so
    a worker that reaches a test outside it has run every group test it will get: the lower
    priority (which an unprivileged process cannot undo) never slows one.
    """
    on_worker = bool(os.environ.get("PYTEST_XDIST_WORKER")) and hasattr(os, "nice")
    if on_worker and private_loopback_split() and in_loopback_group(item):
        _enter_own_loopback(item.config)
    if (
        on_worker
        and not in_loopback_group(item)
        and not item.config.stash.get(_NICED, False)
        and not realtime_permitted(item.config)
    ):
        os.nice(WORKER_NICENESS)
        item.config.stash[_NICED] = True


REALTIME_TEST_PRIORITY = 10
"""SCHED_FIFO priority a loopback-group test runs at (see ``pytest_runtest_protocol``)."""
REALTIME_MARK_PRIORITY = 15
"""SCHED_FIFO priority of a test marked ``realtime`` outside the group: above the group's. Such a
test is light (it sleeps most of its time), while a group test also computes at its priority
(a ``qpflip run`` child starting up, the stand-in's page and camera): at 5, below the group, a
40 fps replay thread was late by whole frames 12 times in 0.6 s on a clean-clone CI run."""
_REALTIME = pytest.StashKey[bool]()


def realtime_priority_of(item: pytest.Item) -> int | None:
    """The SCHED_FIFO priority ``item`` runs at: the group's, the ``realtime`` mark's, or None."""
    if in_loopback_group(item):
        return REALTIME_TEST_PRIORITY
    if item.get_closest_marker("realtime") is not None:
        return REALTIME_MARK_PRIORITY
    return None


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None) -> Iterator[None]:
    """A test of the loopback group, or one marked ``realtime``, runs at real-time priority from
    its fixtures' setup to their teardown, when this process may take it (root, CAP_SYS_NICE or
    RLIMIT_RTPRIO; checked once).

    The rig runs its real-time parts at real-time priority (ur_rtde's guide, docs/hardware.md
    "Cycle timing"); these tests stand in for both ends of such links (the UR's 125/500 Hz
    stream, the XELA pad's 100 Hz, a 30 fps camera) and check them against wall-clock bounds,
    so they do too: the fakes and the ``qpflip run`` children they start, the ur_rtde threads,
    the servers' and readers' threads all inherit the policy. Niceness alone is not enough on 2
    cores: beside three nice-19 CPU hogs the 500 Hz package test's loop skipped a median 228
    packages a second and broke the test's bound in 3 runs of 6, against 6 packages and 0 of 6
    at SCHED_FIFO (``benchmarks/realtime_stream.py``; docs/benchmarks.md, "Real-time
    priority"). What is tested is unchanged; the host's load is taken out of it. A test is
    marked ``realtime`` when it streams through a live server and bounds wall-clock times: it
    must sleep most of the time, for at SCHED_FIFO a test that computes keeps a core from the
    other workers.
    """
    priority = realtime_priority_of(item)
    if priority is None:
        yield
        return
    with collector_paused():
        if not realtime_permitted(item.config):
            yield
            return
        from qpflip.backends.realtime import realtime_priority

        with realtime_priority(priority):
            yield


@contextlib.contextmanager
def collector_paused() -> Iterator[None]:
    """No automatic pass of the garbage collector in this process inside the block.

    A worker's heap (the suite's modules, the libraries its tests import, their objects: 125-165
    thousand tracked objects) takes a full pass 50-70 ms on an idle core and 100-500 ms in a
    busy suite (56 passes, 10.4 s in all in one run), holding the GIL all along: the stand-ins'
    threads in this process (the XELA pad at 100 Hz, whose frames go stale after 100 ms; the
    camera) and an in-process 500 Hz loop stopped for as long. The stand-ins stand in for
    hardware, which has no such pause, and the code under test keeps its own collector policy
    (``URConfig.freeze_heap``: an explicit pass and a freeze at connect). The test's garbage is
    collected by the next automatic pass after it.
    """
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()


def realtime_permitted(config: pytest.Config) -> bool:
    """True if this process may run tests at SCHED_FIFO (tried once, then remembered)."""
    if _REALTIME not in config.stash:
        from qpflip.backends.realtime import realtime_available

        config.stash[_REALTIME] = realtime_available(REALTIME_TEST_PRIORITY)
    return config.stash[_REALTIME]


def pytest_report_header(config: pytest.Config) -> str:
    """Say whether the real-time tests can run at real-time priority here."""
    from qpflip.backends.realtime import realtime_available

    answer = "yes" if realtime_available(REALTIME_TEST_PRIORITY) else "NO (not permitted)"
    return (
        f"qpflip: loopback-group tests at SCHED_FIFO {REALTIME_TEST_PRIORITY}, "
        f"realtime-marked at {REALTIME_MARK_PRIORITY}: {answer}"
    )


_HOST_NETWORK = pytest.StashKey[str]()


def _enter_own_loopback(config: pytest.Config) -> None:
    """Put this test's thread (before its fixtures start servers) on a loopback of its own, once
    per thread: threads and processes it starts share it; the check fails loudly otherwise."""
    from qpflip.testing.private_loopback import enter_private_loopback

    here = os.readlink("/proc/thread-self/ns/net")
    host = config.stash.setdefault(_HOST_NETWORK, here)
    if here == host:
        enter_private_loopback()
        assert os.readlink("/proc/thread-self/ns/net") != host, "still on the machine's network"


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
