"""Shape controller (paper eq. 8-9): increments of P_des from E_Theta, V_t from E_X_c."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from qpflip.errors import ConfigError
from qpflip.shape import ShapeControlConfig, ShapeController, TimedShape


@dataclass(frozen=True)
class Features:
    theta_deg: float
    x_c_px: float
    ok: bool = True


CFG = ShapeControlConfig(theta_des=215.0, x_c_des=979.0)


def test_first_frame_only_primes_then_theta_above_target_asks_for_more_force():
    c = ShapeController(CFG)
    assert c.update(0.0, TimedShape(0.0, Features(230.0, 979.0))) == (0.0, 0.0)
    dp, v_t = c.update(0.034, TimedShape(0.033, Features(230.0, 979.0)))
    assert dp > 0  # Theta too high (not bent enough): press harder (eq. 8-9)
    assert v_t == pytest.approx(0.0, abs=1e-12)
    assert c.last_error == (15.0, 0.0)


def test_increments_are_rate_limited():
    c = ShapeController(CFG)
    c.update(0.0, TimedShape(0.0, Features(400.0, 979.0)))
    dp, _ = c.update(0.034, TimedShape(0.033, Features(400.0, 979.0)))
    assert dp == pytest.approx(CFG.dp_rate_max * 0.033)


def test_each_frame_is_used_once_and_a_stale_frame_stops_the_finger():
    c = ShapeController(CFG)
    c.update(0.0, TimedShape(0.0, Features(215.0, 900.0)))
    frame = TimedShape(0.033, Features(215.0, 900.0))
    dp, v_t = c.update(0.034, frame)
    assert v_t != 0.0
    assert c.update(0.036, frame) == (0.0, v_t)  # same frame again: no new increment
    assert c.update(0.05, None) == (0.0, v_t)  # no new frame yet: hold P_des, keep V_t
    assert c.update(0.033 + CFG.max_frame_age + 0.01, None) == (0.0, 0.0)  # stale: stop


def test_a_failed_frame_holds_the_force_and_stops_the_finger():
    c = ShapeController(CFG)
    c.update(0.0, TimedShape(0.0, Features(215.0, 900.0)))
    c.update(0.034, TimedShape(0.033, Features(215.0, 900.0)))
    assert c.update(0.068, TimedShape(0.066, Features(math.nan, math.nan, ok=False))) == (0.0, 0.0)


def test_closed_loop_on_a_linear_page_reaches_both_targets():
    """A plant where Theta falls with P_des and X_c follows the finger: eq. 8-9 converge."""
    c = ShapeController(CFG)
    p_des, y = 2000.0, 0.0
    theta = x_c = math.nan
    for k in range(30 * 15):  # 15 s of frames at 30 fps
        t = k / 30.0
        theta = 300.0 - 0.03 * p_des  # harder press, more bend, lower Theta
        # +V_t moves the finger toward the spine: in the default camera the page moves left
        x_c = 979.0 - 5500.0 * (y - 0.01)
        dp, v_t = c.update(t, TimedShape(t, Features(theta, x_c)))
        p_des += dp
        y += v_t / 30.0
    assert abs(theta - CFG.theta_des) < 1.0 and abs(x_c - CFG.x_c_des) < 3.0


def test_bad_targets_are_refused():
    with pytest.raises(ConfigError):
        ShapeControlConfig(theta_des=np.nan, x_c_des=979.0)
    with pytest.raises(ConfigError):
        ShapeControlConfig(theta_des=215.0, x_c_des=979.0, dp_rate_max=0.0)
