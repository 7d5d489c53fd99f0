"""A planar closed loop around the page model, for tests and calibration (docs/page_model.md).

Not the controller (that is ``qpflip.control.stages`` + the QP servo): a kinematic pad whose in-plane
pose (y, z, theta) is integrated from the paper's three laws computed on synthetic taxel frames,
omega_x = k_tilt P_dif (eq. 3-4), V_v = k_press (P_des - P_s) (eq. 5), V_t from the stage
(eq. 6), with the paper's stages and adaptive press force (sec. III-C/D) reduced to what the
page model needs to be checked: Press, Rub (effective rubbing = finger rotated > 2 deg since the
rub started; P_des += dP per ineffective interval; restart after the sliding threshold), Up
(3P_des = k 1P_des, until |mu| has a local minimum or returns to 0) and a Hold.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from qpflip.sim.books import NOMINAL_PRESS_Y, Book
from qpflip.sim.pad import PadPose
from qpflip.sim.page import ContactState, PageConfig, PageModel
from qpflip.sim.taxels import TaxelConfig, TaxelModel


@dataclass(frozen=True, slots=True)
class LoopConfig:
    """Gains and stage parameters of the harness (forces in raw counts, SI otherwise)."""

    dt: float = 1.0 / 125.0
    k_press: float | None = None  # V_v per count of P_s error [m/s]; None: press_gain per cycle
    press_gain: float = 0.25  # loop gain per cycle used when k_press is None
    k_tilt: float = 4e-4  # omega_x per count of P_dif [rad/s]
    v_max: float = 0.005  # clamp on |V_v| [m/s] (as the press PID's output clamp)
    v_approach: float = 0.002
    v_rub: float = 0.005
    v_up: float = 0.005
    p_des_0: float = 1000.0
    dp: float = 150.0
    interval: float = 0.1
    slide_threshold: float = 0.01
    alpha_c: float = math.radians(2.0)
    k_up: float = 0.5
    mu_eps: float = 0.02
    mu_hold: float = 0.05
    up_tau: float = 0.05
    up_margin: float = 0.02
    press_tolerance: float = 100.0
    settle: float = 0.3
    contact_threshold: float = 200.0
    start_y: float = NOMINAL_PRESS_Y
    start_gap: float = 0.001
    max_trials: int = 40
    rub_timeout: float = 12.0
    up_timeout: float = 8.0
    hold_time: float = 1.0


@dataclass(frozen=True, slots=True)
class Sample:
    """One control cycle of the harness."""

    t: float
    stage: str
    pose: PadPose
    p_des: float
    p_s: float
    p_dif: float
    t_s: float
    mu: float
    contact: ContactState


@dataclass
class Episode:
    """What a harness run produced."""

    samples: list[Sample] = field(default_factory=list)
    events: list[tuple[float, str, float]] = field(default_factory=list)  # (t, kind, P_des)
    p_des_1: float = math.nan  # the press force at which rubbing turned effective
    trials: int = 0

    def first(self, kind: str) -> tuple[float, str, float] | None:
        """The first event of a kind ("effective", "mu_zero", "separated", "up_min", ...)."""
        return next((e for e in self.events if e[1] == kind), None)

    def series(self, name: str, stage: str | None = None) -> np.ndarray:
        """A per-sample field ("p_s", "mu", "theta", ...), optionally for one stage."""
        rows = [s for s in self.samples if stage is None or s.stage == stage]
        if name in ("y", "z", "theta"):
            return np.array([getattr(s.pose, name) for s in rows])
        if hasattr(Sample, name):
            return np.array([getattr(s, name) for s in rows])
        return np.array([getattr(s.contact, name) for s in rows])


class PlanarLoop:
    """Kinematic pad + taxel model + page model, stepped at ``LoopConfig.dt``."""

    def __init__(
        self,
        book: Book,
        config: LoopConfig | None = None,
        page_config: PageConfig | None = None,
        taxel_config: TaxelConfig | None = None,
        seed: int = 0,
    ) -> None:
        self.config = config or LoopConfig()
        self.page = PageModel(book, page_config)
        self.taxels = TaxelModel(self.page.config.pad, taxel_config, np.random.default_rng(seed))
        self.t = 0.0
        self.pose = self._start_pose()
        self.contact = self.page.step(self.pose, 0.0)
        frames = [self.taxels.read(0.01 * i, self.contact) for i in range(30)]
        self.offset = np.mean(frames, axis=0)  # tare with the pad off the page
        self.t = 0.3
        self.k_press = c.k_press if (c := self.config).k_press is not None else self._press_gain()

    def _press_gain(self) -> float:
        """V_v per count giving ``press_gain`` per cycle on this pad and page block."""
        k_r, k_s = (
            self.page.config.pad.stiffness,
            self.page.book.support_modulus * self.page.config.pad.side**2,
        )
        counts_per_m = self.taxels.config.counts_per_newton * k_r * k_s / (k_r + k_s)
        return self.config.press_gain / (counts_per_m * self.config.dt)

    def _start_pose(self) -> PadPose:
        c = self.config
        return PadPose(c.start_y, self.page.config.z_top + c.start_gap, 0.0)

    def features(self) -> tuple[float, float, float, float]:
        """(P_s, P_dif, T_s, mu) of the frame the sensor shows now (eq. 2)."""
        d = self.taxels.read(self.t, self.contact) - self.offset
        normal = np.maximum(d[:, 2], 0.0).reshape(4, 4)
        p_l, p_r = float(normal[:, :2].sum()), float(normal[:, 2:].sum())
        p_s, t_s = p_l + p_r, float(d[:, 1].sum())
        mu = t_s / p_s if p_s >= self.config.contact_threshold else math.nan
        return p_s, p_l - p_r, t_s, mu

    def cycle(self, stage: str, p_des: float, v_t: float) -> Sample:
        """Read, control, move the pad, advance the page: one servo period."""
        c = self.config
        p_s, p_dif, t_s, mu = self.features()
        if p_s >= c.contact_threshold:
            v_v = min(max(self.k_press * (p_des - p_s), -c.v_max), c.v_max)
            omega = c.k_tilt * p_dif
        else:
            v_v, omega = c.v_approach, 0.0
        (yy, yz), (zy, zz) = self.pose.y_axis, self.pose.z_axis
        self.pose = PadPose(
            self.pose.y + c.dt * (v_t * yy + v_v * zy),
            self.pose.z + c.dt * (v_t * yz + v_v * zz),
            self.pose.theta + c.dt * omega,
        )
        self.t += c.dt
        self.contact = self.page.step(self.pose, c.dt)
        return Sample(self.t, stage, self.pose, p_des, p_s, p_dif, t_s, mu, self.contact)

    def hold(self, p_des: float, duration: float, v_t: float = 0.0, stage: str = "hold") -> list[Sample]:
        """Regulate P_s to ``p_des`` (and move at ``v_t``) for ``duration`` seconds."""
        return [self.cycle(stage, p_des, v_t) for _ in range(round(duration / self.config.dt))]

    def lift_and_return(self) -> None:
        """Take the pad off the page and back above the start point (between rub trials)."""
        self.pose = PadPose(self.pose.y, self.page.config.z_top + 0.01, 0.0)
        self.contact = self.page.step(self.pose, self.config.dt)
        self.pose = self._start_pose()
        self.contact = self.page.step(self.pose, self.config.dt)

    def press_and_rub(
        self, p_des: float, travel: float, stop_when_effective: bool = False
    ) -> tuple[list[Sample], bool]:
        """Lift, return to the start point, press at ``p_des`` and rub at that fixed force.

        Rubs until the pad has travelled ``travel`` [m] (or, with ``stop_when_effective``,
        until the finger has rotated by more than ``alpha_c``). Returns the samples and
        whether rubbing turned effective (the paper's criterion, sec. III-D).
        """
        c, ep = self.config, Episode()
        self.lift_and_return()
        self._press(ep, p_des, self.t + 10.0)
        y0, th0, t0 = self.pose.y, self.pose.theta, self.t
        effective = False
        while self.t < t0 + c.rub_timeout and abs(self.pose.y - y0) < travel:
            s = self.cycle("rub", p_des, c.v_rub)
            ep.samples.append(s)
            effective = effective or abs(s.pose.theta - th0) > c.alpha_c
            if effective and stop_when_effective:
                break
        return ep.samples, effective

    def rub_trial(self, p_des: float) -> bool:
        """One trial of the adaptive search: effective before ``slide_threshold`` of travel?"""
        return self.press_and_rub(p_des, self.config.slide_threshold, True)[1]

    def find_critical_force(
        self, p_des_0: float | None = None, dp: float | None = None, max_trials: int = 80
    ) -> float:
        """Smallest P_des = p_des_0 + k dp [counts] at which a rub trial is effective.

        The adaptive logic of the paper with the raise applied between trials, each trial
        starting at rest at the start point (so the result does not depend on how far the pad
        slid while the force was being raised). NaN if none within ``max_trials``.
        """
        c = self.config
        p = c.p_des_0 if p_des_0 is None else p_des_0
        step = c.dp if dp is None else dp
        for _ in range(max_trials):
            if self.rub_trial(p):
                return p
            p += step
        return math.nan

    def episode(self, up: bool = True, max_time: float = 120.0) -> Episode:
        """Press -> Rub (adaptive) -> Up -> Hold, as in the paper; stops after ``max_time``."""
        c, ep = self.config, Episode()
        p0 = c.p_des_0
        t_end = self.t + max_time
        while ep.trials < c.max_trials and self.t < t_end:
            ep.trials += 1
            p_des = self._press(ep, p0, t_end)
            p_des, effective = self._rub(ep, p_des, t_end)
            if not effective:
                p0 = p_des
                self.lift_and_return()
                continue
            ep.p_des_1 = p_des
            if up and ep.first("mu_zero") is not None:
                self._up(ep, c.k_up * p_des)
                ep.samples += self.hold(c.k_up * p_des, c.hold_time)
            break
        return ep

    def _press(self, ep: Episode, p_des: float, t_end: float) -> float:
        c, settled = self.config, 0.0
        while settled < c.settle and self.t < t_end:
            s = self.cycle("press", p_des, 0.0)
            ep.samples.append(s)
            ok = s.contact.contact and abs(s.p_s - p_des) <= c.press_tolerance
            settled = settled + c.dt if ok else 0.0
        return p_des

    def _rub(self, ep: Episode, p_des: float, t_end: float) -> tuple[float, bool]:
        c = self.config
        y0, th0, t0 = self.pose.y, self.pose.theta, self.t
        raises, effective, zero_for = 0, False, 0.0
        while self.t < min(t_end, t0 + c.rub_timeout):
            s = self.cycle("rub", p_des, c.v_rub)
            ep.samples.append(s)
            if s.contact.separated and ep.first("separated") is None:
                ep.events.append((s.t, "separated", p_des))
            if not effective and abs(s.pose.theta - th0) > c.alpha_c:
                effective = True
                ep.events.append((s.t, "effective", p_des))
            if effective:
                zero_for = zero_for + c.dt if abs(s.mu) <= c.mu_eps else 0.0
                if zero_for >= c.mu_hold:
                    ep.events.append((s.t, "mu_zero", p_des))
                    return p_des, True
                continue
            while (raises + 1) * c.interval <= s.t - t0:
                raises += 1
                p_des += c.dp
                ep.events.append((s.t, "raise", p_des))
            if abs(s.pose.y - y0) >= c.slide_threshold:
                ep.events.append((s.t, "restart", p_des))
                return p_des, False
        return p_des, effective

    def _up(self, ep: Episode, p_des: float) -> None:
        c = self.config
        t0, filt, hi, lo, rose = self.t, math.nan, -math.inf, math.inf, False
        while self.t < t0 + c.up_timeout:
            s = self.cycle("up", p_des, c.v_up)
            ep.samples.append(s)
            if s.contact.separated and ep.first("separated") is None:
                ep.events.append((s.t, "separated", p_des))
            m = abs(s.mu) if math.isfinite(s.mu) else 0.0
            filt = m if math.isnan(filt) else filt + c.dt / (c.up_tau + c.dt) * (m - filt)
            hi = max(hi, filt)
            if hi - filt >= c.up_margin:
                lo = min(lo, filt)
                rose = filt - lo >= c.up_margin
            if rose:
                ep.events.append((s.t, "up_min", lo))
                return
