"""The rig's delays replayed deterministically in the simulator (docs/hardware.md, "Rig delays
replayed in the simulator").

:class:`DelayedBackend` wraps a :class:`~qpflip.backends.sim.SimBackend` and puts between it and
the controller what the loopback rig (``qpflip rig`` + ``qpflip run``) puts there, each part
switchable on its own, all in simulated time (no wall clock, no threads; the same config and seed
give the same run):

- command latency: a command sent after read ``n`` first shows in the read ``n + command_cycles``
  (the step test of docs/hardware.md sec. 9 prints ``N = command_cycles``; 1 is the plain
  simulator, where the joints integrate during cycle ``n`` the command of cycle ``n``);
- speedJ tracking: the joint velocity moves toward the (delayed) command at most
  ``acceleration * dt`` per cycle on the leading axis, the others scaled with it, as the fake
  controller's speedJ (``testing/fake_ur_robot.py``);
- late cycles (scheduling jitter): a command misses its tick with probability ``late_fraction``
  (seeded), so the controller's previous target is held one more tick;
- tactile delivery: the pad's samples (the simulator's 100 Hz pad, sample-and-hold at the cycle
  times, as the rig's world) are broadcast on an independent ``tactile_rate`` clock (phase
  ``tactile_phase``), each carrying the pad's latest sample at the broadcast instant, and
  arrive ``tactile_transport`` later, stamped on arrival (as the XELA client does); the
  controller sees the latest arrived one;
- camera delivery: a frame rendered at capture time ``t_c`` arrives at ``t_c + camera_latency``
  and is stamped either on arrival (``camera_stamp = "arrival"``, the OpenCV/MJPEG source) or
  with ``t_c`` (``"capture"``, a source that knows its exposure time).

The wrapped backend keeps integrating exactly ``q += qd dt`` with the velocity this wrapper
hands it, so the page, pad and camera are the plain simulator's.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Literal

import numpy as np

from qpflip.backends.base import Observation
from qpflip.backends.sim import SimBackend
from qpflip.errors import ConfigError
from qpflip.tactile_frame import TactileFrame


@dataclass(frozen=True)
class DelayConfig:
    """Which rig delays to replay, and how large (defaults: none, the plain simulator).

    Attributes:
        command_cycles: Read at which a command first shows, counted from the cycle that sent it
            (1: the plain simulator; the loopback rig measures 2 at 125 and 500 Hz).
        acceleration: speedJ's leading-axis acceleration [rad/s^2], or None (exact tracking).
        late_fraction: Share of commands that miss their tick and take effect one tick later.
        tactile_rate: Broadcast rate of the pad's samples [Hz], or None (the controller gets
            the pad's frame of its own cycle, as in the plain simulator).
        tactile_phase: Time of the first broadcast [s] (its offset against the cycle grid).
        tactile_transport: Broadcast to arrival [s].
        camera_latency: Capture to arrival of a camera frame [s] (0: as the plain simulator).
        camera_stamp: ``"arrival"`` or ``"capture"``: the time a delivered frame carries.
        seed: Seed of the late-cycle draws.
    """

    command_cycles: int = 1
    acceleration: float | None = None
    late_fraction: float = 0.0
    tactile_rate: float | None = None
    tactile_phase: float = 0.0
    tactile_transport: float = 0.0
    camera_latency: float = 0.0
    camera_stamp: Literal["arrival", "capture"] = "arrival"
    seed: int = 0

    def __post_init__(self) -> None:
        if self.command_cycles < 1:
            raise ConfigError(f"command_cycles must be >= 1, got {self.command_cycles}")
        if self.acceleration is not None and not self.acceleration > 0:
            raise ConfigError(f"acceleration must be > 0 rad/s^2, got {self.acceleration}")
        if not 0.0 <= self.late_fraction < 1.0:
            raise ConfigError(f"late_fraction must be in [0, 1), got {self.late_fraction}")
        if self.tactile_rate is not None and not self.tactile_rate > 0:
            raise ConfigError(f"tactile_rate must be > 0 Hz, got {self.tactile_rate}")
        if self.tactile_transport < 0 or self.camera_latency < 0 or self.tactile_phase < 0:
            raise ConfigError("tactile_phase, tactile_transport and camera_latency must be >= 0")
        if self.camera_stamp not in ("arrival", "capture"):
            raise ConfigError(f"camera_stamp must be 'arrival' or 'capture', got {self.camera_stamp!r}")


RIG_DELAYS = DelayConfig(
    command_cycles=2,
    acceleration=6.0,
    late_fraction=0.05,
    tactile_rate=100.0,
    tactile_phase=0.0037,
    tactile_transport=0.010,
    camera_latency=0.045,
    camera_stamp="arrival",
)
"""All delays of the loopback rig together, at the figures of docs/hardware.md."""


class DelayedBackend:
    """A :class:`~qpflip.backends.sim.SimBackend` seen through the rig's delays (see the module
    docstring); implements :class:`~qpflip.backends.base.Backend`."""

    def __init__(self, inner: SimBackend, config: DelayConfig = DelayConfig()) -> None:
        self.inner = inner
        self.config = config
        self._rng = np.random.default_rng(config.seed)
        self._cycle = 0
        # Commands in flight: (tick from which it applies, sequence number, qd).
        self._in_flight: deque[tuple[int, int, np.ndarray]] = deque()
        self._target = np.zeros(6)
        self._target_seq = -1
        self._v = np.zeros(6)
        # Pad samples of the last cycles (time, frame), the next broadcast, the delivered frame.
        self._pad: deque[tuple[float, TactileFrame | None]] = deque(maxlen=64)
        self._next_broadcast = config.tactile_phase
        self._sent: deque[tuple[float, TactileFrame]] = deque()
        self._tactile: TactileFrame | None = None
        # Camera frames in flight: (capture time, image); the delivered one and its stamp.
        self._frames: deque[tuple[float, np.ndarray]] = deque()
        self._last_capture: float | None = None
        self._image: np.ndarray | None = None
        self._image_t: float | None = None

    @property
    def period(self) -> float:
        """The wrapped backend's control period [s]."""
        return self.inner.period

    def read(self) -> Observation:
        """The wrapped backend's state at this cycle with the delayed tactile and camera frames."""
        obs = self.inner.read()
        return Observation(obs.t, obs.q, obs.qd, self._deliver_tactile(obs), *self._deliver_image(obs))

    def command(self, qd: np.ndarray) -> None:
        """Queue ``qd`` behind the link's latency and advance the world one cycle."""
        cfg = self.config
        qd = np.asarray(qd, dtype=float)
        late = 1 if cfg.late_fraction and self._rng.random() < cfg.late_fraction else 0
        # The command of cycle n drives the integration of cycle n + command_cycles - 1.
        self._in_flight.append((self._cycle + cfg.command_cycles - 1 + late, self._cycle, qd.copy()))
        for item in list(self._in_flight):
            tick, seq, cmd = item
            if tick <= self._cycle:
                self._in_flight.remove(item)
                if seq > self._target_seq:  # a late command never overrides a newer one
                    self._target, self._target_seq = cmd, seq
        if cfg.acceleration is None:
            self._v = self._target.copy()
        else:
            delta = self._target - self._v
            lead = float(np.max(np.abs(delta)))
            step = cfg.acceleration * self.period
            if lead > step:
                delta = delta * (step / lead)
            self._v = self._v + delta
        self._cycle += 1
        self.inner.command(self._v)

    def stop(self) -> None:
        """Stop the wrapped backend (its own deceleration) and forget the commands in flight."""
        self._in_flight.clear()
        self._target = np.zeros(6)
        self.inner.stop()
        self._v = np.asarray(self.inner.qd, dtype=float).copy()

    def close(self) -> None:
        """Close the wrapped backend."""
        self.inner.close()

    def __enter__(self) -> DelayedBackend:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- delivery ---------------------------------------------------------------------------
    def _deliver_tactile(self, obs: Observation) -> TactileFrame | None:
        cfg = self.config
        if cfg.tactile_rate is None:
            return obs.tactile
        self._pad.append((obs.t, obs.tactile))
        period = 1.0 / cfg.tactile_rate
        # Broadcasts up to now: each carries the pad's latest sample at its instant.
        while self._next_broadcast <= obs.t + 1e-12:
            b = self._next_broadcast
            frame = None
            for t_cycle, f in reversed(self._pad):
                if t_cycle <= b + 1e-12:
                    frame = f
                    break
            if frame is not None:
                self._sent.append((b + cfg.tactile_transport, frame))
            self._next_broadcast = b + period
        while self._sent and self._sent[0][0] <= obs.t + 1e-12:
            arrival, frame = self._sent.popleft()
            self._tactile = TactileFrame.trusted(arrival, frame.raw)
        return self._tactile

    def _deliver_image(self, obs: Observation) -> tuple[np.ndarray | None, float | None]:
        cfg = self.config
        if cfg.camera_latency == 0.0 and cfg.camera_stamp == "arrival":
            return obs.image, obs.image_t
        if obs.image is not None and obs.image_t is not None and obs.image_t != self._last_capture:
            self._last_capture = obs.image_t
            self._frames.append((obs.image_t, obs.image))
        while self._frames and self._frames[0][0] + cfg.camera_latency <= obs.t + 1e-12:
            t_c, image = self._frames.popleft()
            self._image = image
            self._image_t = t_c + cfg.camera_latency if cfg.camera_stamp == "arrival" else t_c
        return self._image, self._image_t


def step_test_cycles(backend: DelayedBackend | SimBackend, joint: int = 5, step: float = 0.05) -> int:
    """The step test of docs/hardware.md sec. 9 on ``backend``: cycles from sending a velocity
    step until a read shows it (``math.inf`` is never returned: -1 when no read showed it)."""
    seen = []
    for k in range(40):
        obs = backend.read()
        seen.append(obs.qd[joint])
        cmd = np.zeros(6)
        if k >= 10:
            cmd[joint] = step
        backend.command(cmd)
    moved = np.flatnonzero(np.abs(np.asarray(seen)) > 0.01 * step)
    return int(moved[0]) - 10 if moved.size and math.isfinite(moved[0]) else -1


def tactile_latency_of(config: DelayConfig, period: float) -> float:
    """The ``ControllerConfig.tactile_latency`` [s] that declares ``config``'s delays of the
    tactile loop: the extra command cycles, the transport, and half the re-broadcast interval
    (the mean age the unsynchronised broadcast adds)."""
    hold = 0.5 / config.tactile_rate if config.tactile_rate is not None else 0.0
    return (config.command_cycles - 1) * period + config.tactile_transport + hold
