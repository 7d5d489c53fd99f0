"""The stage machine's data: every parameter (StageConfig) and the records it emits.

Parameters of the stage machine and the adaptive force algorithm (paper sec. III-C/D).

Units: forces in raw XELA counts (as the paper's Table I: critical press forces ~2170 for
low-stiffness books, ~5320 medium, ~8200-9500 high), lengths in m, times in s, angles in rad,
velocities in m/s and rad/s. mu is a ratio of counts (T_s / P_s), not a calibrated coefficient.
The PID gains are starting points for tuning, not values from the paper (it gives none).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from enum import Enum
from typing import Any, Protocol

from qpflip.control.pid import PIDGains
from qpflip.errors import ConfigError
from qpflip.servo.tasks import TaskReferences


def _press_gains() -> PIDGains:
    # V_v = PID(P_des - P_s), eq. (5): 1000 counts of error -> 16 mm/s, capped at 5 mm/s. On the
    # simulated pad (~1.5e7 counts per m of travel) kp closes ~20 % of the error per 8 ms cycle:
    # the force must hold while the hump grows and the page turns, or the pad slips off it.
    return PIDGains(kp=1.6e-5, ki=4e-6, kd=0.0, out_min=-0.005, out_max=0.005, d_tau=0.02)


def _tilt_gains() -> PIDGains:
    # omega_x = +PID(P_dif), eq. (3)-(4): 1000 counts of imbalance -> 0.02 rad/s, capped at 0.2.
    # The simulated pad gives ~94000 counts of P_dif per rad of misalignment: 5e-4 closes the
    # loop with a ~20 ms time constant (94000 * 5e-4 = 47 /s), inside 125 Hz (unstable above ~1e-3).
    # Clamp at 1 rad/s: the page under the pad turns up to ~0.5 rad/s near separation, and a
    # finger that falls behind it loses the pad's grip (0.2 rad/s did, for the stiffer books).
    return PIDGains(kp=5e-4, ki=0.0, kd=0.0, out_min=-1.0, out_max=1.0, d_tau=0.02, reverse=True)


EFFECTIVE_RUBBING = ("turning", "paper")
"""The effective-rubbing rules (StageConfig.effective_rubbing): ours, and the paper's literal one."""


@dataclass(frozen=True)
class StageConfig:
    """Parameters of Press -> Rub -> Up -> Shape Control (defaults: the paper's where it has one).

    Adaptive press force (sec. III-D):
        p_des_0: Initial press force 0P_des [counts].
        dp: Increment of P_des per ineffective interval [counts].
        dp_fraction: ... at most this fraction of P_des (below 3000 counts with the defaults):
            a trial raises P_des by ~4 increments before its counter trips, and 4 x 75 counts
            are 15-20 % of a 1500-2000-count book, the resolution of the found 1P_des.
        ineffective_interval: Length of one rubbing interval judged effective or not [s]
            (the paper's "servo cycle"; a time so the behaviour does not depend on 125/500 Hz).
        effective_rubbing: How rubbing is judged effective. "paper": the paper's literal rule,
            |delta_alpha| > delta_alpha_c. "turning" (default): the finger has turned by more
            than effective_alpha, in one sense, for effective_hold without a break (a page
            dragged on a stiff block turns the finger by only ~1-1.7 deg in the
            slide_threshold the counter allows; docs/control_logic.md, "Robustness").
        delta_alpha_c: The paper's rule: effective once |delta_alpha| exceeds this [rad] (2 deg).
        effective_alpha: The "turning" rule's angle [rad].
        effective_hold: The "turning" rule's hold [s].
        slide_threshold: Ineffective-rubbing counter threshold: sliding distance since the rub
            trial started [m]; reaching it restarts at Press with 0P_des := P_des.
        max_rub_trials: Fault instead of starting rub trial number max_rub_trials + 1.
        p_des_limit: Fault when an adaptive raise would take P_des above this [counts].
        k_up: 3P_des = k_up * 1P_des (paper: 0.5).
    Velocities:
        v_approach: V_v towards the page while there is no contact [m/s].
        v_t_rub: 2V_t, tangential velocity of Rub along +y_F [m/s].
        v_t_up: 3V_t, tangential velocity of Up along +y_F [m/s].
        shape_v_t_max: |4V_t| bound on the shape controller's velocity [m/s].
    Press:
        press_tolerance: |P_s - P_des| counted as settled [counts].
        press_settle_time: How long it must stay settled [s].
    Transitions on mu (sec. III-C), on |mu| so the shear sign convention does not matter:
        mu_zero_eps: |mu| <= eps counts as "mu = 0".
        mu_zero_hold: ... for this long without a break [s] (rejects noise crossings).
        rub_collapse_ratio: Rub (once effective) also ends when P_s <= this x P_des for
            mu_zero_hold: the press force collapsed because the page left the block (the block
            reaction under the pad is gone, the held page carries a fraction of P_des), and
            mu may have jumped past 0 (from +0.02 to +0.5 in one cycle) without being seen there.
        up_mu_tau: Time constant of the EMA low-pass on |mu| in Up [s].
        up_min_margin: A local minimum needs a fall of this much from the running maximum, then
            a rise of this much above the running minimum.
        up_min_window: ... the rise held for this long [s].
        up_zero_arm_time: In Up, "mu reaches 0" counts once this long has passed since the
            pressure was reduced to 3P_des, or once |mu| has left the zero band [s].
    Restart (after the ineffective-rubbing counter trips; the paper restarts "from stage 1"):
        return_to_start: Lift off and go back to where the rub started, turned back to the
            trial's orientation, before pressing again. Without it each restart presses where
            the finger slid to: nearer the spine, where the page needs more force, so trials
            would not measure the same critical force.
        v_lift: Normal velocity away from the page while lifting [m/s].
        lift_time: Keep lifting this long after contact is lost [s].
        v_return: Largest tangential velocity going back [m/s].
        return_gain: Proportional gain on the distance / angle left [1/s].
        return_tolerance: Back at the start within this distance [m] (and 10x this in rad).
        return_timeout: Fault when going back takes longer [s].
    Shape control:
        shape_duration: Time in Shape Control before Done [s].
        shape_p_des_min: Lower bound on P_des in Shape Control [counts].
        shape_p_lead: In Shape Control P_des stays within this of the measured P_s [counts]
            (anti-windup: the increments of eq. 8 cannot run away from what the page carries).
        up_retreat_speed: In Up, in a cycle where P_s has risen since the last one, the press
            loop may back off at up to this speed [m/s] (its lower output clamp; otherwise, and
            in the other stages, press_gains' own): P_des has just halved (3P_des = k_up 1P_des)
            while the released page turns up into the pad, so P_s climbs in the first 0.2-0.4 s
            of Up on heavy pages (docs/control_logic.md sec. 8, round 4).
        up_p_lead: In Up, once armed, P_des stays at most this above the measured P_s [counts]:
            a held page at its buckling plateau does not carry more, and each count of lead
            pushes the pad (kp 1.6e-5 m/s per count: 100 counts -> 1.6 mm/s) toward the spine.
        slip_revoke: Once rubbing is effective, a trial in which the 50 ms low-passed |mu| stays
            at least slip_revoke_ratio x mu_slip for slip_revoke_time is the pad sliding over the
            page at its own friction, not dragging it: the declaration is revoked, P_des is raised
            by one dP and the trial restarts as after the counter (docs/control_logic.md sec. 8,
            round 5). Inactive until a slip has been measured.
        slip_revoke_ratio: Fraction of mu_slip that counts as sliding.
        slip_revoke_time: How long it must hold [s].
    Grip (Up and Shape Control, docs/control_logic.md sec. 8, round 4):
        grip_guard: Keep the held page's tangential load inside the pad's friction cone: in Up
            and Shape P_des >= |T_s| / (grip_margin * mu_slip), mu_slip being the largest
            low-passed |mu| measured while the pad slid over the page in ineffective rubbing
            (the finger-page kinetic friction, a sensor reading), capped at 1P_des.
            Inactive until a slip has been measured. Off: the paper's Up/Shape as they are.
        grip_margin: Fraction of mu_slip the tangential load may use before the guard presses
            harder (the grip-force safety margin of slip-reflex controllers).
        slip_veto: Rubbing cannot turn effective in a cycle where the rub's low-passed |mu| is
            at least grip_margin x the mu_slip measured in earlier trials: the pad is sliding,
            so a turn of the finger is not the page deforming (a drifting tilt loop on the rig
            turned the finger 0.6 deg while the pad slid at mu 0.96). No veto in trial 1.
            Off by default: in simulation it delays the effective declaration on pages dragged
            at a high |mu|, and the found 1P_des overshoots (docs/control_logic.md sec. 8).
        edge_guard: In Shape Control, keep the pad's lower edge (``pad_side`` / 2 along y_F from
            the pad centre) no lower than the pad centre's height at the episode's first contact
            (the page block's top): below it the pad is driven straight up at edge_guard_gain x
            the depth, at most edge_guard_speed, on top of the loops' commands. Reads only the
            finger's pose (forward kinematics) and the pad's size (docs/control_logic.md sec. 8,
            round 5). "Up" is +z of the frame the finger pose is given in (the robot's base:
            an arm mounted other than upright needs the guard off). Off: Shape Control as before.
        pad_side: Side of the tactile pad along y_F [m] (uSkin 4x4 at 4.7 mm pitch: 18.8 mm).
        edge_guard_gain: The guard's upward speed per metre of depth [1/s].
        edge_guard_speed: The guard's largest upward speed [m/s].
        edge_guard_holds_tilt: Also hold omega_x at 0 while a turn would lower the edge (tried,
            off by default: with the tilt loop held the page slid off, round 5).
    Safety (every stage):
        p_max: Fault when P_s exceeds this [counts].
        reflex_ratio: Over-force reflex: while P_s > reflex_ratio * p_max, V_v is at most
            -reflex_speed (the pad backs off at that speed, whatever the press PID asks);
            1.0 turns it off (docs/control_logic.md sec. 8, round 4).
        reflex_speed: The reflex's normal velocity away from the page [m/s].
        contact_loss_timeout: Fault when contact is lost longer than this after first contact [s].
        press_timeout, rub_timeout, up_timeout: Fault when one stage lasts longer [s]
            (press_timeout includes the approach before first contact).
    Loops:
        press_gains: PID for V_v = PID(P_des - P_s) [m/s per count] (eq. 5).
        tilt_gains: PID for omega_x = +PID(P_dif) [rad/s per count], reverse acting (eq. 3-4).
    """

    p_des_0: float = 1000.0
    dp: float = 75.0
    dp_fraction: float = 0.025
    ineffective_interval: float = 0.2
    effective_rubbing: str = "turning"
    delta_alpha_c: float = math.radians(2.0)
    effective_alpha: float = math.radians(0.5)
    effective_hold: float = 0.05
    slide_threshold: float = 0.004
    max_rub_trials: int = 60
    p_des_limit: float = 12000.0
    k_up: float = 0.5
    v_approach: float = 0.002
    v_t_rub: float = 0.005
    v_t_up: float = 0.005
    shape_v_t_max: float = 0.01
    press_tolerance: float = 100.0
    press_settle_time: float = 0.3
    mu_zero_eps: float = 0.02
    mu_zero_hold: float = 0.05
    rub_collapse_ratio: float = 0.5
    up_mu_tau: float = 0.05
    up_min_margin: float = 0.02
    up_min_window: float = 0.05
    up_zero_arm_time: float = 0.1
    return_to_start: bool = True
    v_lift: float = 0.004
    lift_time: float = 0.3
    v_return: float = 0.01
    return_gain: float = 3.0
    return_tolerance: float = 3e-4
    return_timeout: float = 10.0
    shape_duration: float = 10.0
    shape_p_des_min: float = 300.0
    shape_p_lead: float = 300.0
    up_retreat_speed: float = 0.015
    up_p_lead: float = 100.0
    slip_revoke: bool = True
    slip_revoke_ratio: float = 0.95
    slip_revoke_time: float = 0.5
    grip_guard: bool = True
    grip_margin: float = 0.85
    slip_veto: bool = False
    edge_guard: bool = True
    pad_side: float = 0.0188
    edge_guard_gain: float = 10.0
    edge_guard_speed: float = 0.015
    edge_guard_holds_tilt: bool = False
    p_max: float = 15000.0
    reflex_ratio: float = 0.85
    reflex_speed: float = 0.015
    contact_loss_timeout: float = 0.2
    press_timeout: float = 15.0
    rub_timeout: float = 10.0
    up_timeout: float = 10.0
    press_gains: PIDGains = field(default_factory=_press_gains)
    tilt_gains: PIDGains = field(default_factory=_tilt_gains)

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool | str):
                continue
            if isinstance(value, float | int) and not (math.isfinite(value) and value > 0):
                raise ConfigError(f"StageConfig.{f.name} must be finite and > 0, got {value}")
        if self.effective_rubbing not in EFFECTIVE_RUBBING:
            raise ConfigError(
                f"StageConfig.effective_rubbing must be one of {EFFECTIVE_RUBBING}, "
                f"got {self.effective_rubbing!r}"
            )
        if not self.p_des_0 < self.p_des_limit < self.p_max:
            raise ConfigError(
                f"need p_des_0 < p_des_limit < p_max, got {self.p_des_0}, {self.p_des_limit}, "
                f"{self.p_max} counts"
            )
        if not self.reflex_ratio <= 1.0:
            raise ConfigError(
                f"reflex_ratio must be in (0, 1] (1 turns the reflex off), got {self.reflex_ratio}"
            )
        if not self.grip_margin <= 1.0:
            raise ConfigError(
                f"grip_margin must be in (0, 1] (a fraction of mu_slip), got {self.grip_margin}"
            )
        if not self.k_up <= 1.0:
            raise ConfigError(f"k_up must be in (0, 1] (3P_des <= 1P_des), got {self.k_up}")
        if not self.shape_p_des_min < self.p_des_limit:
            raise ConfigError("shape_p_des_min must be below p_des_limit")
        if not isinstance(self.max_rub_trials, int):
            raise ConfigError(f"max_rub_trials must be an int, got {self.max_rub_trials!r}")


class Stage(str, Enum):
    """Stages of sec. III-C, plus the two terminal ones."""

    PRESS = "press"
    RUB = "rub"
    RETURN = "return"  # lift off and go back to the rub's start before pressing again
    UP = "up"
    SHAPE = "shape"
    DONE = "done"
    FAULT = "fault"


HALTED = (Stage.DONE, Stage.FAULT)


class EventKind(str, Enum):
    """What an event records."""

    START = "start"
    TRANSITION = "transition"
    RAISE = "raise"
    EFFECTIVE = "effective"


@dataclass(frozen=True, slots=True)
class StageEvent:
    """One logged event: time, stages, reason, and the values that caused it."""

    t: float
    kind: EventKind
    from_stage: Stage
    to_stage: Stage
    reason: str
    values: Mapping[str, float] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class StageOutput:
    """One cycle of the stage machine: the servo's references and a log row.

    Attributes:
        t: Time [s]. stage: stage after this cycle. refs: references for the QP servo.
        p_des: P_s reference [counts]. v_t: stage tangential velocity [m/s].
        alpha, delta_alpha: rotation about x_F since the trial / stage started [rad].
        slide: pad-centre distance since the stage started [m]. trial: rub trial number.
        p_des_0, p_des_1, p_des_3: adaptive forces [counts] (NaN until known).
        mu_filtered: EMA of |mu| in Up (NaN elsewhere). events: emitted this cycle.
        fault: fault reason, or None. stop: the servo must stop (Done or Fault).
    """

    t: float
    stage: Stage
    refs: TaskReferences
    p_des: float
    v_t: float
    alpha: float
    delta_alpha: float
    slide: float
    trial: int
    p_des_0: float
    p_des_1: float
    p_des_3: float
    mu_filtered: float
    events: tuple[StageEvent, ...]
    fault: str | None
    stop: bool

    def row(self) -> dict[str, float | int | str | bool | None]:
        """A flat per-cycle log row (the events go to the event log instead)."""
        return {
            "t": self.t,
            "stage": self.stage.value,
            "v_t": self.refs.v_t,
            "v_v": self.refs.v_v,
            "omega_x": self.refs.omega_x,
            "p_des": self.p_des,
            "alpha": self.alpha,
            "delta_alpha": self.delta_alpha,
            "slide": self.slide,
            "trial": self.trial,
            "p_des_0": self.p_des_0,
            "p_des_1": self.p_des_1,
            "p_des_3": self.p_des_3,
            "mu_filtered": self.mu_filtered,
            "fault": self.fault,
            "stop": self.stop,
        }


class ShapeController(Protocol):
    """Stage-4 hook (eq. 8-9): returns (increment of P_des [counts], 4V_t [m/s]) per cycle.

    ``shape`` is whatever the vision pipeline produced this cycle (None without a new image).
    An optional ``reset()`` is called on entering Shape Control.
    """

    def update(self, t: float, shape: Any | None) -> tuple[float, float]: ...
