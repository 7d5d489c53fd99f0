"""The controller writes each log row in the order of ``qpflip.control.log.SCALAR_COLUMNS``.

A short simulated episode is recorded and its columns are checked against what they must hold:
the finger position against forward kinematics of the logged joints, the stage and servo status
against their enums, the tactile and adaptive columns against their ranges.
"""

from __future__ import annotations

import numpy as np

from qpflip.app.episodes import run_sim_episode
from qpflip.config import load_robot_config
from qpflip.control.controller import ControllerConfig
from qpflip.control.log import SCALAR_COLUMNS
from qpflip.control.stage_config import Stage
from qpflip.servo.qp import ServoStatus
from qpflip.servo.robot import FingerRobot


def test_logged_columns_hold_what_their_names_say() -> None:
    episode = run_sim_episode(1, controller_config=ControllerConfig(max_duration=3.0))
    log = episode.log
    n = len(log.column("t"))
    assert n > 100
    stages = {s.value for s in Stage} | {"stopping"}
    assert set(log.column("stage")) <= stages
    statuses = [s for s in log.column("servo_status") if s is not None]
    assert statuses and {str(s) for s in statuses} <= {s.value for s in ServoStatus}
    assert set(np.unique(log.column("contact")[log.column("stage") != "stopping"])) <= {0, 1}
    assert np.nanmax(log.column("p_des")) >= 1000.0  # the adaptive force starts at 0P_des = 1000
    robot = FingerRobot(load_robot_config())
    q = np.column_stack([log.column(f"q{i}") for i in range(6)]).astype(float)
    finger = np.column_stack([log.column(c) for c in ("finger_x", "finger_y", "finger_z")]).astype(float)
    for k in range(0, n, max(n // 20, 1)):
        if np.isfinite(finger[k]).all():
            position = robot.finger_pose(q[k]).translation
            np.testing.assert_allclose(finger[k], position, atol=1e-9)
    assert SCALAR_COLUMNS[0] == "t" and len(set(SCALAR_COLUMNS)) == len(SCALAR_COLUMNS)


def test_log_rows_are_left_to_the_garbage_collector_as_atoms() -> None:
    """Every row holds only floats, ints, str and None, so CPython's collector untracks it at
    its first pass. One tracked value in a row (the servo status as an enum member did this)
    keeps all rows tracked, and each gen-1 pass walks thousands of them: 6-15 ms inside one
    control cycle, the simulated episodes' only cycles over 4 ms, and as long on the rig."""
    import gc

    episode = run_sim_episode(1, controller_config=ControllerConfig(max_duration=3.0))
    rows = episode.log.rows
    assert len(rows) > 100
    gc.collect()
    tracked = [i for i, row in enumerate(rows) if gc.is_tracked(row)]
    assert tracked == [], [type(v).__name__ for v in rows[tracked[0]] if gc.is_tracked(v)]
    assert {type(v) for row in rows for v in row} <= {float, int, str, bool, type(None)}
