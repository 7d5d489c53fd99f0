"""The page-turning stage machine: Press -> Rub -> Up -> Shape Control -> Done (paper sec. III-C).

Every cycle :meth:`StageMachine.update` turns tactile features and the finger pose (forward
kinematics of the measured joints) into the QP servo's :class:`~qpflip.servo.tasks.TaskReferences`:
omega_x = +PID(P_dif) (eq. 3-4, reverse acting), V_v = PID(P_des - P_s) (eq. 5 with the
tasks.py sign: positive presses harder), and V_t from the stage (0 in Press,
2V_t in Rub, 3V_t in Up, 4V_t from the shape hook, eq. 9). Without contact (the approach, or
a brief loss) V_v = v_approach and omega_x = 0, and both PIDs restart on contact.

Transitions (parameters in :class:`~qpflip.control.stage_config.StageConfig`; the full rules, signs
and choices are in docs/control_logic.md):
- Press -> Rub: |P_s - P_des| <= press_tolerance held for press_settle_time.
- Rub -> Return -> Press (restart, :mod:`qpflip.control.adaptive`; Return lifts off and goes back to
  where the rub started, unless ``return_to_start`` is off: then Rub -> Press directly) or, once
  rubbing is effective, Rub -> Up when
  |mu| <= mu_zero_eps held for mu_zero_hold, or P_s <= rub_collapse_ratio x P_des held as
  long (the page left the block; 1P_des := P_des).
- Up (P_des := k 1P_des) -> Shape: local minimum of the EMA-filtered (signed) mu, or |mu| in
  the zero band once armed (after up_zero_arm_time, or after |mu| left the band). Shape starts
  from the force the page carries (P_des := min(filtered P_s, 3P_des)).
- Shape -> Done after shape_duration. Any stage -> Fault: P_s > p_max, contact lost after the
  first contact, stage timeout, too many rub trials, adaptive P_des above its limit.
Done and Fault command a stop (zero references, ``stop=True``) and are latched until reset().

alpha is measured from the start of the current trial (the last Press entry), delta_alpha and
the sliding distance from the start of the current stage; a cycle that changes stage reports
them against the new stage (so 0), its event holds the values that caused it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import numpy as np

from qpflip.control.adaptive import AdaptivePressForce, FingerPose, distance, rotation_about_x
from qpflip.control.pid import PID
from qpflip.control.signals import Ema, HoldTimer, LocalMinimum
from qpflip.control.stage_config import (
    HALTED,
    EventKind,
    ShapeController,
    Stage,
    StageConfig,
    StageEvent,
    StageOutput,
)
from qpflip.control.tactile import TactileFeatures
from qpflip.errors import NonFiniteInputError, SensorError
from qpflip.servo.tasks import STOP, TaskReferences

RUB_MU_SENSE = 0.1
"""|mu| from which Rub takes the sense of the rubbing friction (the sign mu falls from to 0)."""

__all__ = [
    "EventKind",
    "FingerPose",
    "ShapeController",
    "Stage",
    "StageConfig",
    "StageEvent",
    "StageMachine",
    "StageOutput",
]


class StageMachine:
    """Press -> Rub -> Up -> Shape Control -> Done, with faults (see the module docstring)."""

    def __init__(
        self, config: StageConfig | None = None, shape_controller: ShapeController | None = None
    ) -> None:
        self.config = config or StageConfig()
        self.shape_controller = shape_controller
        self.adaptive = AdaptivePressForce(self.config)
        self._press_pid = PID(self.config.press_gains)
        gains = self.config.press_gains
        self._up_press_gains = replace(gains, out_min=min(gains.out_min, -self.config.up_retreat_speed))
        self._tilt_pid = PID(self.config.tilt_gains)
        cfg = self.config
        self._reflex_above = cfg.reflex_ratio * cfg.p_max if cfg.reflex_ratio < 1.0 else math.inf
        self._timeouts = {
            Stage.PRESS: cfg.press_timeout,
            Stage.RUB: cfg.rub_timeout,
            Stage.UP: cfg.up_timeout,
            Stage.RETURN: cfg.return_timeout,
        }
        self._handlers = {
            Stage.PRESS: self._press,
            Stage.RUB: self._rub,
            Stage.UP: self._up,
            Stage.SHAPE: self._shape,
            Stage.RETURN: self._return,
        }
        self.reset()

    def reset(self) -> None:
        """Forget the episode: next update starts at Press with the configured 0P_des."""
        cfg = self.config
        self.adaptive.reset()
        self._press_pid.reset()
        self._tilt_pid.reset()
        self.stage = Stage.PRESS
        self.fault: str | None = None
        self.events: list[StageEvent] = []
        self._emitted: list[StageEvent] = []
        self._t_prev: float | None = None
        self._t0 = self._last_contact = math.nan
        self._touched = False
        self._p_des, self._v_t = self.adaptive.p_des, 0.0
        self._trial_rot: np.ndarray | None = None
        self._stage_rot: np.ndarray | None = None
        self._stage_pos: np.ndarray | None = None
        # (z, y) columns of those references
        self._trial_cols: tuple[np.ndarray, np.ndarray] | None = None
        self._stage_cols: tuple[np.ndarray, np.ndarray] | None = None
        self._rub_start_pos: np.ndarray | None = None
        self._rub_start_rot: np.ndarray | None = None
        self._rub_mu_sense = 0.0
        self._return_refs = STOP
        self._lifted_since = math.nan
        self._settled = HoldTimer(cfg.press_settle_time)
        self._mu_zero = HoldTimer(cfg.mu_zero_hold)
        self._collapsed = HoldTimer(cfg.mu_zero_hold)
        self._mu_ema = Ema(cfg.up_mu_tau)
        self._p_s_ema = Ema(cfg.up_mu_tau)
        self._p_s_up = math.nan
        self._mu_min = LocalMinimum(cfg.up_min_margin, cfg.up_min_window)
        self._zero_armed = self._up_armed = False
        self._t_up_armed = math.nan
        self._slip_ema = Ema(cfg.up_mu_tau)
        self._slid = HoldTimer(cfg.slip_revoke_time)  # slip_revoke's hold
        self._p_s_prev = math.inf  # P_s of the previous cycle (Up's back-off while it rises)
        self._touch_z: float | None = None  # pad centre height at the first contact (edge guard)
        self.mu_slip = math.nan  # largest low-passed |mu| of ineffective rubbing (the pad sliding)
        self._mu_slip_before = math.inf  # mu_slip when the current rub trial began
        self._alpha = self._d_alpha = self._slide = 0.0
        self._shape_in: Any | None = None

    def update(
        self, t: float, features: TactileFeatures, finger: FingerPose, shape: Any | None = None
    ) -> StageOutput:
        """Advance one servo cycle at time t [s] and return the references and the log row.

        Raises:
            NonFiniteInputError: t, P_s or P_dif is NaN/inf, or the shape hook returned one.
            SensorError: t went backwards.
        """
        f = features
        if not (math.isfinite(t) and math.isfinite(f.p_s) and math.isfinite(f.p_dif)):
            raise NonFiniteInputError(
                f"stage machine inputs must be finite: t={t}, P_s={f.p_s}, P_dif={f.p_dif}; "
                "drop the frame upstream"
            )
        if self._t_prev is not None and t < self._t_prev:
            raise SensorError(f"time went backwards ({self._t_prev} -> {t}); feed monotonic timestamps")
        dt = 0.0 if self._t_prev is None else t - self._t_prev
        self._t_prev = t
        self._emitted = []
        if self._trial_rot is None:
            self._emit(t, EventKind.START, Stage.PRESS, "episode start", {"p_des": self._p_des})
            self._enter(Stage.PRESS, t, finger)
        before = self.stage
        self._measure(finger)
        self._shape_in = shape
        if self.stage not in HALTED:
            self._check_faults(t, f)
        if self.stage not in HALTED:
            self._handlers[self.stage](t, f, finger)
        if self.stage is not before:
            self._measure(finger)  # report against the new stage's start
        if self.stage in HALTED:
            refs = STOP
        elif self.stage is Stage.RETURN:
            refs = self._return_refs
        else:
            if f.contact:
                if self.stage is Stage.UP:  # back off faster while the force still climbs
                    rising = f.p_s > self._p_s_prev
                    self._press_pid.gains = self._up_press_gains if rising else self.config.press_gains
                v_v = self._press_pid.update(self._p_des, f.p_s, dt)
                if f.p_s > self._reflex_above:  # over-force reflex: back off fast, then PID
                    v_v = min(v_v, -self.config.reflex_speed)
                omega_x = self._tilt_pid.update(0.0, f.p_dif, dt)
            else:  # approach (or regain) the page; both loops start afresh on contact
                self._press_pid.reset()
                self._tilt_pid.reset()
                v_v, omega_x = self.config.v_approach, 0.0
            v_t = self._v_t
            if f.contact and self._touch_z is None:
                self._touch_z = float(finger.position[2])
            if self.stage is Stage.SHAPE and self.config.edge_guard and self._touch_z is not None:
                v_t, v_v, omega_x = self._edge_guard(finger, v_t, v_v, omega_x)
            refs = TaskReferences(v_t, v_v, omega_x)
        self._p_s_prev = f.p_s
        a = self.adaptive
        mu_f = self._mu_ema.value if self.stage is Stage.UP else math.nan
        return StageOutput(
            t,
            self.stage,
            refs,
            self._p_des,
            refs.v_t,
            self._alpha,
            self._d_alpha,
            self._slide,
            a.trials,
            a.p_des_0,
            a.p_des_1,
            a.p_des_3,
            mu_f,
            tuple(self._emitted),
            self.fault,
            self.stage in HALTED,
        )

    def _measure(self, finger: FingerPose) -> None:
        """alpha since the trial start; delta_alpha and slide since the stage start.

        :func:`~qpflip.control.adaptive.rotation_about_x` against the trial's and the stage's reference,
        with the references' columns copied once at :meth:`_enter` (a contiguous copy gives
        the same dot products as the strided column). ``a.dot(b)`` is the same BLAS dot as
        ``a @ b`` (same values), for about half the call overhead.
        """
        y = finger.rotation[:, 1]
        assert self._trial_cols is not None and self._stage_cols is not None
        assert self._stage_pos is not None  # set by the first _enter
        (t2, t1), (s2, s1) = self._trial_cols, self._stage_cols
        self._alpha = math.atan2(float(t2.dot(y)), float(t1.dot(y)))
        self._d_alpha = math.atan2(float(s2.dot(y)), float(s1.dot(y)))
        self._slide = distance(self._stage_pos, finger.position)

    # -- stages -----------------------------------------------------------------------------

    def _press(self, t: float, f: TactileFeatures, finger: FingerPose) -> None:
        err = f.p_s - self._p_des
        if self._settled.update(t, f.contact and abs(err) <= self.config.press_tolerance):
            self._enter(Stage.RUB, t, finger, "press force settled", {"p_s": f.p_s, "p_des": self._p_des})

    def _rub(self, t: float, f: TactileFeatures, finger: FingerPose) -> None:
        a, cfg = self.adaptive, self.config
        if self._rub_mu_sense == 0.0 and math.isfinite(f.mu) and abs(f.mu) >= RUB_MU_SENSE:
            self._rub_mu_sense = math.copysign(1.0, f.mu)  # the rub's friction: the first grip
        sliding = False
        if not a.effective and f.contact and math.isfinite(f.mu):  # the pad slides over the page
            slip = self._slip_ema.update(t, abs(f.mu))
            # slip veto: a pad pulling at its friction measured in earlier trials slides
            sliding = cfg.slip_veto and slip >= cfg.grip_margin * self._mu_slip_before
            if not slip <= self.mu_slip:  # also when mu_slip is still NaN
                self.mu_slip = slip
        step = a.rub_step(t, self._d_alpha, self._slide, sliding)
        slid = False
        if a.effective and cfg.slip_revoke and f.contact and math.isfinite(f.mu):
            # the pad still at its friction, long after "effective": it slides, it does not drag
            at_friction = self._slip_ema.update(t, abs(f.mu)) >= cfg.slip_revoke_ratio * self.mu_slip
            slid = self._slid.update(t, at_friction)  # mu_slip NaN (no slip seen yet): False
        vals = {
            "delta_alpha": self._d_alpha,
            "slide": self._slide,
            "p_des": a.p_des,
            "trial": float(a.trials),
        }
        if step.became_effective:
            self._emit(t, EventKind.EFFECTIVE, Stage.RUB, "rubbing effective", vals)
        for _ in range(step.raised):
            self._emit(t, EventKind.RAISE, Stage.RUB, "ineffective interval: P_des += dP", vals)
        self._p_des = a.p_des
        if step.over_limit:
            self._to_fault(t, f"adaptive P_des would exceed p_des_limit={cfg.p_des_limit}", vals)
        elif step.restart and a.trials >= cfg.max_rub_trials:
            self._to_fault(t, f"too many rub trials (max_rub_trials={cfg.max_rub_trials})", vals)
        elif step.restart:
            a.restart()
            to = Stage.RETURN if cfg.return_to_start else Stage.PRESS
            self._enter(to, t, finger, "ineffective-rubbing counter tripped", vals)
        elif slid:
            vals = {"mu": f.mu, "mu_slip": self.mu_slip, **vals}
            if not a.revoke_effective():
                self._to_fault(t, f"adaptive P_des would exceed p_des_limit={cfg.p_des_limit}", vals)
                return
            self._p_des = vals["p_des"] = a.p_des
            self._emit(t, EventKind.RAISE, Stage.RUB, "effective rubbing revoked: P_des += dP", vals)
            if a.trials >= cfg.max_rub_trials:
                self._to_fault(t, f"too many rub trials (max_rub_trials={cfg.max_rub_trials})", vals)
                return
            a.restart()
            to = Stage.RETURN if cfg.return_to_start else Stage.PRESS
            self._enter(to, t, finger, "the pad slid at its friction after effective rubbing", vals)
        elif self._mu_zero.update(t, a.effective and f.contact and self._mu_at_zero(f.mu)):
            self._enter(Stage.UP, t, finger, "mu reached 0", {"mu": f.mu, **vals})
        elif self._collapsed.update(
            t, a.effective and f.contact and f.p_s <= cfg.rub_collapse_ratio * self._p_des
        ):
            vals = {"mu": f.mu, "p_s": f.p_s, **vals}
            self._enter(Stage.UP, t, finger, "press force collapsed (page separated)", vals)

    def _mu_at_zero(self, mu: float) -> bool:
        """Rub's "mu = 0": mu has come down to the zero band *or through it*.

        The rub's friction sense is that of the trial's first |mu| >= ``RUB_MU_SENSE`` (the skin
        gripping as the rub starts; +1 until then); mu counts as reached 0 when mu times that sense is at most
        ``mu_zero_eps``. A page near separation turns fast and mu can cross the band between
        two cycles, or within less than mu_zero_hold; |mu| <= eps alone then misses it.
        """
        if not math.isfinite(mu):
            return False
        return (self._rub_mu_sense or 1.0) * mu <= self.config.mu_zero_eps

    def _return(self, t: float, f: TactileFeatures, finger: FingerPose) -> None:
        """Lift off, then turn back and slide back to the rub's start, then press again."""
        cfg = self.config
        if f.contact or math.isnan(self._lifted_since):
            self._lifted_since = math.nan if f.contact else t
        lifting = f.contact or t - self._lifted_since < cfg.lift_time
        y_f = finger.rotation[:, 1]  # y_F in the world
        assert self._rub_start_pos is not None and self._rub_start_rot is not None  # Rub set them
        along = float(y_f.dot(self._rub_start_pos - finger.position))  # distance left along y_F
        angle = rotation_about_x(self._rub_start_rot, finger.rotation)  # turned since the rub start
        if lifting:
            self._return_refs = TaskReferences(0.0, -cfg.v_lift, 0.0)
            return
        v_t = min(max(cfg.return_gain * along, -cfg.v_return), cfg.v_return)
        self._return_refs = TaskReferences(v_t, 0.0, -cfg.return_gain * angle)
        if abs(along) <= cfg.return_tolerance and abs(angle) <= 10 * cfg.return_tolerance:
            self._enter(
                Stage.PRESS,
                t,
                finger,
                "back at the rub start",
                {"along": along, "angle": angle, "p_des": self._p_des},
            )

    def _up(self, t: float, f: TactileFeatures, finger: FingerPose) -> None:
        if not f.contact:
            self._mu_zero.reset()
            return
        cfg = self.config
        if not self._up_armed:
            # Up's end is judged only once the pressure reduction has taken effect (the page
            # carries no more than 3P_des). Rub may end as mu crosses 0 with the page still on
            # the block; it separates in Up, and its transient (P_s collapsing, mu jumping) is
            # not Up's local minimum. The detectors start afresh here.
            if f.p_s > self._p_des + cfg.press_tolerance:
                return
            self._up_armed, self._t_up_armed = True, t
            self._mu_ema = Ema(cfg.up_mu_tau)
            self._p_s_ema = Ema(cfg.up_mu_tau)
            self._mu_min = LocalMinimum(cfg.up_min_margin, cfg.up_min_window)
        y = self._mu_ema.update(t, f.mu)  # signed: "mu reaches its local minimum" (sec. III-C)
        self._p_s_up = self._p_s_ema.update(t, f.p_s)
        self._zero_armed = (
            self._zero_armed
            or abs(y) > cfg.mu_zero_eps + cfg.up_min_margin
            or t - self._t_up_armed >= cfg.up_zero_arm_time
        )
        vals = {"mu": f.mu, "mu_filtered": y, "p_des": self._p_des}
        # Once separated, the held page carries what its shape allows (a buckling plateau), often
        # less than 3P_des: a reference far above it winds the force loop up and rolls the page
        # over the spine. Anti-windup: P_des leads P_s by <= up_p_lead.
        self._p_des = max(min(self._p_des, f.p_s + cfg.up_p_lead), self._grip_floor(f))
        if self._mu_min.update(t, y):
            vals["mu_min"] = self._mu_min.trough
            self._enter(Stage.SHAPE, t, finger, "mu local minimum", vals)
        elif self._mu_zero.update(t, self._zero_armed and abs(y) <= cfg.mu_zero_eps):
            self._enter(Stage.SHAPE, t, finger, "mu reached 0", vals)

    def _shape(self, t: float, f: TactileFeatures, finger: FingerPose) -> None:
        cfg = self.config
        if self.shape_controller is not None:
            dp, v_t = self.shape_controller.update(t, self._shape_in)
            if not (math.isfinite(dp) and math.isfinite(v_t)):
                raise NonFiniteInputError(f"shape controller returned dP_des={dp}, V_t={v_t}; fix the hook")
            # P_des leads the measured force by at most shape_p_lead: a page at its buckling
            # plateau cannot carry more, and a reference far beyond it only winds the loops up.
            self._p_des += dp
            self._v_t = min(max(v_t, -cfg.shape_v_t_max), cfg.shape_v_t_max)
        if f.contact:  # with or without a hook: a held P_des the page cannot carry winds up too
            p_des = min(max(self._p_des, f.p_s - cfg.shape_p_lead), f.p_s + cfg.shape_p_lead)
            p_des = max(p_des, cfg.shape_p_des_min, self._grip_floor(f))
            self._p_des = min(p_des, cfg.p_des_limit)
        if t - self._t0 >= cfg.shape_duration:
            self._enter(Stage.DONE, t, finger, "shape control time elapsed", {"p_des": self._p_des})

    def _edge_guard(
        self, finger: FingerPose, v_t: float, v_v: float, omega_x: float
    ) -> tuple[float, float, float]:
        """Keep the pad's lower edge above the first-contact height (StageConfig.edge_guard).

        The pad's edges are at +-pad_side/2 along y_F, so the lower one is (pad_side/2)|y_F . z_W|
        below the pad centre. While it is ``depth`` below the floor (the pad centre's height at
        the episode's first contact, i.e. the page block's top), the world-up direction's
        components along y_F and z_F, times v_up = min(gain * depth, speed), are added to V_t and
        V_v: the pad moves straight up at v_up (x_F horizontal) on top of the loops' commands.
        The tilt loop is left alone unless ``edge_guard_holds_tilt`` (docs/control_logic.md
        sec. 8, round 5: holding it lost the page).

        Returns:
            (V_t, V_v, omega_x) for the servo.
        """
        cfg = self.config
        assert self._touch_z is not None  # the caller checks
        r = finger.rotation
        y_up, z_up = float(r[2, 1]), float(r[2, 2])  # world-z components of y_F and z_F
        half = 0.5 * cfg.pad_side
        depth = self._touch_z - (float(finger.position[2]) - half * abs(y_up))
        if depth <= 0.0:
            return v_t, v_v, omega_x
        v_up = min(cfg.edge_guard_gain * depth, cfg.edge_guard_speed)
        # A turn about x_F moves the edge at s (a/2) y_F by omega s (a/2) z_F: it lowers the
        # lower edge (s = +1 when y_F points down) when omega * s * z_F.z_W < 0.
        side = 1.0 if y_up < 0.0 else -1.0
        if cfg.edge_guard_holds_tilt and omega_x * side * z_up < 0.0:
            omega_x = 0.0
        return v_t + v_up * y_up, v_v + v_up * z_up, omega_x

    def _grip_floor(self, f: TactileFeatures) -> float:
        """The press force that keeps |T_s| within grip_margin of the measured slip friction.

        ``|T_s| / (grip_margin * mu_slip)``, capped at 1P_des (the force the page carried in Rub:
        a pad that keeps sliding is never pressed beyond it); 0 with the guard off, before any
        slip was measured, or without a finite T_s (docs/control_logic.md sec. 8).
        """
        cfg = self.config
        if not (cfg.grip_guard and self.mu_slip > 0.0 and math.isfinite(f.t_s)):
            return 0.0
        cap = self.adaptive.p_des_1
        return min(abs(f.t_s) / (cfg.grip_margin * self.mu_slip), cap if cap > 0.0 else 0.0)

    # -- transitions ------------------------------------------------------------------------

    def _check_faults(self, t: float, f: TactileFeatures) -> None:
        cfg = self.config
        if f.contact and self.stage is not Stage.RETURN:  # leaving the page is Return's job
            self._touched, self._last_contact = True, t
        if f.p_s > cfg.p_max:
            self._to_fault(t, f"P_s above p_max={cfg.p_max}", {"p_s": f.p_s, "p_des": self._p_des})
        elif self._touched and t - self._last_contact > cfg.contact_loss_timeout:
            self._to_fault(t, "contact lost", {"lost_for": t - self._last_contact, "p_s": f.p_s})
        elif t - self._t0 > self._timeouts.get(self.stage, math.inf):
            vals = {"elapsed": t - self._t0, "p_s": f.p_s, "p_des": self._p_des}
            self._to_fault(t, f"{self.stage.value} stage timeout", vals)

    def _to_fault(self, t: float, reason: str, values: Mapping[str, float]) -> None:
        self.fault = reason
        self._enter(Stage.FAULT, t, None, reason, values)

    def _enter(
        self,
        stage: Stage,
        t: float,
        finger: FingerPose | None,
        reason: str = "",
        values: Mapping[str, float] | None = None,
    ) -> None:
        if reason:
            self._emit(t, EventKind.TRANSITION, stage, reason, values or {}, from_stage=self.stage)
        self.stage, self._t0 = stage, t
        if finger is not None:
            self._stage_rot, self._stage_pos = finger.rotation, finger.position
            self._stage_cols = _ref_columns(finger.rotation)
        self._mu_zero.reset()
        self._collapsed.reset()
        cfg, a = self.config, self.adaptive
        self._press_pid.gains = cfg.press_gains  # Up's faster back-off is chosen per cycle
        if stage is Stage.PRESS:
            assert finger is not None  # Press is entered with the finger pose
            self._trial_rot = finger.rotation
            self._trial_cols = _ref_columns(finger.rotation)
            self._p_des, self._v_t = a.begin_press(), 0.0
            self._settled.reset()
        elif stage is Stage.RUB:
            a.begin_rub(t)
            self._slip_ema = Ema(cfg.up_mu_tau)  # each trial's sliding measured afresh
            self._slid.reset()
            self._mu_slip_before = self.mu_slip if self.mu_slip > 0.0 else math.inf
            self._rub_mu_sense = 0.0
            self._v_t = cfg.v_t_rub
            if self._rub_start_pos is None and finger is not None:  # where trial 1's rub began
                self._rub_start_pos, self._rub_start_rot = finger.position, finger.rotation
        elif stage is Stage.RETURN:
            self._v_t, self._lifted_since = 0.0, math.nan
            self._return_refs = TaskReferences(0.0, -cfg.v_lift, 0.0)  # first, lift off
            self._touched = False  # leaving the page is the point: re-arm contact-loss on touch
            self._press_pid.reset()
            self._tilt_pid.reset()
        elif stage is Stage.UP:
            self._p_des, self._v_t = a.finish_rub(), cfg.v_t_up
            self._mu_ema = Ema(cfg.up_mu_tau)
            self._p_s_ema = Ema(cfg.up_mu_tau)
            self._p_s_up = math.nan
            self._mu_min = LocalMinimum(cfg.up_min_margin, cfg.up_min_window)
            self._zero_armed = self._up_armed = False
        elif stage is Stage.SHAPE:
            self._v_t = 0.0
            # The press loop's integral from Up (pushing the held page toward its plateau) would
            # keep the pad moving toward the spine at Shape's bumpless P_des; start it afresh.
            self._press_pid.reset()
            if math.isfinite(self._p_s_up):  # bumpless: start from the force the page carries
                self._p_des = min(max(self._p_s_up, cfg.shape_p_des_min), self._p_des)
            reset = getattr(self.shape_controller, "reset", None)
            if callable(reset):
                reset()
        else:
            self._v_t = 0.0
            self._press_pid.reset()
            self._tilt_pid.reset()

    def _emit(
        self,
        t: float,
        kind: EventKind,
        to_stage: Stage,
        reason: str,
        values: Mapping[str, float],
        from_stage: Stage | None = None,
    ) -> None:
        event = StageEvent(t, kind, from_stage or self.stage, to_stage, reason, dict(values))
        self._emitted.append(event)
        self.events.append(event)


def _ref_columns(rotation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Contiguous copies of a reference rotation's z and y columns, for :meth:`StageMachine._measure`."""
    return rotation[:, 2].copy(), rotation[:, 1].copy()
