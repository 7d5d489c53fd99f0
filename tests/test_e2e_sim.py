"""End to end in simulation: one book of each stiffness class through Press -> Rub -> Up ->
Shape Control (the lifted page held until Done).

The controller sees only the simulated rig's observations (joint state, XELA-like frames); the
judgement reads the logged joint trajectory, the events and the force ceiling afterwards.
"""

from __future__ import annotations

import numpy as np
import pytest

from qpflip.app.episodes import TABLE1_TOLERANCE, run_sim_episode
from qpflip.control.controller import ControllerConfig
from qpflip.control.stage_config import StageConfig
from qpflip.servo.robot import FingerRobot


@pytest.fixture(scope="module")
def kinematics(ur5_config):
    return FingerRobot(ur5_config)


@pytest.mark.parametrize("book", [1, 3, 5], ids=["low", "medium", "high"])
def test_book_flips_with_adaptive_restarts_within_limits(book, ur5_config, kinematics):
    episode = run_sim_episode(
        book, robot=ur5_config, kinematics=kinematics, controller_config=ControllerConfig(max_duration=200.0)
    )
    s = episode.summary
    reached = s["stages_reached"]
    assert reached[:3] == ["press", "rub", "return"], reached
    assert "up" in reached, (s["outcome"], s["reason"])
    rub_end = [e for e in episode.log.events if e["from"] == "rub" and e["to"] == "up"]
    assert rub_end and rub_end[0]["reason"] == "mu reached 0"
    assert s["rub_trials"] >= 2, "the adaptive logic should restart at least once from 0P_des"
    assert abs(s["p_des_1_error"]) <= TABLE1_TOLERANCE, (s["p_des_1"], s["paper_p_des_1"])
    assert s["p_des_3"] == pytest.approx(0.5 * s["p_des_1"])
    assert s["joint_limit_violations"] == 0
    assert s["max_p_s"] <= s["p_max"]
    assert not np.any(episode.backend.read().qd)  # brought to rest, then stopped
    # Up hands over to Shape Control, which holds the lifted page (no shape hook: P_des held)
    # for shape_duration, in contact on every cycle, and ends Done.
    assert s["outcome"] == "done", (s["outcome"], s["reason"])
    stage = episode.log.column("stage")
    in_shape = np.array([x == "shape" for x in stage])
    assert in_shape.sum() * episode.backend.period >= 0.95 * StageConfig().shape_duration
    contact = episode.log.column("contact")[in_shape]
    assert np.all(contact == 1.0), "the pad lost the page during Shape Control"
    assert episode.backend.contact.separated, "the page must still be off the block at the end"
