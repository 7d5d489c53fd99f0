"""The rig rehearsal end to end: ``qpflip run`` in a child process through the real clients
(ur_rtde -> fake UR controller driving the simulated page, websocket-client -> XELA stand-in,
OpenCV -> MJPEG stream), one short run and one fault. Binds the fixed UR ports 29999/30003/30004."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from qpflip.app.cli import build_parser
from qpflip.config import load_robot_config
from qpflip.testing.rig import RigConfig, RigStandIn
from qpflip.testing.rig_harness import joint_limit_violations, rehearse

pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("rtde_control") is None or importlib.util.find_spec("websocket") is None,
    reason="needs ur_rtde and websocket-client (pip install qpflip[hardware])",
)
LIM = load_robot_config().limits


def test_stand_in_serves_pad_and_camera_and_prints_the_run_line(tmp_path):
    with RigStandIn(RigConfig(book=1, lifetime=30)) as rig:
        args = rig.run_args(tmp_path)
        parsed = build_parser().parse_args(args)  # the printed line is a valid qpflip run line
        assert parsed.camera == rig.camera_url and parsed.xela == rig.xela_url
        assert parsed.shape_target == "183.198,780"
        assert rig.camera_url.startswith("http://127.0.0.1:") and rig.xela_url.startswith("ws://127.0.0.1:")
        state = rig.state()
        assert np.allclose(state["q"], load_robot_config().q_nominal)
        assert state["world"]["steps"] > 0  # the page is stepped by the controller's ticks


def test_short_rehearsal_presses_and_rubs_through_the_real_clients(tmp_path):
    # 7 s of run: Press settles and Rub starts at about 2.5 s; the adaptive restart follows (Return,
    # Press, a second Rub from about 5.6 to 6.4 s), so the 1 Hz status line shows Rub at t=3 and 6 s
    r = rehearse(RigConfig(book=1, lifetime=60), tmp_path / "run", duration=7.0, timeout=50.0)
    assert r.rc == 1, r.stdout + r.stderr[-2000:]  # ends on --duration: "timeout"
    assert r.summary["outcome"] == "timeout", (r.summary, r.final.get("late_ticks"))
    assert {"press", "rub"} <= set(r.stages), r.stages
    assert np.nanmax(r.column("p_s")) > 1000  # the simulated pad felt the press through the websocket
    assert r.summary["camera"]["frames"] > 100  # ~30 fps over OpenCV for the 7 s of the run
    assert r.summary["camera"]["errors"] == 0
    kinds = [e["kind"] for e in r.events]
    assert "speedj_started" in kinds and "protective_stop" not in kinds
    assert joint_limit_violations(r, LIM.q_min, LIM.q_max) == 0
    assert "status: " in r.stderr and "stage=rub" in r.stderr  # the live status line
    assert {"run.csv", "run_summary.json", "run_events.json", "run.png"} <= set(r.files)


def test_xela_frozen_mid_rub_stops_within_the_limits(tmp_path):
    # Injected at the first status line that shows Rub: a Rub lasts ~0.8 s (2.4-3.2 s of run on an
    # idle machine), less than the 1 Hz status line's period, so "1 s into Rub" would fall in the
    # second Rub (6 s), or in none when a loaded host shifts the stages (a CI run, session 9)
    r = rehearse(
        RigConfig(book=1, lifetime=60), tmp_path / "run", fault="xela_frozen", after=0.0, timeout=50.0
    )
    # (late_ticks: ticks the fake controller ran a tick or more late, which tells a stalled
    # controller from a client that fell behind when the run trips on frozen data)
    assert r.fault_stage == "rub", f"{r.stderr[-2000:]}\nlate ticks: {r.final.get('late_ticks')}"
    assert r.rc == 1
    assert r.summary["outcome"] == "tripped" and r.summary["reason"] == "tactile frame is stale", (
        r.summary,
        r.final.get("late_ticks"),
    )
    assert "tactile frame is stale" in r.stdout
    assert r.final["qd"] == [0.0] * 6  # at rest
    assert joint_limit_violations(r, LIM.q_min, LIM.q_max) == 0
    assert {"run.csv", "run_summary.json", "run_events.json", "run.png"} <= set(r.files)


def test_rig_command_at_rt_priority_runs_the_stand_in_at_fifo_and_prints_it_in_the_run_line():
    import os
    import subprocess
    import sys
    import time
    from pathlib import Path

    from qpflip.backends.realtime import realtime_available

    if not realtime_available(12):
        pytest.skip("SCHED_FIFO not permitted here")
    command = ["rig", "--book", "1", "--lifetime", "20", "--rt-priority", "12"]
    rig = subprocess.Popen(
        [sys.executable, "-m", "qpflip.app.cli", *command],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert rig.stdout is not None
        banner, _, line = rig.stdout.readline(), rig.stdout.readline(), rig.stdout.readline()
        assert "SCHED_FIFO 12" in banner, banner
        assert line.rstrip().endswith("--rt-priority 12"), line
        deadline = time.monotonic() + 10.0
        children: list[int] = []
        while not children and time.monotonic() < deadline:
            listed = Path(f"/proc/{rig.pid}/task/{rig.pid}/children").read_text()
            children = [int(c) for c in listed.split()]
            time.sleep(0.05)
        assert children, "the stand-in started no controller process"
        policies = {(os.sched_getscheduler(c), os.sched_getparam(c).sched_priority) for c in children}
        assert policies == {(os.SCHED_FIFO, 12)}, policies
    finally:
        rig.terminate()
        rig.wait(timeout=20)
