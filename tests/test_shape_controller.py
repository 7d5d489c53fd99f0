"""Shape controller (paper eq. 8-9): increments of P_des from E_Theta, V_t from E_X_c."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from qpflip.control.shape import ShapeControlConfig, ShapeController
from qpflip.errors import ConfigError
from qpflip.vision.sensor import TimedShape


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
    c.update(0.0, TimedShape(0.0, Features(1000.0, 979.0)))
    dp, _ = c.update(0.034, TimedShape(0.033, Features(1000.0, 979.0)))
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


@pytest.mark.parametrize("target", [(183.198, 780.0), (215.0, 979.0)])
def test_closed_loop_on_a_linearised_held_page_reaches_both_targets(target):
    """The simulated held page linearised about where Shape Control starts (docs/vision.md):
    at its buckling plateau P_s rises only 4.5 counts/mm, so the force loop turns a force error
    into a drift of the contact x (normal, mm); V_t moves it along the page, y (mm). Theta and
    X_c follow the contact: eq. 8-9 converge within 15 s from (190 deg, 880 px)."""
    c = ShapeController(ShapeControlConfig(*target))
    x = y = v_t = 0.0
    p_des = p_s = 1800.0
    theta = x_c = math.nan
    dt = 1.0 / 125.0
    for k in range(round(15.0 / dt)):
        t = k * dt
        p_s = 1800.0 + 4.5 * x
        x += 0.016 * (p_des - p_s) * dt  # the press loop's drift [mm/s per count]
        theta, x_c = 190.0 - 5.0 * x + 2.7 * y, 880.0 - 11.7 * x - 18.0 * y
        if k % 4 == 0:  # ~31 frames per second
            dp, v_t = c.update(t, TimedShape(t, Features(theta, x_c)))
            p_des = min(max(p_des + dp, p_s - 300.0), p_s + 300.0)  # the stage's lead clamp
        y += 1e3 * v_t * dt
    assert abs(theta - target[0]) < 0.2 and abs(x_c - target[1]) < 0.5


def test_bad_targets_are_refused():
    with pytest.raises(ConfigError):
        ShapeControlConfig(theta_des=np.nan, x_c_des=979.0)
    with pytest.raises(ConfigError):
        ShapeControlConfig(theta_des=215.0, x_c_des=979.0, dp_rate_max=0.0)
