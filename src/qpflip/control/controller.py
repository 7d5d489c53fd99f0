"""The servo cycle (docs/design.md sec. 3): it owns nothing but the wiring.

``Backend.read() -> tactile features (eq. 1-2) -> stage machine (sec. III-C/D, references from
the PIDs of eq. 3-6) -> QPServo.step -> SafetyGuard -> Backend.command -> EpisodeLog``.

The controller sees only :class:`~qpflip.backends.base.Observation` (joint state, tactile
frames, camera images): nothing from a simulator. Every exit path (done, stage fault, guard
trip, backend fault, exception, Ctrl-C) brings the arm to rest through the QP servo with zero
references (so within the velocity, acceleration and position limits), then calls
``Backend.stop()``; the log keeps every cycle.
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from qpflip.backends.base import Backend, Observation
from qpflip.control.adaptive import FingerPose
from qpflip.control.force_predictor import ForcePredictor, ForcePredictorConfig
from qpflip.control.log import EpisodeLog
from qpflip.control.safety_guard import SafetyConfig, SafetyGuard, Trip
from qpflip.control.stages import Stage, StageMachine, StageOutput
from qpflip.control.tactile import TactileConfig, TactileFeatures, TactileProcessor, tare
from qpflip.errors import BackendError, ConfigError, NonFiniteInputError, QpflipError, SensorError
from qpflip.servo.qp import QPServo, ServoDiagnostics
from qpflip.servo.tasks import STOP
from qpflip.tactile_frame import TactileFrame

log = logging.getLogger(__name__)

ShapeSensor = Callable[[np.ndarray, float], object]
"""Vision hook: (BGR image, its timestamp) -> shape features (eq. 7), used in Shape Control."""


@dataclass(frozen=True)
class ControllerConfig:
    """Episode-level settings."""

    tare_samples: int = 30  # tactile frames averaged at rest before the run (XELA ~100 Hz)
    tare_timeout: float = 2.0  # [s] of backend time to collect them
    max_duration: float = 180.0  # [s] of backend time
    settle_timeout: float = 2.0  # [s] to bring the arm to rest after a stop
    rest_speed: float = 1e-6  # [rad/s] every |qd| below this is "at rest"
    latency_cycles: int = 0  # commands sent but not yet visible in the measured q (see below)
    # [s] by which the tactile frames lag the pad beyond the simulator's (link's extra command
    # cycles + XELA transport + re-broadcast); > 0 predicts P_s over it (control/force_predictor.py)
    tactile_latency: float = 0.0

    def __post_init__(self) -> None:
        if self.tare_samples < 1 or self.max_duration <= 0 or self.settle_timeout <= 0:
            raise ConfigError("tare_samples, max_duration and settle_timeout must be positive")
        if self.latency_cycles < 0:
            raise ConfigError(f"latency_cycles must be >= 0, got {self.latency_cycles}")
        if not (math.isfinite(self.tactile_latency) and self.tactile_latency >= 0):
            raise ConfigError(f"tactile_latency must be >= 0 s, got {self.tactile_latency}")


@dataclass
class EpisodeResult:
    """How an episode ended and what it recorded."""

    outcome: str  # "done", "fault", "tripped", "backend_fault", "timeout", "interrupted"
    reason: str
    log: EpisodeLog
    cycles: int
    duration: float  # backend time [s]
    wall_time: float  # host time [s]

    @property
    def ok(self) -> bool:
        return self.outcome == "done"


class Controller:
    """Runs one episode of the paper's method on any backend.

    Latency. The servo's limit guarantee assumes the joints move by exactly ``qd dt`` per cycle
    from the ``q`` it is given. On a real link the measured ``q`` lags the commands by a few
    cycles (2-3 through ur_rtde on the loopback fake): the servo is then given the predicted
    state ``q + dt * (sum of the last latency_cycles commands)``, so the braking bound holds
    for where the arm will be, not where it was (``ControllerConfig.latency_cycles``).

    ``log`` is the :class:`EpisodeLog` the run records into (a new one by default; a caller may
    pass its own to watch the rows as they come, e.g. :class:`qpflip.app.csv_prefetch.CsvPrefetch`).
    """

    def __init__(
        self,
        backend: Backend,
        servo: QPServo,
        stages: StageMachine,
        tactile_config: TactileConfig = TactileConfig(),
        safety: SafetyConfig = SafetyConfig(),
        config: ControllerConfig = ControllerConfig(),
        shape_sensor: ShapeSensor | None = None,
        log: EpisodeLog | None = None,
    ) -> None:
        self.backend = backend
        self.servo = servo
        self.stages = stages
        self.tactile_config = tactile_config
        self.guard = SafetyGuard(safety, backend.period)
        self.config = config
        self.shape_sensor = shape_sensor
        self.log = log if log is not None else EpisodeLog()  # (an empty one, to record into)
        self._qd = np.zeros(6)
        self._pending: deque[np.ndarray] = deque(maxlen=max(config.latency_cycles, 1))
        self._last_image_t: float | None = None
        self.force_predictor = _force_predictor(config.tactile_latency, backend.period)
        self.last_output: StageOutput | None = None  # the stage machine's last StageOutput
        self.first_output: StageOutput | None = None  # ... and its first (the run's start values)

    # --- set-up ---------------------------------------------------------------------------
    def tare(self) -> TactileProcessor:
        """Hold still and average ``tare_samples`` tactile frames at rest (no contact)."""
        frames: list[TactileFrame] = []
        t0 = None
        while len(frames) < self.config.tare_samples:
            obs = self.backend.read()
            self.backend.command(np.zeros(6))
            t0 = obs.t if t0 is None else t0
            if obs.tactile is not None and (not frames or obs.tactile.t > frames[-1].t):
                frames.append(obs.tactile)
            if obs.t - t0 > self.config.tare_timeout:
                raise SensorError(
                    f"only {len(frames)} tactile frames in {self.config.tare_timeout} s "
                    f"(need {self.config.tare_samples}): is the XELA server streaming?"
                )
        return TactileProcessor(tare(frames, self.tactile_config), self.tactile_config)

    # --- the cycle --------------------------------------------------------------------------
    def run(self, progress: Callable[[float, float], None] | None = None) -> EpisodeResult:
        """Tare, then run the stage machine to Done / Fault, then bring the arm to rest."""
        wall0 = time.monotonic()
        cycles, t_start, t = 0, math.nan, math.nan
        outcome, reason = "timeout", f"max_duration {self.config.max_duration} s reached"
        try:
            processor = self.tare()
            self.stages.reset()
            self.guard.reset()
            while True:
                obs = self.backend.read()
                t = obs.t
                t_start = t if math.isnan(t_start) else t_start
                verdict = self._cycle(obs, processor)
                cycles += 1
                if progress is not None:
                    progress(t - t_start, self.config.max_duration)
                if verdict is not None:
                    outcome, reason = verdict
                    break
                if t - t_start >= self.config.max_duration:
                    break
            self._settle()
        except BackendError as exc:
            outcome, reason = "backend_fault", str(exc)
            self._stop_backend()
        except KeyboardInterrupt:
            outcome, reason = "interrupted", "Ctrl-C"
            self._settle_or_stop()
        except BaseException:
            self._settle_or_stop()
            raise
        duration = (t - t_start) if not math.isnan(t_start) else 0.0
        self.log.summary.update(
            {
                "outcome": outcome,
                "reason": reason,
                "cycles": cycles,
                # the CSV has a row per control cycle and one per cycle of bringing the arm to rest
                "log_rows": len(self.log.rows),
                "settle_rows": len(self.log.rows) - cycles,
                "duration_s": duration,
                "wall_time_s": time.monotonic() - wall0,
            }
        )
        out = self.last_output
        if out is not None:
            self.log.summary.update(
                {
                    "last_stage": out.stage.value,
                    "rub_trials": out.trial,
                    # the run's 0P_des as it started, and the last trial's (raised by Return)
                    "p_des_0": self.first_output.p_des_0 if self.first_output is not None else out.p_des_0,
                    "p_des_0_last": out.p_des_0,
                    "p_des_1": out.p_des_1,
                    "p_des_3": out.p_des_3,
                }
            )
        return EpisodeResult(outcome, reason, self.log, cycles, duration, time.monotonic() - wall0)

    def _cycle(self, obs: Observation, processor: TactileProcessor) -> tuple[str, str] | None:
        """One control cycle; returns (outcome, reason) when the episode must end."""
        features = None
        try:
            features = processor.features(obs.tactile) if obs.tactile is not None else None
        except NonFiniteInputError as exc:
            self.guard.trip = self.guard.trip or Trip(obs.t, f"tactile frame not finite: {exc}")
        position = rotation = J = None
        if math.isfinite(float(obs.q.dot(obs.q))):  # one kinematics pass: pose for the stages, J for the QP
            pose, J = self.servo.robot.kinematics(obs.q)
            # A fresh (4, 4) array: Pinocchio's own pose object is overwritten by the next pass.
            placement = pose.homogeneous
            position, rotation = placement[:3, 3], placement[:3, :3]
        in_shape = self.stages.stage == Stage.SHAPE
        trip = self.guard.check(
            obs.t,
            obs,
            features.p_s if features is not None else None,
            position,
            camera_needed=in_shape and self.shape_sensor is not None,
        )
        if trip is not None:
            self._log(obs, features, position, None, *self._stop_step(obs))
            return "tripped", trip.reason
        # The guard trips on a missing tactile frame and on a non-finite q first.
        assert features is not None and position is not None and rotation is not None
        finger = FingerPose.trusted(position, rotation)  # FK of a finite q
        shape = self._shape(obs) if in_shape else None
        predictor = self.force_predictor
        stage_features = features
        if predictor is not None:  # the press loop against the block only (not a lifted page)
            if self.stages.stage in _PREDICTED_STAGES:
                stage_features = predictor.predict(features)
            else:
                predictor.reset()
        out = self.stages.update(obs.t, stage_features, finger, shape)
        self.last_output = out
        if self.first_output is None:
            self.first_output = out
        for e in out.events:
            self.log.events.append(
                {
                    "t": e.t,
                    "kind": e.kind.value,
                    "from": e.from_stage.value,
                    "to": e.to_stage.value,
                    "reason": e.reason,
                    "values": dict(e.values),
                }
            )
        refs = STOP if out.stop else out.refs
        q_servo = self._predicted_q(obs.q)
        qd, diag = self.servo.step(q_servo, self._qd, refs, jacobian=J if q_servo is obs.q else None)
        self._send(qd)
        if predictor is not None and J is not None:  # the pad's commanded normal velocity (LOCAL v_z)
            predictor.record(float(J[2].dot(qd)), self.backend.period)
        self._log(obs, features, position, out, qd, diag, shape)
        if out.stop:
            return ("done", "stage machine reached Done") if out.fault is None else ("fault", out.fault)
        return None

    def _shape(self, obs: Observation):
        """Run the vision hook once per new camera frame (a stale/missing frame gives None)."""
        if (
            self.shape_sensor is None
            or obs.image is None
            or obs.image_t is None
            or obs.image_t == self._last_image_t
        ):
            return None
        self._last_image_t = obs.image_t
        return self.shape_sensor(obs.image, obs.image_t)

    # --- stopping ---------------------------------------------------------------------------
    def _stop_step(self, obs: Observation):
        """One decelerating command (zero references through the QP), or a backend stop."""
        try:
            qd, diag = self.servo.step(self._predicted_q(obs.q), self._qd, STOP)
        except QpflipError:  # no usable joint state: the robot's own controller must stop
            self._stop_backend()
            return np.zeros(6), None
        self._send(qd)
        if self.force_predictor is not None:
            self.force_predictor.reset()
        return qd, diag

    def _predicted_q(self, q: np.ndarray) -> np.ndarray:
        """Measured q advanced by the commands the measurement does not show yet."""
        if self.config.latency_cycles == 0 or not self._pending:
            return q
        return q + self.backend.period * np.sum(self._pending, axis=0)

    def _send(self, qd: np.ndarray) -> None:
        self.backend.command(qd)
        self._qd = qd
        if self.config.latency_cycles:
            self._pending.append(qd)

    def _settle(self) -> None:
        """Decelerate within the limits until at rest (or timeout), then ``Backend.stop()``."""
        t0 = None
        while np.max(np.abs(self._qd)) > self.config.rest_speed:
            obs = self.backend.read()
            t0 = obs.t if t0 is None else t0
            if obs.t - t0 > self.config.settle_timeout:
                break
            qd, diag = self._stop_step(obs)
            self._log(obs, None, None, None, qd, diag)
        self._stop_backend()

    def _settle_or_stop(self) -> None:
        try:
            self._settle()
        except BaseException:
            self._stop_backend()

    def _stop_backend(self) -> None:
        try:
            self.backend.stop()
        except BackendError as exc:
            log.error("backend stop failed: %s", exc)
        self._qd = np.zeros(6)
        self._pending.clear()
        if self.force_predictor is not None:
            self.force_predictor.reset()

    # --- logging ----------------------------------------------------------------------------
    def _log(
        self,
        obs: Observation,
        features: TactileFeatures | None,
        position: np.ndarray | None,
        out: StageOutput | None,
        qd: np.ndarray,
        diag: ServoDiagnostics | None,
        shape: object = None,
    ) -> None:
        """Append this cycle's row (columns of :data:`qpflip.control.log.COLUMNS`; blanks are None).

        The row is built straight in the order of ``qpflip.control.log.SCALAR_COLUMNS`` (after
        ``t``), with no per-cycle dict; ``tests/test_controller_log.py`` checks the order.
        """
        theta = x_c = None
        if shape is not None:
            measured = getattr(shape, "features", None)
            if measured is not None and getattr(measured, "ok", False):
                theta, x_c = measured.theta_deg, measured.x_c_px
        if diag is not None:
            names = diag.binding
            # "i:name" for each binding entry, or None when none binds (the usual cycle)
            binding = ";".join([f"{i}:{b}" for i, b in enumerate(names) if b]) if any(names) else None
            # The status as its plain str value: a row of floats, str and None is untracked by the
            # garbage collector at its first pass, while an enum member (an object with a __dict__)
            # kept every row tracked, and each gen-1 pass then walked thousands of rows: 6-15 ms
            # inside one cycle, the episodes' only cycles over 4 ms (docs/benchmarks.md).
            status = diag.status.value
            servo: tuple[Any, ...] = (diag.solve_time * 1e6, diag.step_time * 1e6, status, binding)
        else:
            servo = _NO_SERVO
        x, y, z = position.tolist() if position is not None else _NO_FINGER
        if out is not None:
            refs = out.refs
            events = ";".join([e.reason for e in out.events]) or None if out.events else None
            if features is not None:
                scalars: tuple[Any, ...] = (
                    out.stage.value,
                    features.p_s,
                    features.p_dif,
                    features.t_s,
                    features.mu,
                    int(features.contact),
                    out.p_des,
                    out.alpha,
                    out.delta_alpha,
                    out.slide,
                    refs.v_t,
                    refs.v_v,
                    refs.omega_x,
                    out.trial,
                    x,
                    y,
                    z,
                    theta,
                    x_c,
                    *servo,
                    events,
                )
            else:
                scalars = (
                    (out.stage.value,)
                    + _NO_TACTILE
                    + (
                        out.p_des,
                        out.alpha,
                        out.delta_alpha,
                        out.slide,
                        refs.v_t,
                        refs.v_v,
                        refs.omega_x,
                        out.trial,
                    )
                    + (x, y, z, theta, x_c)
                    + servo
                    + (events,)
                )
        else:
            tactile = (
                (features.p_s, features.p_dif, features.t_s, features.mu, int(features.contact))
                if features is not None
                else _NO_TACTILE
            )
            scalars = ("stopping",) + tactile + _NO_STAGE + (x, y, z, theta, x_c) + servo + (None,)
        self.log.append_row(obs.t, np.asarray(obs.q, dtype=float), np.asarray(qd, dtype=float), scalars)


_PREDICTED_STAGES = (Stage.PRESS, Stage.RUB)
"""Stages whose P_s the force predictor advances: the press loop holds the pad on the block."""


def _force_predictor(tactile_latency: float, period: float) -> ForcePredictor | None:
    """The P_s predictor for a declared tactile latency, or None (none declared, or < 1/2 cycle)."""
    cycles = round(tactile_latency / period)
    return ForcePredictor(ForcePredictorConfig(cycles)) if cycles >= 1 else None


_NO_TACTILE = (None,) * 5
_NO_STAGE = (None,) * 8
_NO_FINGER = (None,) * 3
_NO_SERVO = (None,) * 4
