"""SafetyGuard: watchdogs and envelopes on every input; a trip stops within the limits.

Used by the controller with every backend. It checks each cycle, before a command is sent:

- joint state: finite, and its timestamp advancing (frozen for ``stale_joint_periods``
  consecutive cycles, or going backwards, trips);
- tactile frames: present and not older than ``stale_tactile`` once the run has started;
- camera frames: not older than ``stale_camera`` while Shape Control is running;
- press force: ``P_s <= p_max`` (a ceiling above the stage machine's own P_max fault);
- workspace: the finger's position inside an axis-aligned box (robot base frame).

A trip is latched with its reason until :meth:`reset`. The controller then commands the QP
servo with zero references, which decelerates within the velocity, acceleration and position
limits, until the arm is at rest, and calls ``Backend.stop()``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from qpflip.backends.base import Observation
from qpflip.errors import ConfigError


@dataclass(frozen=True)
class SafetyConfig:
    """Thresholds of the guard (times in s, forces in raw counts, positions in m)."""

    stale_joint_periods: int = 5
    stale_tactile: float = 0.1  # XELA streams ~100 Hz: 10 missed frames
    stale_camera: float = 0.5  # camera 30 fps: 15 missed frames, during Shape Control only
    p_max: float = 20000.0
    workspace_min: tuple[float, float, float] = (-1.0, -1.0, -0.05)
    workspace_max: tuple[float, float, float] = (1.0, 1.0, 1.0)

    def __post_init__(self) -> None:
        if self.stale_joint_periods < 1 or not (self.stale_tactile > 0 and self.stale_camera > 0):
            raise ConfigError("stale thresholds must be positive")
        if not np.all(np.asarray(self.workspace_min) < np.asarray(self.workspace_max)):
            raise ConfigError(
                f"workspace_min must be below workspace_max: {self.workspace_min} {self.workspace_max}"
            )


@dataclass(frozen=True, slots=True)
class Trip:
    """Why the guard stopped the run."""

    t: float
    reason: str
    values: dict[str, float] = field(default_factory=dict)


class SafetyGuard:
    """Per-cycle checks of the observation, the tactile press force and the finger position."""

    def __init__(self, config: SafetyConfig, period: float) -> None:
        self.config = config
        self.period = period
        self._lo = np.asarray(config.workspace_min, dtype=float)
        self._hi = np.asarray(config.workspace_max, dtype=float)
        self._lo_l, self._hi_l = self._lo.tolist(), self._hi.tolist()
        self.trip: Trip | None = None
        self._last_t = -math.inf
        self._frozen = 0

    def reset(self) -> None:
        """Clear a latched trip (a new run may start)."""
        self.trip = None
        self._last_t = -math.inf
        self._frozen = 0

    def check(
        self,
        now: float,
        obs: Observation,
        p_s: float | None,
        finger_position: np.ndarray | None,
        camera_needed: bool = False,
    ) -> Trip | None:
        """Return the (latched) trip, or None if every input is fresh and inside its envelope.

        Args:
            now: The controller's clock [s], in the backend's time base (``obs.t`` is fine: a
                frozen joint stream is caught by its timestamp not advancing).
            obs: This cycle's observation.
            p_s: Total press force of the latest tactile frame [counts], or None.
            finger_position: (3,) finger position from forward kinematics, or None.
            camera_needed: True during Shape Control.
        """
        if self.trip is None:
            self.trip = self._first_problem(now, obs, p_s, finger_position, camera_needed)
        return self.trip

    def _first_problem(
        self,
        now: float,
        obs: Observation,
        p_s: float | None,
        finger_position: np.ndarray | None,
        camera_needed: bool,
    ) -> Trip | None:
        c = self.config
        if not math.isfinite(float(obs.q.dot(obs.q)) + float(obs.qd.dot(obs.qd))):  # (.dot: the dot of @)
            return Trip(now, "joint state is not finite")
        if obs.t < self._last_t:
            return Trip(now, "joint state timestamp went backwards", {"t": obs.t, "last": self._last_t})
        self._frozen = self._frozen + 1 if obs.t == self._last_t else 0
        self._last_t = obs.t
        if self._frozen >= c.stale_joint_periods or now - obs.t > c.stale_joint_periods * self.period:
            return Trip(now, "joint state is stale (frozen stream)", {"t": obs.t, "cycles": self._frozen})
        if obs.tactile is None:
            return Trip(now, "no tactile frame")
        age = now - obs.tactile.t
        if age > c.stale_tactile:
            return Trip(now, "tactile frame is stale", {"age": age})
        if p_s is not None and (not math.isfinite(p_s) or p_s > c.p_max):
            return Trip(now, "press force above the ceiling", {"p_s": p_s, "p_max": c.p_max})
        if camera_needed:
            if obs.image is None or obs.image_t is None:
                return Trip(now, "no camera frame during shape control")
            if now - obs.image_t > c.stale_camera:
                return Trip(now, "camera frame is stale", {"age": now - obs.image_t})
        if finger_position is not None:
            p = (
                finger_position
                if type(finger_position) is np.ndarray
                else np.asarray(finger_position, dtype=float)
            )
            x, y, z = p.tolist()  # plain floats: the usual, inside case costs no numpy call
            lo, hi = self._lo_l, self._hi_l
            if lo[0] <= x <= hi[0] and lo[1] <= y <= hi[1] and lo[2] <= z <= hi[2]:
                return None
            outside = (p < self._lo) | (p > self._hi)  # (a NaN coordinate is not outside)
            if outside[0] or outside[1] or outside[2]:
                return Trip(
                    now,
                    "finger outside the workspace box",
                    {f"p{'xyz'[i]}": float(p[i]) for i in np.flatnonzero(outside)},
                )
        return None
