"""A small, cheap PID for the paper's three loops (eq. 3-6, eq. 8-9).

    e   = r - y                  (direct acting)   or   e = y - r   (reverse acting)
    u   = clamp(Kp e + I + D, u_min, u_max)
    I  += Ki e dt                only while that does not drive a saturated output further
    D   = -Kd dy_f/dt  (direct)  or  +Kd dy_f/dt  (reverse), y_f: y through a first-order low-pass

- Derivative on the measurement, not the error, so setpoint steps (P_des += dP, P_des := k 1P_des)
  give no derivative kick. The derivative is filtered: ``D_f += dt/(tau + dt) (D_raw - D_f)``
  (backward Euler of ``tau D_f' + D_f = D_raw``); ``tau = 0`` disables the filter.
- Anti-windup by conditional integration (clamping): the integral is frozen in a cycle where the
  output is saturated and the error pushes it further into saturation; the integral term is
  also bounded to [u_min, u_max]. The integrator stores ``Ki * integral(e)``, so changing Ki
  does not bump the output.
- Reverse acting is for plants where a positive output lowers the measurement: the tilt loop,
  where omega_x > 0 unloads the left half and lowers P_dif, so omega_x = +PID(P_dif - 0) (eq. 3).
- ``dt <= 0`` (a repeated timestamp) does not advance the state: the output is recomputed from the
  proportional term and the held integral and derivative terms.

Plain floats only (no numpy): one call costs about a microsecond.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from qpflip.errors import ConfigError, NonFiniteInputError


@dataclass(frozen=True, slots=True)
class PIDGains:
    """Gains and limits of one loop.

    Attributes:
        kp: Proportional gain [output / measurement unit].
        ki: Integral gain [output / (unit s)].
        kd: Derivative gain [output s / unit].
        out_min: Lower output limit.
        out_max: Upper output limit.
        d_tau: Time constant of the derivative low-pass filter [s] (0 = unfiltered).
        reverse: Reverse acting (error = measurement - setpoint).
    """

    kp: float
    ki: float = 0.0
    kd: float = 0.0
    out_min: float = -math.inf
    out_max: float = math.inf
    d_tau: float = 0.0
    reverse: bool = False

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd", "d_tau"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ConfigError(
                    f"PID {name} must be finite and >= 0, got {value}; "
                    "flip the loop direction with reverse=True instead of a negative gain"
                )
        if math.isnan(self.out_min) or math.isnan(self.out_max) or not self.out_min < self.out_max:
            raise ConfigError(f"PID needs out_min < out_max, got [{self.out_min}, {self.out_max}]")


def _clamp(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


class PID:
    """One PID loop with output saturation, conditional-integration anti-windup and a filtered
    derivative on the measurement (see the module docstring)."""

    __slots__ = ("_deriv", "_integral", "_output", "_sign", "_y_prev", "gains")

    def __init__(self, gains: PIDGains) -> None:
        self.gains = gains
        self._sign = -1.0 if gains.reverse else 1.0
        self.reset()

    def reset(self) -> None:
        """Forget the integral, the derivative filter and the previous measurement."""
        self._integral = 0.0
        self._deriv = 0.0
        self._y_prev: float | None = None
        self._output = 0.0

    @property
    def output(self) -> float:
        """The last output returned."""
        return self._output

    @property
    def integral(self) -> float:
        """The integral term (already multiplied by Ki)."""
        return self._integral

    def update(self, setpoint: float, measurement: float, dt: float) -> float:
        """Advance one cycle of ``dt`` seconds and return the saturated output.

        Raises:
            NonFiniteInputError: setpoint, measurement or dt is NaN or inf.
        """
        if not (math.isfinite(setpoint) and math.isfinite(measurement) and math.isfinite(dt)):
            raise NonFiniteInputError(
                f"PID inputs must be finite, got setpoint={setpoint}, measurement={measurement}, "
                f"dt={dt}; check the sensor features feeding this loop"
            )
        g = self.gains
        s = self._sign
        error = s * (setpoint - measurement)
        p_term = g.kp * error
        if dt > 0.0:
            if self._y_prev is not None and g.kd > 0.0:
                raw = -s * g.kd * (measurement - self._y_prev) / dt
                self._deriv += (dt / (g.d_tau + dt)) * (raw - self._deriv)
            self._y_prev = measurement
            if g.ki > 0.0:
                candidate = self._integral + g.ki * error * dt
                unsat = p_term + candidate + self._deriv
                high = unsat > g.out_max and error > 0.0
                low = unsat < g.out_min and error < 0.0
                if not (high or low):
                    self._integral = _clamp(candidate, g.out_min, g.out_max)
        self._output = _clamp(p_term + self._integral + self._deriv, g.out_min, g.out_max)
        return self._output
