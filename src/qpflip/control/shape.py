"""Shape controller of Shape Control, paper eq. (8)-(9).

    E_Theta = Theta - Theta_des  --PID-->  increment of 4P_des    (eq. 8-9)
    E_X_c   = X_c - X_c_des      --PID-->  4V_t

"the PID control for Theta is formulated to change the difference of reference between two
successive sample intervals": the Theta loop outputs an *increment* of P_des per camera frame,
rate-limited to ``dp_rate_max`` counts/s; the stage machine adds it and keeps P_des within
[shape_p_des_min, p_des_limit]. Each camera frame is used exactly once; a missing, stale or
failed frame (``ok=False``) holds P_des (increment 0) and sets V_t = 0.

Signs. Bending the page lowers Theta (a straight cubic has 360 deg), and pressing harder bends
it more, so Theta above its target asks for more force: the Theta loop is reverse acting
(``dP = +k (Theta - Theta_des)``). Which way +y_F moves the page in the image depends on the
camera and the rig: with the default camera (image right = +y_W) and the finger rubbing toward
the spine (+y_F = -y_W), V_t > 0 lowers X_c, so X_c above its target asks for V_t > 0 and the
X_c loop is reverse acting too (``x_c_gains.reverse``; flip it for a rig that sees it mirrored).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from qpflip.control.pid import PID, PIDGains
from qpflip.errors import ConfigError
from qpflip.vision.sensor import TimedShape


def _theta_gains() -> PIDGains:
    # counts of P_des per frame per degree of Theta error (kp) and per deg/s of its rate (kd);
    # reverse acting (see module doc). No integral: the increments already integrate E_Theta
    # into P_des. The derivative is needed because the plant integrates too: a held page at its
    # buckling plateau turns a force error into a drift of the contact (docs/page_model.md
    # sec. 10), so P_des -> Theta is a double integrator that a P-only loop leaves oscillating
    # (4 s period at kp = 1 on the simulated books). Tuned on the simulator (docs/vision.md).
    return PIDGains(kp=0.3, kd=0.5, d_tau=0.1, out_min=-300.0, out_max=300.0, reverse=True)


def _x_c_gains() -> PIDGains:
    # m/s of V_t per pixel of X_c error. With the simulator's shape camera (9 px/mm) moving the
    # finger 1 mm along the page shifts X_c by ~18 px: kp = 1e-4 gives a ~0.5 s time constant.
    return PIDGains(kp=1e-4, out_min=-0.01, out_max=0.01, reverse=True)


@dataclass(frozen=True)
class ShapeControlConfig:
    """Targets and loops of eq. (8)-(9).

    Attributes:
        theta_des: Theta target [deg] (Table II: 183.198 or 215.0).
        x_c_des: X_c target [px] (Table II: 780 or 979).
        theta_gains: PID from E_Theta to the P_des increment [counts per frame].
        x_c_gains: PID from E_X_c to 4V_t [m/s].
        dp_rate_max: Largest |dP_des / dt| [counts/s] (rate limit of the increments).
        max_frame_age: A frame older than this [s] counts as stale.
    """

    theta_des: float
    x_c_des: float
    theta_gains: PIDGains = field(default_factory=_theta_gains)
    x_c_gains: PIDGains = field(default_factory=_x_c_gains)
    dp_rate_max: float = 2000.0
    max_frame_age: float = 0.2

    def __post_init__(self) -> None:
        if not (math.isfinite(self.theta_des) and math.isfinite(self.x_c_des)):
            raise ConfigError(f"shape targets must be finite, got ({self.theta_des}, {self.x_c_des})")
        if not self.dp_rate_max > 0 or not self.max_frame_age > 0:
            raise ConfigError("dp_rate_max and max_frame_age must be positive")


class ShapeController:
    """Stage-4 hook for :class:`~qpflip.control.stages.StageMachine` (``update(t, shape) -> (dP, V_t)``).

    ``shape`` is a :class:`~qpflip.vision.shape_features.ShapeFeatures` with an extra frame time
    (see :class:`TimedShape`), or None when no new frame arrived this cycle.
    """

    def __init__(self, config: ShapeControlConfig) -> None:
        self.config = config
        self._theta = PID(config.theta_gains)
        self._x_c = PID(config.x_c_gains)
        self.reset()

    def reset(self) -> None:
        """Forget the loops' state and the last frame (called on entering Shape Control)."""
        self._theta.reset()
        self._x_c.reset()
        self._last_frame_t: float | None = None
        self._v_t = 0.0
        self.last_error: tuple[float, float] = (math.nan, math.nan)

    def update(self, t: float, shape: TimedShape | None) -> tuple[float, float]:
        """(increment of P_des [counts], 4V_t [m/s]) for this cycle (eq. 8-9)."""
        cfg = self.config
        if shape is None:  # no new frame: hold P_des, keep V_t until the frame goes stale
            stale = self._last_frame_t is None or t - self._last_frame_t > cfg.max_frame_age
            if stale:
                self._v_t = 0.0
            return 0.0, self._v_t
        features = shape.features
        if self._last_frame_t is not None and shape.t <= self._last_frame_t:
            return 0.0, self._v_t  # the same frame again: used once only
        dt = shape.t - self._last_frame_t if self._last_frame_t is not None else 0.0
        self._last_frame_t = shape.t
        if not features.ok or t - shape.t > cfg.max_frame_age:
            self._v_t = 0.0
            return 0.0, 0.0
        self.last_error = (features.theta_deg - cfg.theta_des, features.x_c_px - cfg.x_c_des)
        if dt <= 0.0:  # first frame: nothing to integrate yet
            self._v_t = 0.0
            return 0.0, 0.0
        dp = self._theta.update(cfg.theta_des, features.theta_deg, dt)
        limit = cfg.dp_rate_max * dt
        dp = min(max(dp, -limit), limit)
        self._v_t = self._x_c.update(cfg.x_c_des, features.x_c_px, dt)
        return dp, self._v_t
