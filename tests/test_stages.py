"""The stage machine driven by a scripted, causal plant (no simulator): every transition and fault.

The plant, which sees only the machine's past outputs:
- P_s follows the commanded P_des one cycle late (after first contact at ``contact_at``);
- the pad centre advances by V_t dt along y; the finger rotates by omega_x dt (the servo tracks);
- the page tilts (beta, at BETA_RATE) only while P_s >= x_crit and the finger rubs; the tilt
  loads the left half, P_dif = C_TILT (beta - alpha) + bias, so the real tilt PID turns the
  finger and that rotation is what the machine reads as delta_alpha (sec. III-D);
- mu is 0 for the first SKIN_TAKEUP of each tangential motion (the skin takes up the motion),
  ramps to MU_SLIDE, falls with the page tilt and reaches 0 when the page separates
  (beta = BETA_SEP); after separation it follows a scripted profile of the distance slid.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from qpflip.control.pid import PIDGains
from qpflip.control.stages import EventKind, FingerPose, Stage, StageConfig, StageMachine, StageOutput
from qpflip.control.tactile import TactileFeatures
from qpflip.errors import ConfigError, NonFiniteInputError, SensorError
from qpflip.servo.tasks import STOP

DT = 0.002
THRESHOLD = 200.0
MM = 1e-3
BETA_RATE = 1.0  # rad/s of page tilt while the page deforms
BETA_SEP = math.radians(5.0)
C_TILT = 1000.0 / math.radians(1.0)  # P_dif counts per rad of finger-page misalignment
MU_SLIDE = 0.3
SKIN_TAKEUP, MU_RAMP = 0.3 * MM, 0.2 * MM
# mu after separation vs distance slid since separation [m]: flat 0 for 1 mm (the page rides
# on the finger), a rise, a local minimum of 0.15 at 4 mm, then a rise.
DIP = ([0.0, 1 * MM, 2 * MM, 4 * MM, 6 * MM, 1.0], [0.0, 0.0, 0.4, 0.15, 0.5, 0.5])
TO_ZERO = ([0.0, 1 * MM, 2 * MM, 3 * MM, 1.0], [0.0, 0.0, 0.4, 0.0, 0.0])
FLAT = ([0.0, 1 * MM, 2 * MM, 1.0], [0.0, 0.0, 0.3, 0.3])

# Tilt loop rate kp * C_TILT = 57 /s, so the finger follows the page with a lag of ~17 ms.
TILT = PIDGains(kp=1e-3, out_min=-2.0, out_max=2.0, reverse=True)
CFG = StageConfig(
    p_des_0=1000.0,
    dp=150.0,
    dp_fraction=1.0,  # the paper's constant dP
    ineffective_interval=0.1,
    slide_threshold=1.45 * MM,
    v_t_rub=0.005,
    v_t_up=0.005,
    press_settle_time=0.1,
    shape_duration=0.2,
    press_timeout=2.0,
    rub_timeout=2.0,
    up_timeout=3.0,
    tilt_gains=TILT,
    # The scripted plant's mu after separation is a script, not a friction law (DIP reaches 0.5
    # against MU_SLIDE = 0.3 sliding), so the grip guard is off here and tested on its own below;
    # so is the slip veto (the script keeps mu at the sliding level while the page first tilts).
    grip_guard=False,
    slip_veto=False,
    edge_guard=False,  # the scripted pose has z_F up and no height: tested on its own below
    return_to_start=False,  # the paper's literal restart (Return has its own test below)
    up_zero_arm_time=1.0,  # these profiles hold mu = 0 for 0.2 s after separation, then rise
    # a press loop that stays unsaturated on this scripted plant (the default is tuned for the sim)
    press_gains=PIDGains(kp=2e-6, ki=2e-6, out_min=-0.005, out_max=0.005, d_tau=0.02),
)


def rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


Tamper = Callable[[float, "Rig", TactileFeatures], TactileFeatures]


@dataclass
class Rig:
    """Scripted plant; ``tamper`` may rewrite the features (faults), seeing only the past."""

    x_crit: float = 2170.0
    contact_at: float = 0.0
    profile: tuple = DIP
    noise: float = 0.0
    bias: float = 0.0
    tamper: Tamper | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        self.p_s = self.y = self.alpha = self.beta = self.moved = 0.0
        self.y_sep: float | None = None
        self.last: StageOutput | None = None
        self.ys: list[float] = []  # finger position seen by each cycle
        self.rng = np.random.default_rng(self.seed)

    def features(self, t: float) -> TactileFeatures:
        self.ys.append(self.y)
        p = self.p_s if t >= self.contact_at else 0.0
        if self.y_sep is None:
            grip = min(1.0, max(0.0, (self.moved - SKIN_TAKEUP) / MU_RAMP))
            mu = MU_SLIDE * grip * max(0.0, 1.0 - self.beta / BETA_SEP)
        else:
            s = self.y - self.y_sep
            mu = float(np.interp(s, *self.profile))
            if s > 1 * MM:
                mu += self.noise * float(self.rng.standard_normal())
        p_dif = C_TILT * (self.beta - self.alpha) + self.bias if p > 0 else 0.0
        f = TactileFeatures.from_sums(t, (p + p_dif) / 2, (p - p_dif) / 2, mu * p, THRESHOLD)
        return self.tamper(t, self, f) if self.tamper else f

    def pose(self) -> FingerPose:
        return FingerPose(np.array([0.0, self.y, 0.0]), rx(self.alpha))

    def advance(self, out: StageOutput) -> None:
        self.last = out
        if out.stop:
            return
        v_t = out.refs.v_t
        self.alpha += out.refs.omega_x * DT
        self.y += v_t * DT
        self.moved = self.moved + v_t * DT if v_t > 0 else 0.0
        if self.y_sep is None and self.p_s >= self.x_crit and v_t > 0:
            self.beta += BETA_RATE * DT
            if self.beta >= BETA_SEP:
                self.y_sep = self.y
        self.p_s = out.p_des


def run(
    rig: Rig, machine: StageMachine | None = None, t_end: float = 20.0, shape: object | None = None
) -> tuple[StageMachine, list[StageOutput]]:
    m = machine or StageMachine(CFG)
    outs = []
    for k in range(round(t_end / DT)):
        t = k * DT
        out = m.update(t, rig.features(t), rig.pose(), shape)
        rig.advance(out)
        outs.append(out)
        if out.stop:
            break
    return m, outs


def transitions(m: StageMachine) -> list[tuple[Stage, Stage]]:
    return [(e.from_stage, e.to_stage) for e in m.events if e.kind is EventKind.TRANSITION]


def rub_raises_per_trial(cfg: StageConfig) -> int:
    """Intervals that end before the sliding counter trips (boundaries avoided by the config)."""
    slide_time = cfg.slide_threshold / cfg.v_t_rub
    return sum(1 for j in range(1, 1000) if j * cfg.ineffective_interval < slide_time)


# -- the nominal episode and the adaptive press force ---------------------------------------


@settings(max_examples=15, deadline=None)
@given(st.floats(600.0, 3400.0))
@example(2170.0).via("Table I, low stiffness")
@example(1000.0 + 7 * 150.0).via("X exactly on the grid")
@example(1000.0).via("0P_des already effective")
def test_adaptive_run_finds_smallest_grid_force_and_restarts_as_counter_implies(x: float) -> None:
    m, outs = run(Rig(x_crit=x))
    cfg = m.config
    n = max(0, math.ceil((x - cfg.p_des_0) / cfg.dp))  # raises needed
    r = rub_raises_per_trial(cfg)
    assert r == 2
    trials = max(1, math.ceil(n / r))
    assert outs[-1].stage is Stage.DONE and outs[-1].fault is None
    assert outs[-1].p_des_1 == cfg.p_des_0 + n * cfg.dp
    assert outs[-1].p_des_3 == cfg.k_up * outs[-1].p_des_1
    assert outs[-1].trial == trials
    expected = (
        [(Stage.PRESS, Stage.RUB)]
        + [(Stage.RUB, Stage.PRESS), (Stage.PRESS, Stage.RUB)] * (trials - 1)
        + [(Stage.RUB, Stage.UP), (Stage.UP, Stage.SHAPE), (Stage.SHAPE, Stage.DONE)]
    )
    assert transitions(m) == expected
    assert sum(e.kind is EventKind.RAISE for e in m.events) == n
    assert sum(e.kind is EventKind.EFFECTIVE for e in m.events) == 1
    restarts = [e for e in m.events if e.to_stage is Stage.PRESS and e.kind is EventKind.TRANSITION]
    assert [e.values["p_des"] for e in restarts] == [cfg.p_des_0 + r * i * cfg.dp for i in range(1, trials)]
    assert all(e.values["slide"] >= cfg.slide_threshold for e in restarts)


def test_stage_references_follow_the_paper() -> None:
    m, outs = run(Rig(x_crit=1400.0, contact_at=0.05))
    by_stage = {s: [o for o in outs if o.stage is s and not o.events] for s in Stage}
    assert all(o.refs.v_t == 0.0 for o in by_stage[Stage.PRESS])
    assert all(o.refs.v_t == CFG.v_t_rub for o in by_stage[Stage.RUB])
    assert all(o.refs.v_t == CFG.v_t_up for o in by_stage[Stage.UP])
    assert all(o.refs.v_t == 0.0 and o.p_des == outs[-1].p_des_3 for o in by_stage[Stage.SHAPE])
    approach = [o for o in outs if o.t < 0.05]
    assert approach and all(
        o.refs.v_v == CFG.v_approach and o.stage is Stage.PRESS for o in approach
    )  # no contact yet: approach, no fault
    first_up = next(o for o in outs if o.stage is Stage.UP)
    assert first_up.p_des == 0.5 * first_up.p_des_1
    row = outs[-1].row()
    assert row["stage"] == "done" and row["p_des_1"] == outs[-1].p_des_1 and row["stop"]
    rub_end = next(e for e in m.events if e.to_stage is Stage.UP)
    assert abs(rub_end.values["mu"]) <= CFG.mu_zero_eps
    assert abs(rub_end.values["delta_alpha"]) > CFG.delta_alpha_c


def test_tilt_loop_turns_the_finger_with_the_page() -> None:
    rig = Rig(x_crit=2170.0)
    m, outs = run(rig)
    assert rig.beta >= BETA_SEP  # the page separated
    assert abs(rig.alpha - rig.beta) < math.radians(0.05)  # finger perpendicular again (eq. 3)
    effective = next(e for e in m.events if e.kind is EventKind.EFFECTIVE)
    assert effective.values["delta_alpha"] > CFG.delta_alpha_c  # page tilt +: finger turns +


def test_alpha_from_trial_start_delta_alpha_from_stage_start() -> None:
    tilt = math.radians(0.5)  # a constant imbalance the tilt loop removes by turning the finger
    m, outs = run(Rig(x_crit=1500.0, bias=C_TILT * tilt))
    k = next(
        i
        for i, o in enumerate(outs)
        if any(e.to_stage is Stage.PRESS for e in o.events if e.kind is EventKind.TRANSITION)
    )
    trial_1, after = outs[:k], outs[k:]  # outs[k]: the restart, reported against trial 2
    assert trial_1[-1].alpha == pytest.approx(tilt, abs=1e-4)
    assert all(abs(o.delta_alpha) < 1e-4 for o in trial_1 if o.stage is Stage.RUB)
    press_2 = [o for o in after if o.stage is Stage.PRESS]
    assert press_2 and all(abs(o.alpha) < 1e-4 for o in press_2)


def test_up_ends_on_local_minimum_of_noisy_mu() -> None:
    rig = Rig(x_crit=1000.0, profile=DIP, noise=0.02, seed=3)
    m, outs = run(rig)
    up_end = next(e for e in m.events if e.from_stage is Stage.UP)
    assert up_end.reason == "mu local minimum"
    # When the finger passed the profile's true minimum (4 mm after separation):
    t_min = next(o.t for o, y in zip(outs, rig.ys) if y - rig.y_sep >= 4 * MM)
    slope_up = (0.5 - 0.15) / (2 * MM) * CFG.v_t_up  # rise rate of mu after the minimum [1/s]
    bound = 3 * CFG.up_mu_tau + CFG.up_min_margin / slope_up + CFG.up_min_window
    assert 0.0 < up_end.t - t_min < bound
    assert 0.15 - 0.02 < up_end.values["mu_min"] < 0.15 + 0.05


def test_up_ends_when_mu_returns_to_zero() -> None:
    m, _ = run(Rig(x_crit=1000.0, profile=TO_ZERO))
    up_end = next(e for e in m.events if e.from_stage is Stage.UP)
    assert up_end.reason == "mu reached 0" and up_end.to_stage is Stage.SHAPE


def test_up_ends_when_mu_stays_at_zero_after_the_pressure_drop() -> None:
    # The simulated page is already off the block when Rub ends on mu = 0: mu stays in the zero
    # band, so "mu reaches 0" counts once up_zero_arm_time has passed (then mu_zero_hold).
    cfg = replace(CFG, up_zero_arm_time=0.1)
    m, _ = run(Rig(x_crit=1000.0, profile=DIP), StageMachine(cfg))
    up_start = next(e for e in m.events if e.to_stage is Stage.UP)
    up_end = next(e for e in m.events if e.from_stage is Stage.UP)
    assert up_end.reason == "mu reached 0"
    assert cfg.up_zero_arm_time <= up_end.t - up_start.t <= cfg.up_zero_arm_time + cfg.mu_zero_hold + 0.02


def test_tilt_and_press_signs() -> None:
    m = StageMachine(CFG)
    pose = FingerPose(np.zeros(3), np.eye(3))
    light = TactileFeatures.from_sums(0.0, 400.0, 200.0, 0.0, THRESHOLD)  # P_dif > 0, light
    out = m.update(0.0, light, pose)
    assert out.refs.omega_x > 0 and out.refs.v_v > 0
    heavy = TactileFeatures.from_sums(0.002, 500.0, 1500.0, 0.0, THRESHOLD)  # P_dif < 0, heavy
    out = m.update(0.002, heavy, pose)
    assert out.refs.omega_x < 0 and out.refs.v_v < 0
    none = TactileFeatures.from_sums(0.004, 10.0, 0.0, 0.0, THRESHOLD)
    assert m.update(0.004, none, pose).refs.omega_x == 0.0


def test_without_contact_the_finger_approaches_and_the_loops_restart() -> None:
    m, pose, g = StageMachine(CFG), FingerPose(np.zeros(3), np.eye(3)), CFG.press_gains
    light = lambda t: TactileFeatures.from_sums(t, 250.0, 250.0, 0.0, THRESHOLD)  # noqa: E731
    for k in range(50):  # 0.1 s pressing too lightly: the integral builds up
        out = m.update(k * DT, light(k * DT), pose)
    assert out.refs.v_v > g.kp * 500.0 + g.ki * 500.0 * DT
    lost = m.update(50 * DT, TactileFeatures.from_sums(50 * DT, 0.0, 0.0, 0.0, THRESHOLD), pose)
    assert (lost.refs.v_v, lost.refs.omega_x, lost.stage) == (CFG.v_approach, 0.0, Stage.PRESS)
    back = m.update(51 * DT, light(51 * DT), pose)
    assert back.refs.v_v == pytest.approx(g.kp * 500.0 + g.ki * 500.0 * DT)  # fresh integral


# -- shape control hook ---------------------------------------------------------------------


class FakeShape:
    def __init__(self) -> None:
        self.calls, self.resets = 0, 0

    def reset(self) -> None:
        self.resets += 1

    def update(self, t: float, shape: object | None) -> tuple[float, float]:
        assert shape == "frame"
        self.calls += 1
        return 5.0, 0.002


def test_shape_hook_drives_p_des_and_v_t_then_done() -> None:
    hook = FakeShape()
    m, outs = run(Rig(x_crit=1000.0), StageMachine(CFG, hook), shape="frame")
    shape_rows = [o for o in outs if o.stage is Stage.SHAPE and not o.events]
    assert hook.resets == 1 and hook.calls == len(shape_rows) + 1  # +1: the cycle that ends it
    assert shape_rows[-1].p_des == pytest.approx(outs[-1].p_des_3 + 5.0 * len(shape_rows))
    assert all(o.refs.v_t == 0.002 for o in shape_rows)
    done = m.events[-1]
    assert done.to_stage is Stage.DONE and done.t - shape_rows[0].t >= CFG.shape_duration - DT


def record(p_s: list[float]) -> Tamper:
    """A tamper that changes nothing and keeps every cycle's P_s."""

    def tamper(t: float, rig: Rig, f: TactileFeatures) -> TactileFeatures:
        p_s.append(f.p_s)
        return f

    return tamper


def test_shape_p_des_never_leads_the_measured_force_by_more_than_the_lead() -> None:
    class Greedy:  # asks for ever more force, as the Theta loop does at a page's buckling plateau
        def update(self, t: float, shape: object | None) -> tuple[float, float]:
            return 400.0, 0.0

    cfg = replace(CFG, shape_duration=1.0, shape_p_lead=250.0)
    p_s: list[float] = []
    m, outs = run(Rig(x_crit=1000.0, tamper=record(p_s)), StageMachine(cfg, Greedy()))
    rows = [(o, ps) for o, ps in zip(outs, p_s) if o.stage is Stage.SHAPE and not o.events]
    assert rows and m.events[-1].to_stage is Stage.DONE
    assert all(o.p_des <= ps + cfg.shape_p_lead + 1e-9 for o, ps in rows)
    assert max(o.p_des - ps for o, ps in rows) > 0.5 * cfg.shape_p_lead  # the hook did push


def test_shape_starts_from_the_force_the_page_carries() -> None:
    p_s: list[float] = []
    m, outs = run(Rig(x_crit=1000.0, tamper=record(p_s)), StageMachine(CFG, FakeShape()), shape="frame")
    enter = next(i for i, o in enumerate(outs) if o.stage is Stage.SHAPE)
    p_3 = outs[enter].p_des_3
    ps_up = [ps for o, ps in zip(outs[:enter], p_s) if o.stage is Stage.UP]
    first = outs[enter].p_des
    assert first <= p_3 + 5.0  # never more than 3P_des (+ the hook's first increment)
    assert min(ps_up[-5:]) - 5.0 <= first <= max(ps_up[-5:]) + 5.0 + 1e-9


def test_shape_hook_returning_nan_is_an_error() -> None:
    class Bad:
        def update(self, t: float, shape: object | None) -> tuple[float, float]:
            return math.nan, 0.0

    with pytest.raises(NonFiniteInputError, match="shape controller"):
        run(Rig(x_crit=1000.0), StageMachine(CFG, Bad()))


# -- faults ---------------------------------------------------------------------------------


def lose_contact_in(stage: Stage, after: float) -> Tamper:
    """From the first cycle after ``after`` s in ``stage`` (seen in the last output), P_s = 0."""
    state: dict[str, float] = {}

    def tamper(t: float, rig: Rig, f: TactileFeatures) -> TactileFeatures:
        if rig.last is not None and rig.last.stage is stage:
            state.setdefault("t0", t)
        if "t0" in state and t - state["t0"] >= after:
            state.setdefault("lost", t)
            return TactileFeatures.from_sums(t, 0.0, 0.0, 0.0, THRESHOLD)
        return f

    tamper.state = state  # type: ignore[attr-defined]
    return tamper


def overload_in(stage: Stage) -> Tamper:
    def tamper(t: float, rig: Rig, f: TactileFeatures) -> TactileFeatures:
        if rig.last is not None and rig.last.stage is stage:
            return TactileFeatures.from_sums(t, 8000.0, 8000.0, 0.0, THRESHOLD)
        return f

    return tamper


def assert_stopped(m: StageMachine, outs: list[StageOutput], from_stage: Stage, reason: str) -> None:
    last = outs[-1]
    assert last.stage is Stage.FAULT and last.stop and last.refs == STOP
    assert reason in (last.fault or "")
    event = m.events[-1]
    assert (event.from_stage, event.to_stage) == (from_stage, Stage.FAULT)
    assert event.values and reason in event.reason
    pose = FingerPose(np.zeros(3), np.eye(3))
    again = m.update(last.t + 1.0, TactileFeatures.from_sums(0, 9e3, 0, 0, THRESHOLD), pose)
    assert again.stage is Stage.FAULT and again.stop and again.refs == STOP and not again.events


@pytest.mark.parametrize("stage", [Stage.PRESS, Stage.RUB, Stage.UP, Stage.SHAPE])
def test_contact_loss_faults_each_stage_after_the_timeout(stage: Stage) -> None:
    tamper = lose_contact_in(stage, after=0.01)
    m, outs = run(Rig(x_crit=1000.0, tamper=tamper), StageMachine(replace(CFG, shape_duration=1.0)))
    assert_stopped(m, outs, stage, "contact lost")
    lost = tamper.state["lost"]  # first cycle without contact; the last contact is one earlier
    assert outs[-1].t == pytest.approx(lost - DT + CFG.contact_loss_timeout, abs=1.01 * DT)


@pytest.mark.parametrize("stage", [Stage.PRESS, Stage.RUB, Stage.UP, Stage.SHAPE])
def test_overload_faults_each_stage_at_once(stage: Stage) -> None:
    m, outs = run(Rig(x_crit=1000.0, tamper=overload_in(stage)))
    assert_stopped(m, outs, stage, "p_max")
    assert m.events[-1].values["p_s"] == 16000.0


def test_press_times_out_when_the_page_is_never_reached() -> None:
    m, outs = run(Rig(contact_at=math.inf))
    assert_stopped(m, outs, Stage.PRESS, "press stage timeout")
    assert outs[-1].t == pytest.approx(CFG.press_timeout, abs=1.01 * DT)


def test_rub_times_out_when_mu_never_reaches_zero() -> None:
    never_separates = replace(CFG, rub_timeout=0.5)
    rig = Rig(
        x_crit=1000.0,
        tamper=lambda t, r, f: TactileFeatures.from_sums(t, f.p_l, f.p_r, MU_SLIDE * f.p_s, THRESHOLD),
    )
    m, outs = run(rig, StageMachine(never_separates))
    assert_stopped(m, outs, Stage.RUB, "rub stage timeout")
    assert m.adaptive.effective


def test_up_times_out_without_minimum_or_zero() -> None:
    m, outs = run(Rig(x_crit=1000.0, profile=FLAT), StageMachine(replace(CFG, up_timeout=1.0)))
    assert_stopped(m, outs, Stage.UP, "up stage timeout")


def test_too_many_rub_trials_fault() -> None:
    m, outs = run(Rig(x_crit=math.inf), StageMachine(replace(CFG, max_rub_trials=3)))
    assert_stopped(m, outs, Stage.RUB, "too many rub trials")
    assert outs[-1].trial == 3
    assert transitions(m).count((Stage.RUB, Stage.PRESS)) == 2
    assert outs[-1].p_des == CFG.p_des_0 + 3 * rub_raises_per_trial(CFG) * CFG.dp


def test_adaptive_force_limit_fault() -> None:
    m, outs = run(Rig(x_crit=math.inf), StageMachine(replace(CFG, p_des_limit=1400.0)))
    assert_stopped(m, outs, Stage.RUB, "p_des_limit")
    assert outs[-1].p_des == 1300.0 and outs[-1].trial == 2  # 1000 +150 +150 | next: 1450


# -- bad input ------------------------------------------------------------------------------


def test_time_going_backwards_and_non_finite_features_are_errors() -> None:
    m = StageMachine(CFG)
    pose = FingerPose(np.zeros(3), np.eye(3))
    f = TactileFeatures.from_sums(1.0, 300.0, 300.0, 0.0, THRESHOLD)
    m.update(1.0, f, pose)
    with pytest.raises(SensorError, match="backwards"):
        m.update(0.5, f, pose)
    with pytest.raises(NonFiniteInputError, match="P_s=nan"):
        m.update(1.1, TactileFeatures.from_sums(1.1, math.nan, 0.0, 0.0, THRESHOLD), pose)


def test_reset_starts_a_new_episode() -> None:
    m, _ = run(Rig(x_crit=1400.0))
    m.reset()
    assert m.stage is Stage.PRESS and m.events == [] and m.adaptive.trials == 0
    out = m.update(
        0.0, TactileFeatures.from_sums(0.0, 0.0, 0.0, 0.0, THRESHOLD), FingerPose(np.zeros(3), np.eye(3))
    )
    assert out.events[0].kind is EventKind.START and out.p_des == CFG.p_des_0


# -- Return: lift off and go back to the rub start before pressing again ---------------------


def test_restart_lifts_off_goes_back_and_presses_at_the_same_place() -> None:
    """A plant with height: contact only while the finger is down; rubbing never effective."""
    # the paper's rule: the slight turn below (~0.7 deg by the counter) must stay ineffective
    cfg = replace(
        CFG, return_to_start=True, slide_threshold=2 * MM, p_des_0=1000.0, dp=150.0, effective_rubbing="paper"
    )
    m = StageMachine(cfg)
    y = z = alpha = 0.0  # tangential position, height above the page, turn about x_F
    p_des = cfg.p_des_0
    press_starts, rub_starts, outs = [], [], []
    for k in range(round(12.0 / DT)):
        t = k * DT
        contact = z <= 0.0
        p = p_des if contact else 0.0  # the force follows its reference while touching
        p_dif = 5000.0 * alpha if contact else 0.0  # misalignment shows while touching
        f = TactileFeatures.from_sums(t, (p + p_dif) / 2, (p - p_dif) / 2, 0.9 * p, THRESHOLD)
        out = m.update(t, f, FingerPose(np.array([0.0, y, -z]), rx(alpha)))
        outs.append(out)
        for e in out.events:
            if e.kind is EventKind.TRANSITION and e.to_stage is Stage.PRESS:
                press_starts.append(y)
            if e.kind is EventKind.TRANSITION and e.to_stage is Stage.RUB:
                rub_starts.append((y, alpha))
        if out.stop or len(rub_starts) >= 3:
            break
        p_des = out.p_des
        y += out.refs.v_t * DT
        z = max(z - out.refs.v_v * DT, 0.0) if not (contact and out.refs.v_v > 0) else 0.0
        alpha += out.refs.omega_x * DT + (2e-5 if out.stage is Stage.RUB else 0.0)  # a slight turn
    kinds = transitions(m)
    assert (Stage.RUB, Stage.RETURN) in kinds and (Stage.RETURN, Stage.PRESS) in kinds
    assert (Stage.RUB, Stage.PRESS) not in kinds
    assert m.fault is None, m.fault  # leaving the page in Return is not a contact-loss fault
    returning = [o for o in outs if o.stage is Stage.RETURN]
    assert returning[0].refs.v_v < 0  # first it lifts off
    assert any(o.refs.v_t < 0 for o in returning)  # then goes back (the rub ran along +y_F)
    assert len(rub_starts) >= 2
    for y_start, _ in rub_starts[1:]:  # every later rub starts where the first did
        # (the return is judged along the turned y_F of a lifted finger: allow twice the tolerance)
        assert y_start == pytest.approx(rub_starts[0][0], abs=2 * cfg.return_tolerance)
    backs = [e for e in m.events if e.from_stage is Stage.RETURN and e.to_stage is Stage.PRESS]
    assert backs and all(abs(e.values["along"]) <= cfg.return_tolerance for e in backs)
    assert all(abs(e.values["angle"]) <= 10 * cfg.return_tolerance for e in backs)  # turned back


# -- robustness (issue #11): mu through zero, Up armed by the pressure drop, anti-windup -------


def _through_zero(sense: float) -> Tamper:
    """mu = 0.3 while rubbing, -0.3 once the page separated: it never is inside the zero band."""

    def tamper(t: float, rig: Rig, f: TactileFeatures) -> TactileFeatures:
        mu = 0.3 if rig.y_sep is None else -0.3
        return TactileFeatures.from_sums(t, f.p_l, f.p_r, sense * mu * f.p_s, THRESHOLD)

    return tamper


@pytest.mark.parametrize("sense", [1.0, -1.0], ids=["+y_F", "-y_F"])
def test_rub_ends_when_mu_jumps_through_the_zero_band(sense: float) -> None:
    m, outs = run(Rig(x_crit=1000.0, tamper=_through_zero(sense)))
    rub_end = next(
        e
        for e in m.events
        if e.from_stage is Stage.RUB and e.kind is EventKind.TRANSITION and e.to_stage is not Stage.PRESS
    )
    assert rub_end.to_stage is Stage.UP and rub_end.reason == "mu reached 0"
    assert sense * rub_end.values["mu"] < -CFG.mu_zero_eps  # it never was inside the band


def test_up_ignores_a_minimum_seen_before_the_pressure_drop() -> None:
    """While P_s is still above 3P_des (the page has not separated yet), Up does not end, even
    on the DIP profile's minimum; after the drop mu stays flat, so Up times out."""

    def tamper(t: float, rig: Rig, f: TactileFeatures) -> TactileFeatures:
        if (
            rig.last is not None
            and rig.last.stage is Stage.UP
            and rig.y_sep is not None
            and rig.y - rig.y_sep < 8 * MM
        ):
            p = 2 * rig.last.p_des  # still pressing at 1P_des: the drop has not taken effect
            return TactileFeatures.from_sums(t, p / 2, p / 2, f.mu * p, THRESHOLD)
        return f

    cfg = replace(CFG, up_timeout=3.0)
    m, outs = run(Rig(x_crit=1000.0, profile=DIP, tamper=tamper), StageMachine(cfg))
    assert_stopped(m, outs, Stage.UP, "up stage timeout")
    untampered, _ = run(Rig(x_crit=1000.0, profile=DIP))
    assert any(e.reason == "mu local minimum" for e in untampered.events)


def test_shape_p_des_cannot_run_away_from_the_force_the_page_carries_without_a_hook() -> None:
    def tamper(t: float, rig: Rig, f: TactileFeatures) -> TactileFeatures:
        if rig.last is not None and rig.last.stage is Stage.SHAPE:
            return TactileFeatures.from_sums(t, 200.0, 200.0, 0.0, THRESHOLD)  # carries 400
        return f

    cfg = replace(CFG, shape_duration=0.5)
    m, outs = run(Rig(x_crit=1000.0, profile=TO_ZERO, tamper=tamper), StageMachine(cfg))
    shape = [o for o in outs if o.stage is Stage.SHAPE]
    assert shape and outs[-1].stage is Stage.DONE
    assert all(o.p_des <= 400.0 + cfg.shape_p_lead + 1e-9 for o in shape[1:])


def test_infeasible_book_ends_early_with_the_limit_fault_under_the_default_rule() -> None:
    cfg = replace(CFG, p_des_limit=2000.0, max_rub_trials=60)
    assert cfg.effective_rubbing == "turning"
    m, outs = run(Rig(x_crit=5000.0), StageMachine(cfg))  # needs more than the limit
    assert_stopped(m, outs, Stage.RUB, "would exceed p_des_limit=2000.0")
    assert outs[-1].trial < cfg.max_rub_trials and outs[-1].t < 20.0


def test_rub_ends_when_the_press_force_collapses_at_separation() -> None:
    """mu jumps from the rub's grip to the held page's value without ever reading 0, but P_s
    collapses (the block reaction is gone): once rubbing is effective, P_s <= ratio x P_des
    held for mu_zero_hold ends Rub into Up with 1P_des := P_des."""

    def tamper(t: float, rig: Rig, f: TactileFeatures) -> TactileFeatures:
        if rig.y_sep is not None and rig.last is not None and rig.last.stage is Stage.RUB:
            p = 0.3 * rig.last.p_des  # the held page carries a fraction of P_des
            return TactileFeatures.from_sums(t, p / 2, p / 2, 0.5 * p, THRESHOLD)  # mu = 0.5
        return f

    m, outs = run(Rig(x_crit=1000.0, tamper=tamper))
    rub_end = next(e for e in m.events if e.from_stage is Stage.RUB and e.to_stage is Stage.UP)
    assert rub_end.reason == "press force collapsed (page separated)"
    assert rub_end.values["mu"] > 0.4  # mu never reached 0
    assert m.adaptive.p_des_1 == rub_end.values["p_des"]


def test_no_collapse_transition_before_rubbing_is_effective() -> None:
    """A low P_s while the pad still slides (not effective) is no separation: Rub goes on."""

    def tamper(t: float, rig: Rig, f: TactileFeatures) -> TactileFeatures:
        if rig.last is not None and rig.last.stage is Stage.RUB and rig.y_sep is None and rig.beta == 0.0:
            p = 0.3 * rig.last.p_des
            return TactileFeatures.from_sums(t, p / 2, p / 2, f.mu * p, THRESHOLD)
        return f

    m, _ = run(Rig(x_crit=1500.0, tamper=tamper), t_end=3.0)
    assert not any(e.reason.startswith("press force collapsed") for e in m.events)


# -- the grip guard (docs/control_logic.md sec. 8, round 4) ---------------------------------


def slip_at(mu_held: float) -> Tamper:
    """In Shape Control the held page pulls with |mu| = mu_held (T_s = mu_held P_s)."""

    def tamper(t: float, rig: Rig, f: TactileFeatures) -> TactileFeatures:
        if rig.last is None or rig.last.stage is not Stage.SHAPE or not f.contact:
            return f
        return TactileFeatures.from_sums(t, f.p_l, f.p_r, mu_held * f.p_s, THRESHOLD)

    return tamper


def test_grip_guard_measures_the_slip_friction_of_ineffective_rubbing() -> None:
    m, outs = run(Rig(x_crit=1600.0, profile=TO_ZERO), StageMachine(replace(CFG, grip_guard=True)))
    assert outs[-1].stage is Stage.DONE and outs[-1].trial >= 2  # some rubbing slid first
    assert 0.97 * MU_SLIDE <= m.mu_slip <= MU_SLIDE  # the low-passed sliding mu (tau 50 ms)


@pytest.mark.parametrize("mu_held", [0.1, 0.29])
def test_grip_guard_presses_harder_only_when_the_page_pulls_near_the_slip_limit(mu_held: float) -> None:
    cfg = replace(CFG, grip_guard=True, grip_margin=0.8, shape_duration=0.5)
    p_s: list[float] = []

    def both(t: float, rig: Rig, f: TactileFeatures) -> TactileFeatures:
        return record(p_s)(t, rig, slip_at(mu_held)(t, rig, f))

    m, outs = run(Rig(x_crit=1600.0, profile=TO_ZERO, tamper=both), StageMachine(cfg))
    assert outs[-1].stage is Stage.DONE
    held = [(o, ps) for o, ps in zip(outs, p_s) if o.stage is Stage.SHAPE and not o.events][1:]
    p_1 = outs[-1].p_des_1
    floor = [min(mu_held * ps / (cfg.grip_margin * m.mu_slip), p_1) for _, ps in held]
    assert all(o.p_des >= fl - 1e-9 and o.p_des <= p_1 + 1e-9 for (o, _), fl in zip(held, floor))
    if mu_held < cfg.grip_margin * m.mu_slip:  # inside the margin: P_des as without the guard
        assert all(o.p_des == held[0][0].p_des for o, _ in held)
    else:  # at the edge of the cone: P_des rises above 3P_des, up to 1P_des and no further
        assert max(o.p_des for o, _ in held) == pytest.approx(p_1)


def test_grip_guard_is_inactive_before_any_slip_and_when_off() -> None:
    on = StageMachine(replace(CFG, grip_guard=True))
    assert math.isnan(on.mu_slip)
    m_off, outs_off = run(Rig(x_crit=1600.0, profile=TO_ZERO, tamper=slip_at(0.29)), StageMachine(CFG))
    shape = [o for o in outs_off if o.stage is Stage.SHAPE and not o.events]
    assert shape and all(o.p_des == outs_off[-1].p_des_3 for o in shape)


def test_grip_margin_is_a_fraction() -> None:
    with pytest.raises(ConfigError, match="grip_margin"):
        StageConfig(grip_margin=1.5)


# -- the over-force reflex (docs/control_logic.md sec. 8, round 4) --------------------------


def force_in(stage: Stage, p_s: float) -> Tamper:
    """After a cycle of ``stage`` the pad reads P_s = p_s (balanced, no shear); the times it
    did are kept in ``tamper.times``."""

    def tamper(t: float, rig: Rig, f: TactileFeatures) -> TactileFeatures:
        if rig.last is not None and rig.last.stage is stage:
            tamper.times.add(t)  # type: ignore[attr-defined]
            return TactileFeatures.from_sums(t, p_s / 2, p_s / 2, 0.0, THRESHOLD)
        return f

    tamper.times = set()  # type: ignore[attr-defined]
    return tamper


@pytest.mark.parametrize("stage", [Stage.PRESS, Stage.RUB, Stage.UP, Stage.SHAPE])
@pytest.mark.parametrize("ratio", [0.5, 0.85])
def test_over_force_reflex_backs_off_at_its_speed_above_its_threshold(stage: Stage, ratio: float) -> None:
    cfg = replace(CFG, reflex_ratio=ratio, shape_duration=0.5)
    above = ratio * cfg.p_max + 10.0
    for p_s, reflex in ((above, True), (above - 20.0, False)):
        tamper = force_in(stage, p_s)
        m, outs = run(Rig(x_crit=1000.0, tamper=tamper), StageMachine(cfg), t_end=3.0)
        rows = [o for o in outs if o.t in tamper.times and not o.stop and o.stage is not Stage.RETURN]
        assert len(rows) >= 5
        if reflex:
            assert all(o.refs.v_v <= -cfg.reflex_speed for o in rows)
        else:  # just below the threshold the press PID alone decides, within its clamp
            clamp = -cfg.up_retreat_speed if stage is Stage.UP else cfg.press_gains.out_min
            assert all(o.refs.v_v >= clamp for o in rows)
            assert min(o.refs.v_v for o in rows) < 0.0  # and it does back off


def test_over_force_reflex_off_and_its_settings_checked() -> None:
    cfg = replace(CFG, reflex_ratio=1.0)
    tamper = force_in(Stage.RUB, 14990.0)
    m, outs = run(Rig(x_crit=1000.0, tamper=tamper), StageMachine(cfg), t_end=0.5)
    rows = [o for o in outs if o.t in tamper.times and o.stage is Stage.RUB]
    assert rows and min(o.refs.v_v for o in rows) >= cfg.press_gains.out_min
    with pytest.raises(ConfigError, match="reflex_ratio"):
        StageConfig(reflex_ratio=1.2)


def climbing_in(stage: Stage, start: float, rate: float) -> Tamper:
    """After a cycle of ``stage`` the pad reads P_s = start + rate * (cycles tampered so far)."""

    def tamper(t: float, rig: Rig, f: TactileFeatures) -> TactileFeatures:
        if rig.last is None or rig.last.stage is not stage:
            return f
        p_s = start + rate * len(tamper.times)  # type: ignore[attr-defined]
        tamper.times.add(t)  # type: ignore[attr-defined]
        return TactileFeatures.from_sums(t, p_s / 2, p_s / 2, 0.0, THRESHOLD)

    tamper.times = set()  # type: ignore[attr-defined]
    return tamper


@pytest.mark.parametrize("stage", [Stage.PRESS, Stage.RUB, Stage.UP, Stage.SHAPE])
@pytest.mark.parametrize("rate", [20.0, 0.0, -20.0])
def test_up_backs_off_at_up_retreat_speed_while_the_force_climbs(stage: Stage, rate: float) -> None:
    """Far above P_des (below the reflex): Up backs off at up_retreat_speed while P_s rises and at
    the press clamp once it holds or falls; the other stages always at the press clamp."""
    cfg = replace(CFG, reflex_ratio=1.0, shape_duration=0.5)
    tamper = climbing_in(stage, 9000.0, rate)
    m, outs = run(Rig(x_crit=1000.0, tamper=tamper), StageMachine(cfg), t_end=3.0)
    rows = [o for o in outs if o.t in tamper.times and not o.stop and o.stage is stage][1:]
    assert len(rows) >= 5
    fastest = min(o.refs.v_v for o in rows)
    if stage is Stage.UP and rate > 0.0:
        assert all(o.refs.v_v == pytest.approx(-cfg.up_retreat_speed) for o in rows)
    elif stage is Stage.SHAPE:  # P_des follows P_s within shape_p_lead: a smaller error
        assert cfg.press_gains.out_min <= fastest < 0.0
    else:
        assert fastest == pytest.approx(cfg.press_gains.out_min)


def test_slip_veto_keeps_a_sliding_pad_from_turning_rubbing_effective() -> None:
    """A finger that turns while the pad slides at the friction earlier trials measured (a drifting
    tilt loop, not the page deforming) is not effective rubbing under the veto; with the veto off
    the same drift is taken for the page deforming."""
    cfg = replace(CFG, slip_veto=True, p_des_limit=1800.0, max_rub_trials=60)

    def drift(t: float, rig: Rig, f: TactileFeatures) -> TactileFeatures:
        sliding = rig.moved >= SKIN_TAKEUP + MU_RAMP + 0.3 * MM  # the skin has let go
        if rig.last is not None and rig.last.stage is Stage.RUB and rig.last.trial >= 2 and sliding:
            rig.alpha -= 1.0 * DT  # a disturbance turns the finger in trials 2+ (sliding: beta = 0);
            # the tilt loop (57 /s) holds it ~1 deg off, past the 0.5 deg of the "turning" rule
        return f

    vetoed, outs = run(Rig(x_crit=5000.0, profile=TO_ZERO, tamper=drift), StageMachine(cfg))
    assert not any(e.kind is EventKind.EFFECTIVE for e in vetoed.events)
    assert "p_des_limit" in (outs[-1].fault or "")  # it went on raising P_des, as for a sliding pad
    assert vetoed.mu_slip == pytest.approx(MU_SLIDE, rel=0.05)
    free, _ = run(
        Rig(x_crit=5000.0, profile=TO_ZERO, tamper=drift), StageMachine(replace(cfg, slip_veto=False))
    )
    assert any(e.kind is EventKind.EFFECTIVE for e in free.events)  # the drift alone looks effective


def drift_from_trial_2(t: float, rig: Rig, f: TactileFeatures) -> TactileFeatures:
    """A disturbance turns the finger while the pad slides, in trials 2+ (see the veto's test)."""
    sliding = rig.moved >= SKIN_TAKEUP + MU_RAMP + 0.3 * MM
    if rig.last is not None and rig.last.stage is Stage.RUB and rig.last.trial >= 2 and sliding:
        rig.alpha -= 1.0 * DT
    return f


REVOKED = "the pad slid at its friction after effective rubbing"


def test_slip_revoke_restarts_a_trial_whose_effective_rubbing_is_a_slide() -> None:
    """The drift is taken for effective rubbing; the pad then goes on sliding at mu_slip, so
    after slip_revoke_time the declaration is revoked, P_des goes up by dP and the trial
    restarts -- each time, until p_des_limit. Without the check the slide goes on."""
    cfg = replace(CFG, p_des_limit=2400.0, max_rub_trials=60, slip_revoke_time=0.3)
    m, outs = run(Rig(x_crit=5000.0, profile=TO_ZERO, tamper=drift_from_trial_2), StageMachine(cfg))
    effective = [e.t for e in m.events if e.kind is EventKind.EFFECTIVE]
    revoked = [e for e in m.events if e.kind is EventKind.TRANSITION and e.reason == REVOKED]
    assert len(revoked) >= 2 and len(effective) == len(revoked)
    for t_eff, e in zip(effective, revoked, strict=True):
        assert e.t - t_eff >= cfg.slip_revoke_time - 1e-9  # only once it has held that long
        assert e.values["mu"] >= cfg.slip_revoke_ratio * e.values["mu_slip"]
    raises = [e for e in m.events if e.reason == "effective rubbing revoked: P_des += dP"]
    assert len(raises) == len(revoked)
    assert all(
        e.values["p_des"] == pytest.approx(r.values["p_des"]) for e, r in zip(raises, revoked, strict=True)
    )
    assert "p_des_limit" in (outs[-1].fault or "")  # the sliding pad ends as an infeasible book
    assert not any(e.to_stage is Stage.UP for e in m.events if e.kind is EventKind.TRANSITION)
    off, outs_off = run(
        Rig(x_crit=5000.0, profile=TO_ZERO, tamper=drift_from_trial_2),
        StageMachine(replace(cfg, slip_revoke=False)),
    )
    assert not any(e.reason == REVOKED for e in off.events)
    assert "rub stage timeout" in (outs_off[-1].fault or "") or outs_off[-1].stage is not Stage.DONE


def test_slip_revoke_leaves_a_dragged_page_alone() -> None:
    # The nominal scripted page: the pad grips, drags the page, mu falls as it turns: no revoke.
    m, outs = run(Rig(x_crit=1600.0, profile=TO_ZERO), StageMachine(CFG))
    assert outs[-1].stage is Stage.DONE and not any(e.reason == REVOKED for e in m.events)
    # ... while a loose enough check (0.2 mu_slip for 20 ms) revokes the same rubbing every time.
    loose = replace(CFG, slip_revoke_ratio=0.2, slip_revoke_time=0.02)
    m, outs = run(Rig(x_crit=1600.0, profile=TO_ZERO), StageMachine(loose))
    assert any(e.reason == REVOKED for e in m.events) and outs[-1].stage is not Stage.DONE


# -- the edge guard (docs/control_logic.md sec. 8, round 5) ----------------------------------


@dataclass
class EdgeRig(Rig):
    """The scripted plant; in Shape Control the finger stands still at a given height and tilt,
    its z_F pointing down into the book (rx(pi + psi)), whatever it is commanded, so a run with
    the guard and one without see the same features."""

    shape_z: float = 0.0
    psi: float = math.radians(60.0)

    def pose(self) -> FingerPose:
        if self.last is not None and self.last.stage is Stage.SHAPE:
            return FingerPose(np.array([0.0, self.y, self.shape_z]), rx(math.pi + self.psi))
        return super().pose()

    def advance(self, out: StageOutput) -> None:
        if out.stage is Stage.SHAPE:
            self.last = out
            return
        super().advance(out)


def shape_rows(shape_z: float, psi: float, **cfg: object) -> list[StageOutput]:
    conf = replace(CFG, shape_duration=0.3, **cfg)  # type: ignore[arg-type]
    m, outs = run(EdgeRig(x_crit=1000.0, profile=TO_ZERO, shape_z=shape_z, psi=psi), StageMachine(conf))
    assert any(o.stage is Stage.DONE for o in outs), "the scripted episode must reach Done"
    # From the second Shape cycle on: the first one still sees the Rig's pose of the Up stage.
    return [o for o in outs if o.stage is Stage.SHAPE and not o.stop][1:]


@pytest.mark.parametrize("psi_deg", [-75.0, -40.0, 40.0, 75.0])
@pytest.mark.parametrize("depth", [0.0005, 0.004])
def test_edge_guard_lifts_the_pad_straight_up_by_its_depth(psi_deg: float, depth: float) -> None:
    # The first contact is at z = 0 (the Rig's height before Shape); the lower edge is
    # (a/2)|sin psi| below the centre, so a centre at that minus depth puts the edge depth below.
    psi = math.radians(psi_deg)
    half = 0.5 * CFG.pad_side
    z = half * abs(math.sin(psi)) - depth
    on, off = shape_rows(z, psi, edge_guard=True), shape_rows(z, psi)
    assert len(on) == len(off) >= 10
    v_up = min(CFG.edge_guard_gain * depth, CFG.edge_guard_speed)
    y_f = np.array([-math.cos(psi), -math.sin(psi)])  # (y_W, z_W) of y_F and z_F, rx(pi + psi)
    z_f = np.array([math.sin(psi), -math.cos(psi)])
    for a, b in zip(on, off, strict=True):
        added = (a.refs.v_t - b.refs.v_t) * y_f + (a.refs.v_v - b.refs.v_v) * z_f
        assert added == pytest.approx([0.0, v_up], abs=1e-12)  # straight up, at v_up
        assert a.refs.omega_x == b.refs.omega_x  # the tilt loop is left alone


def test_edge_guard_is_idle_above_its_floor_and_outside_shape_control() -> None:
    psi = math.radians(-70.0)
    z = 0.5 * CFG.pad_side * abs(math.sin(psi)) + 0.0002  # the edge 0.2 mm above the floor
    on, off = shape_rows(z, psi, edge_guard=True), shape_rows(z, psi)
    assert [o.refs for o in on] == [o.refs for o in off]
    # In Rub the same Rig's pose has z = 0 and its edge below the floor when tilted: no guard.
    conf = replace(CFG, edge_guard=True)
    _, outs_on = run(EdgeRig(x_crit=1000.0, profile=TO_ZERO), StageMachine(conf))
    _, outs_off = run(EdgeRig(x_crit=1000.0, profile=TO_ZERO), StageMachine(CFG))
    before = [(o.t, o.refs) for o in outs_on if o.stage is not Stage.SHAPE]
    assert before == [(o.t, o.refs) for o in outs_off if o.stage is not Stage.SHAPE][: len(before)]
    assert any(o.stage is Stage.RUB and o.alpha != 0.0 for o in outs_on)  # the finger did tilt


def test_edge_guard_holds_only_a_turn_that_lowers_the_edge() -> None:
    psi = math.radians(-60.0)
    z = 0.5 * CFG.pad_side * abs(math.sin(psi)) - 0.002
    held = shape_rows(z, psi, edge_guard=True, edge_guard_holds_tilt=True)
    free = shape_rows(z, psi)
    # rx(pi + psi), psi < 0: y_F.z_W = -sin(psi) > 0, so the lower edge is at -y_F (s = -1) and
    # z_F.z_W = -cos(psi) < 0: a turn omega lowers it when omega * s * z_F.z_W < 0, i.e. omega < 0.
    turns = [(a.refs.omega_x, b.refs.omega_x) for a, b in zip(held, free, strict=True)]
    assert any(w < 0.0 for _, w in turns) or any(w > 0.0 for _, w in turns)
    for w_held, w_free in turns:
        assert w_held == (0.0 if w_free < 0.0 else w_free)
