"""PID: settling on a first-order plant, anti-windup, derivative on measurement and its filter."""

from __future__ import annotations

import math

import pytest

from qpflip.control.pid import PID, PIDGains
from qpflip.errors import ConfigError, NonFiniteInputError

DT = 0.002
TAU_PLANT, K_PLANT = 0.1, 2.0  # first-order plant: tau y' = -y + K u


def plant_step(y: float, u: float) -> float:
    return y + DT / TAU_PLANT * (-y + K_PLANT * u)


def run(pid: PID, setpoint, seconds: float, y0: float = 0.0) -> tuple[list[float], list[float]]:
    ys, us, y = [], [], y0
    for k in range(round(seconds / DT)):
        u = pid.update(setpoint(k * DT), y, DT)
        y = plant_step(y, u)
        ys.append(y)
        us.append(u)
    return ys, us


def test_pi_settles_on_first_order_plant_without_steady_state_error() -> None:
    pid = PID(PIDGains(kp=1.0, ki=10.0))
    ys, _ = run(pid, lambda t: 1.0, 2.0)
    assert abs(ys[-1] - 1.0) < 1e-4
    settle = next(i for i in range(len(ys)) if all(abs(y - 1.0) < 0.02 for y in ys[i:]))
    assert settle * DT < 0.5
    assert max(ys) < 1.1


def naive_pi(kp: float, ki: float, lo: float, hi: float):
    state = {"i": 0.0}

    def update(r: float, y: float) -> float:
        state["i"] += ki * (r - y) * DT
        return min(max(kp * (r - y) + state["i"], lo), hi)

    return update


def test_no_windup_after_long_saturation() -> None:
    # Setpoint 3 is unreachable with |u| <= 1 (K = 2 -> y <= 2) for 5 s, then 0.5.
    gains = PIDGains(kp=1.0, ki=10.0, out_min=-1.0, out_max=1.0)
    pid = PID(gains)
    sp = lambda t: 3.0 if t < 5.0 else 0.5  # noqa: E731
    ys, us = run(pid, sp, 7.0)
    k5 = round(5.0 / DT)
    assert all(u == 1.0 for u in us[k5 - 100 : k5])  # saturated before the step
    assert pid.integral <= gains.out_max
    leave = next(k for k in range(k5, len(us)) if us[k] < 1.0)
    assert (leave - k5) * DT < 0.01  # leaves saturation at once
    settled = next(k for k in range(k5, len(ys)) if all(abs(y - 0.5) < 0.01 for y in ys[k:]))
    assert (settled - k5) * DT < 1.0

    # The same loop without anti-windup is still saturated 2 s later: the plant can tell.
    naive, y, stuck = naive_pi(1.0, 10.0, -1.0, 1.0), 0.0, 0
    for k in range(round(7.0 / DT)):
        u = naive(sp(k * DT), y)
        y = plant_step(y, u)
        stuck += k >= k5 and u == 1.0
    assert stuck * DT > 1.9


def test_output_is_clamped() -> None:
    pid = PID(PIDGains(kp=100.0, out_min=-0.5, out_max=0.25))
    assert pid.update(10.0, 0.0, DT) == 0.25
    assert pid.update(-10.0, 0.0, DT) == -0.5


def test_derivative_acts_on_measurement_no_setpoint_kick() -> None:
    pid = PID(PIDGains(kp=1.0, kd=0.5))
    pid.update(0.0, 0.0, DT)
    assert pid.update(1000.0, 0.0, DT) == 1000.0  # P only: no derivative kick on the step


def test_derivative_low_pass_filter() -> None:
    kd, tau = 0.5, 0.02
    pid = PID(PIDGains(kp=0.0, kd=kd, d_tau=tau))
    pid.update(0.0, 0.0, DT)
    raw = -kd * (1.0 - 0.0) / DT  # unfiltered derivative of a unit measurement step
    first = pid.update(0.0, 1.0, DT)
    assert first == pytest.approx(raw * DT / (tau + DT))
    second = pid.update(0.0, 1.0, DT)  # measurement constant: filter decays
    assert second == pytest.approx(first * (1 - DT / (tau + DT)))


def test_reverse_acting_raises_output_when_measurement_is_high() -> None:
    # The tilt loop: omega_x = +PID(P_dif - 0).
    pid = PID(PIDGains(kp=2e-5, reverse=True))
    assert pid.update(0.0, 1000.0, DT) == pytest.approx(0.02)
    assert pid.update(0.0, -1000.0, DT) == pytest.approx(-0.02)


def test_zero_dt_does_not_advance_state() -> None:
    pid = PID(PIDGains(kp=1.0, ki=10.0, kd=1.0))
    pid.update(1.0, 0.0, DT)
    i = pid.integral
    out = pid.update(1.0, 0.0, 0.0)
    assert pid.integral == i
    assert out == pytest.approx(1.0 + i)


def test_reset_forgets_everything() -> None:
    pid = PID(PIDGains(kp=1.0, ki=10.0))
    run(pid, lambda t: 1.0, 0.5)
    pid.reset()
    assert pid.integral == 0.0 and pid.output == 0.0
    assert pid.update(1.0, 0.0, DT) == pytest.approx(1.0 + 10.0 * DT)


def test_bad_gains_and_inputs_are_rejected() -> None:
    with pytest.raises(ConfigError, match="reverse=True"):
        PIDGains(kp=-1.0)
    with pytest.raises(ConfigError, match="out_min < out_max"):
        PIDGains(kp=1.0, out_min=1.0, out_max=1.0)
    with pytest.raises(ConfigError):
        PIDGains(kp=1.0, d_tau=math.nan)
    with pytest.raises(NonFiniteInputError, match="measurement=nan"):
        PID(PIDGains(kp=1.0)).update(0.0, math.nan, DT)
