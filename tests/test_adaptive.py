"""Adaptive press force (sec. III-D): effective rubbing, dP raises, sliding counter, 1P/3P."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qpflip.control.adaptive import AdaptivePressForce, FingerPose, distance, rotation_about_x
from qpflip.control.stage_config import StageConfig
from qpflip.errors import ConfigError, NonFiniteInputError, ShapeError

CFG = StageConfig(
    p_des_0=1000.0,
    dp=150.0,
    dp_fraction=1.0,  # the paper's constant dP
    ineffective_interval=0.1,
    slide_threshold=0.01,
    effective_rubbing="paper",  # these tests are the paper's literal rule
    p_des_limit=1500.0,
    p_max=15000.0,
)
C = CFG.delta_alpha_c


def rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


@settings(max_examples=50, deadline=None)
@given(st.floats(-3.0, 3.0), st.floats(-3.0, 3.0), st.floats(-3.0, 3.0))
def test_alpha_is_the_body_rotation_about_x(a: float, b: float, base: float) -> None:
    r0 = ry(base) @ rx(0.3)  # any start orientation of F in the world
    assert rotation_about_x(r0 @ rx(b), r0 @ rx(b + a)) == pytest.approx(
        math.remainder(a, 2 * math.pi), abs=1e-9
    )


def test_alpha_ignores_rotation_about_other_axes() -> None:
    r0 = np.eye(3)
    assert rotation_about_x(r0, ry(0.2)) == pytest.approx(0.0, abs=1e-12)
    assert rotation_about_x(r0, rx(0.1) @ ry(0.05)) == pytest.approx(0.1, abs=2e-3)


def test_finger_pose_validation_and_from_matrix() -> None:
    m = np.eye(4)
    m[:3, 3] = [0.1, 0.2, 0.3]
    pose = FingerPose.from_matrix(m)
    assert pose.position.tolist() == [0.1, 0.2, 0.3]
    assert distance(pose.position, np.zeros(3)) == pytest.approx(math.sqrt(0.14))
    with pytest.raises(ShapeError):
        FingerPose(np.zeros(2), np.eye(3))
    with pytest.raises(ShapeError):
        FingerPose.from_matrix(np.eye(3))
    with pytest.raises(NonFiniteInputError):
        FingerPose(np.array([0.0, math.nan, 0.0]), np.eye(3))


def test_ineffective_intervals_raise_p_des_by_dp() -> None:
    a = AdaptivePressForce(CFG)
    assert a.begin_press() == 1000.0
    a.begin_rub(1.0)
    assert a.trials == 1
    assert a.rub_step(1.05, 0.0, 0.0).raised == 0
    assert a.rub_step(1.1, 0.0, 0.0).raised == 1
    assert a.p_des == 1150.0
    assert a.rub_step(1.15, 0.0, 0.0).raised == 0
    assert a.rub_step(1.31, 0.0, 0.0).raised == 2  # a late cycle catches up on missed intervals
    assert a.p_des == 1450.0


def test_effective_rubbing_is_latched_and_stops_raises_and_restarts() -> None:
    a = AdaptivePressForce(CFG)
    a.begin_rub(0.0)
    step = a.rub_step(0.1, -1.01 * C, 0.0)  # an interval ends in the cycle it turns effective
    assert step.became_effective and step.raised == 0 and not step.restart
    assert a.p_des == 1000.0
    later = a.rub_step(0.5, 0.0, 1.0)  # finger turned back, slid far: still effective
    assert not later.became_effective and later.raised == 0 and not later.restart
    assert a.effective


def test_sliding_counter_restarts_with_latest_p_des() -> None:
    a = AdaptivePressForce(CFG)
    a.begin_rub(0.0)
    assert not a.rub_step(0.05, C, 0.0099).restart  # exactly delta_alpha_c is not effective
    step = a.rub_step(0.1, 0.0, 0.01)  # raise due and counter tripped in the same cycle
    assert step.raised == 1 and step.restart
    assert a.restart() == 1150.0
    assert a.begin_press() == 1150.0
    a.begin_rub(1.0)
    assert a.trials == 2 and not a.effective


def test_raise_beyond_limit_is_reported_not_applied() -> None:
    a = AdaptivePressForce(CFG)
    a.begin_rub(0.0)
    a.rub_step(0.3, 0.0, 0.0)  # 1000 -> 1450
    step = a.rub_step(0.4, 0.0, 0.0)
    assert step.over_limit and a.p_des == 1450.0


def test_finish_rub_sets_1p_and_3p() -> None:
    a = AdaptivePressForce(CFG)
    assert math.isnan(a.p_des_1) and math.isnan(a.p_des_3)
    a.begin_rub(0.0)
    a.rub_step(0.2, 0.0, 0.0)
    assert a.finish_rub() == 0.5 * 1300.0
    assert (a.p_des_1, a.p_des_3) == (1300.0, 650.0)
    a.reset()
    assert (a.p_des_0, a.p_des, a.trials) == (1000.0, 1000.0, 0)


def test_stage_config_rejects_inconsistent_values() -> None:
    with pytest.raises(ConfigError, match="dp"):
        StageConfig(dp=0.0)
    with pytest.raises(ConfigError, match="p_des_limit"):
        StageConfig(p_des_limit=20000.0)
    with pytest.raises(ConfigError, match="k_up"):
        StageConfig(k_up=1.5)
    with pytest.raises(ConfigError, match="max_rub_trials"):
        StageConfig(max_rub_trials=2.5)


def test_trusted_pose_holds_the_arrays_as_given() -> None:
    p, r = np.array([0.1, 0.2, 0.3]), np.eye(3)
    pose = FingerPose.trusted(p, r)
    assert pose.position is p and pose.rotation is r
    assert pose == FingerPose(p, r)


# -- the effective-rubbing rules: "turning" (default) and the paper's literal one -----------

TURN = StageConfig(
    p_des_0=1000.0,
    dp=150.0,
    dp_fraction=1.0,  # the paper's constant dP
    ineffective_interval=0.1,
    slide_threshold=0.004,
    p_des_limit=5000.0,
    p_max=15000.0,
)


def test_default_rule_is_turning_and_the_papers_rule_stays_available() -> None:
    assert StageConfig().effective_rubbing == "turning"
    assert StageConfig(effective_rubbing="paper").delta_alpha_c == pytest.approx(math.radians(2))
    with pytest.raises(ConfigError, match="effective_rubbing"):
        StageConfig(effective_rubbing="always")


def test_turning_rule_needs_the_angle_held_in_one_sense() -> None:
    a = AdaptivePressForce(TURN)
    e, hold = TURN.effective_alpha, TURN.effective_hold
    a.begin_rub(0.0)
    assert not a.rub_step(0.010, 0.9 * e, 0.0).became_effective  # below the angle
    assert not a.rub_step(0.020, 1.1 * e, 0.0).became_effective  # above, hold starts
    assert not a.rub_step(0.020 + 0.5 * hold, -1.1 * e, 0.0).became_effective  # sense flipped: restart
    assert not a.rub_step(0.020 + 1.2 * hold, -1.2 * e, 0.0).became_effective  # 0.7 hold since flip
    assert a.rub_step(0.020 + 1.6 * hold, -1.3 * e, 0.0).became_effective  # held 1.1 hold
    a.begin_rub(1.0)
    assert not a.effective
    a.rub_step(1.00, 1.1 * e, 0.0)
    a.rub_step(1.00 + 0.6 * hold, 0.5 * e, 0.0)  # a dip below the angle breaks the hold
    assert not a.rub_step(1.00 + 1.2 * hold, 1.1 * e, 0.0).became_effective
    assert a.rub_step(1.00 + 2.3 * hold, 1.1 * e, 0.0).became_effective


def _dragged_page_trial(rule: str) -> tuple[bool, bool]:
    """A rub on a stiff block: the finger turns steadily, 1.5 deg by the counter's 4 mm (r13)."""
    a = AdaptivePressForce(StageConfig(**{**TURN.__dict__, "effective_rubbing": rule}))
    a.begin_rub(0.0)
    effective = restart = False
    for k in range(1, 400):
        t = k * 0.004
        slide = 0.005 * t  # 5 mm/s
        d_alpha = -math.radians(1.5) * min(1.0, slide / 0.004)
        step = a.rub_step(t, d_alpha, slide)
        effective |= step.became_effective
        if step.restart:
            restart = True
            break
    return effective, restart


def test_turning_rule_sees_a_dragged_page_the_papers_rule_misses() -> None:
    assert _dragged_page_trial("turning") == (True, False)
    assert _dragged_page_trial("paper") == (False, True)  # 1.5 deg < delta_alpha_c: restart


def test_turning_rule_ignores_a_sliding_pad() -> None:
    a = AdaptivePressForce(TURN)
    a.begin_rub(0.0)
    rng = np.random.default_rng(0)
    for k in range(1, 400):
        t = k * 0.004
        step = a.rub_step(t, math.radians(0.05) * rng.standard_normal(), 0.005 * t)
        assert not step.became_effective
        if step.restart or step.over_limit:
            break
    assert step.restart and not a.effective


def test_light_book_raises_by_a_fraction_of_p_des() -> None:
    """dP is at most dp_fraction * P_des: 2.5 % of 1000 counts = 25 per interval, 75 from 3000 on."""
    cfg = StageConfig(p_des_0=1000.0, dp=75.0, dp_fraction=0.025, ineffective_interval=0.1)
    a = AdaptivePressForce(cfg)
    a.begin_press()
    a.begin_rub(0.0)
    assert a.rub_step(0.1, 0.0, 0.0).raised == 1
    assert a.p_des == pytest.approx(1025.0)
    heavy = AdaptivePressForce(replace(cfg, p_des_0=4000.0))
    heavy.begin_press()
    heavy.begin_rub(0.0)
    heavy.rub_step(0.1, 0.0, 0.0)
    assert heavy.p_des == pytest.approx(4075.0)


def test_revoke_effective_raises_by_one_dp_and_stops_at_the_limit() -> None:
    cfg = StageConfig(p_des_0=5000.0, dp=75.0, dp_fraction=0.025, p_des_limit=5200.0)
    a = AdaptivePressForce(cfg)
    a.begin_rub(0.0)
    a.effective = True
    assert a.revoke_effective() and a.p_des == 5075.0 and not a.effective  # dP = min(75, 125)
    a.effective = True
    assert a.revoke_effective() and a.p_des == 5150.0
    a.effective = True
    assert not a.revoke_effective()  # 5225 > 5200: nothing changes
    assert a.p_des == 5150.0 and a.effective
