"""Adaptive press force (sec. III-D): effective rubbing, dP raises, sliding counter, 1P/3P."""

from __future__ import annotations

import math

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
    ineffective_interval=0.1,
    slide_threshold=0.01,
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
