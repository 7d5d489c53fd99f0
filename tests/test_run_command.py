"""``qpflip run`` against the loopback fakes: the dry run reads and logs, and moves nothing."""

from __future__ import annotations

import csv
import importlib.util
import json
import os

import numpy as np
import pytest

from qpflip.app.cli import main
from qpflip.backends.realtime import realtime_available
from qpflip.config import load_robot_config
from qpflip.testing import FakeUR, FakeURConfig
from qpflip.testing.fake_xela import FakeXela, FakeXelaConfig

needs_ur_rtde = pytest.mark.skipif(
    importlib.util.find_spec("rtde_control") is None,
    reason="ur_rtde is not installed (pip install qpflip[hardware])",
)


@pytest.fixture
def fakes():
    robot = load_robot_config()
    lim = robot.limits
    ur = FakeUR(
        FakeURConfig(
            version=(3, 15, 7, 106331),
            q0=tuple(robot.q_nominal.tolist()),
            q_min=tuple(lim.q_min.tolist()),
            q_max=tuple(lim.q_max.tolist()),
            max_lifetime=30.0,
        )
    ).start()
    xela = FakeXela(FakeXelaConfig(max_lifetime=30.0))
    try:
        yield ur, xela
    finally:
        xela.close()
        ur.close()
        assert ur.returncode is not None, "fake controller process left behind"


@needs_ur_rtde
def test_dry_run_reads_logs_and_sends_nothing(fakes, tmp_path, capsys):
    ur, xela = fakes
    q0 = np.array(ur.state()["q"])
    # at real-time priority where permitted (it is given back at the end: checked below)
    priority = ["--rt-priority", "15"] if realtime_available(15) else []
    before = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority
    rc = main(
        [
            "run",
            "--robot",
            "127.0.0.1",
            "--xela",
            xela.url,
            "--dry-run",
            "--duration",
            "1.0",
            "--out",
            str(tmp_path),
            *priority,
        ]
    )
    assert (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority) == before
    captured = capsys.readouterr()
    out = captured.out
    assert rc == 0, out + captured.err
    assert "none sent" in out
    summary = json.loads((tmp_path / "run_summary.json").read_text())
    assert summary["rt_priority"] == (15 if priority else 0)
    rows = list(csv.DictReader((tmp_path / "run.csv").open()))
    assert len(rows) > 100  # ~1 s at 125 Hz, after the tare
    assert any(float(r["qd_cmd2"] or 0) != 0.0 or float(r["v_v"] or 0) > 0 for r in rows)  # it would approach
    kinds = ur.event_kinds()
    assert "speedj" not in " ".join(kinds).lower()
    assert np.allclose(np.array(ur.state()["q"]), q0)  # nothing moved


def test_unreachable_robot_is_a_clear_error_and_nothing_moves(tmp_path, capsys):
    with FakeXela(FakeXelaConfig(max_lifetime=10.0)) as xela:
        rc = main(["run", "--robot", "127.0.0.1", "--xela", xela.url, "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 2
    assert "qpflip run: error:" in err and "127.0.0.1" in err


def test_unwritable_output_folder_fails_before_connecting(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    rc = main(["run", "--robot", "127.0.0.1", "--out", str(blocker / "sub")])
    assert rc == 2
    assert "not writable" in capsys.readouterr().err


@pytest.mark.parametrize("value", ["100", "-1", "1.5", "high"])
def test_rt_priority_outside_0_to_99_is_a_usage_error(value, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["run", "--robot", "127.0.0.1", "--rt-priority", value])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "--rt-priority: must be an integer >= 0 and <= 99" in err, err
