"""Joint-limit stress test of the QP servo (``qpflip safety``): count violations, expect zero.

N closed-loop episodes, each from a random start state (inside the working range, at its
margin, or beyond it, moving or at rest) under random and adversarial references up to
``reference_scale`` times nominal (piecewise constant, sign-flipping every cycle, NaN bursts).
The joints integrate the commands exactly, ``q <- q + qd dt``, as the servo's model assumes.

Violations counted, per joint and cycle:

- ``velocity``:      ``|qd| > qd_max``;
- ``acceleration``:  ``|qd - qd_prev| > a_max dt`` (start states have ``|qd_prev| <= qd_max``);
- ``position``:      ``q + qd dt`` leaves ``[q_min + margin, q_max - margin]`` although some
  command within the velocity and acceleration caps would have kept it inside;
- ``recovery``:      a joint outside that range neither gets back inside within one period nor
  is driven back at the hardest allowed rate.

The conditions are written here from the caps alone, independently of :mod:`qpflip.servo.limits`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from qpflip.config import NQ, RobotConfig
from qpflip.servo.qp import QPServo
from qpflip.servo.tasks import TaskReferences

NOMINAL_REFERENCES = TaskReferences(v_t=0.01, v_v=0.01, omega_x=0.1)
"""Nominal magnitudes: 10 mm/s tangential and normal, 0.1 rad/s rotation."""

VIOLATION_KINDS = ("velocity", "acceleration", "position", "recovery")


@dataclass(frozen=True)
class StressConfig:
    """How hard to push: episode count and length, reference scale, start-state mix, seed."""

    episodes: int = 200
    steps: int = 400
    reference_scale: float = 1e3
    outside_fraction: float = 0.3  # episodes that start at or beyond the margin
    nan_probability: float = 0.01  # per cycle, a non-finite reference
    seed: int = 0
    tol: float = 1e-9


@dataclass
class StressReport:
    """Totals over all episodes."""

    episodes: int = 0
    cycles: int = 0
    violations: dict[str, int] = field(default_factory=lambda: dict.fromkeys(VIOLATION_KINDS, 0))
    worst_margin: float = (
        np.inf
    )  # smallest distance to q_min/q_max after starts at rest inside the range [rad]
    conflict_cycles: int = 0
    nonfinite_reference_cycles: int = 0
    solver_failures: int = 0

    @property
    def total_violations(self) -> int:
        return sum(self.violations.values())

    def summary(self) -> str:
        """Human-readable lines for the CLI."""
        lines = [
            f"episodes: {self.episodes}, cycles: {self.cycles}",
            "violations: " + ", ".join(f"{k} {v}" for k, v in self.violations.items()),
            "worst margin to a hard limit (starts at rest inside the range): "
            + (
                f"{self.worst_margin:.6f} rad"
                if np.isfinite(self.worst_margin)
                else "not measured (no episode started at rest inside the range)"
            ),
            f"cycles with conflicting boxes (resolved by priority): {self.conflict_cycles}",
            f"cycles with non-finite references (held still): {self.nonfinite_reference_cycles}",
            f"solver failures (fell back to the safest command): {self.solver_failures}",
        ]
        return "\n".join(lines)


def _start_state(
    rng: np.random.Generator, config: RobotConfig, outside: bool
) -> tuple[np.ndarray, np.ndarray]:
    lim = config.limits
    v_max = lim.velocity_max
    if outside:
        # At or beyond the margin of one random joint, by up to 0.1 rad past the hard limit.
        q = rng.uniform(lim.q_min + lim.position_margin, lim.q_max - lim.position_margin)
        j = rng.integers(NQ)
        depth = rng.uniform(-0.1, lim.position_margin)
        q[j] = lim.q_min[j] + depth if rng.random() < 0.5 else lim.q_max[j] - depth
    else:
        q = rng.uniform(lim.q_min + lim.position_margin, lim.q_max - lim.position_margin)
    qd = rng.uniform(-v_max, v_max) * (rng.random() < 0.5)
    return q, qd


def _references(rng: np.random.Generator, cfg: StressConfig, steps: int) -> list[TaskReferences]:
    nominal = np.array([NOMINAL_REFERENCES.v_t, NOMINAL_REFERENCES.v_v, NOMINAL_REFERENCES.omega_x])
    pattern = rng.integers(3)
    out: list[TaskReferences] = []
    value = np.zeros(3)
    for k in range(steps):
        if pattern == 0 and (k == 0 or rng.random() < 0.02):  # piecewise constant
            value = nominal * 10 ** rng.uniform(-3, np.log10(cfg.reference_scale), 3) * rng.choice([-1, 1], 3)
        elif pattern == 1:  # bang-bang at full scale, flipping every cycle
            value = nominal * cfg.reference_scale * (1 if k % 2 else -1) * np.array([1, -1, 1])
        elif pattern == 2:  # white noise at full scale
            value = nominal * cfg.reference_scale * rng.uniform(-1, 1, 3)
        if rng.random() < cfg.nan_probability:
            out.append(TaskReferences(np.nan, np.inf, -np.inf))
        else:
            out.append(TaskReferences(*value.tolist()))
    return out


def check_command(
    config: RobotConfig, q: np.ndarray, qd_prev: np.ndarray, qd: np.ndarray, tol: float = 1e-9
) -> dict[str, np.ndarray]:
    """Per-joint violation masks of one command, from the caps alone (module docstring)."""
    lim, dt = config.limits, config.period
    v_max, a_dt = lim.velocity_max, lim.acceleration_max * dt
    q_lo, q_hi = lim.q_min + lim.position_margin, lim.q_max - lim.position_margin
    lo_va = np.maximum(qd_prev - a_dt, -v_max)
    hi_va = np.minimum(qd_prev + a_dt, v_max)
    q_next = q + qd * dt
    inside = (q >= q_lo - tol) & (q <= q_hi + tol)
    could_stay = (q + lo_va * dt <= q_hi + tol) & (q + hi_va * dt >= q_lo - tol)
    left = (q_next < q_lo - tol) | (q_next > q_hi + tol)
    best_back = np.where(q > q_hi, lo_va, hi_va)
    return {
        "velocity": np.abs(qd) > v_max * (1 + tol) + tol,
        "acceleration": np.abs(qd - qd_prev) > a_dt * (1 + tol) + tol,
        "position": inside & could_stay & left,
        "recovery": ~inside & left & (np.abs(qd - best_back) > tol * (1 + np.abs(best_back))),
    }


def run_stress(
    config: RobotConfig,
    cfg: StressConfig = StressConfig(),
    solver: str | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> StressReport:
    """Run the stress episodes and count violations (zero is the only pass)."""
    rng = np.random.default_rng(cfg.seed)
    servo = QPServo(config, solver=solver)
    lim, dt = config.limits, config.period
    report = StressReport()
    for episode in range(cfg.episodes):
        q, qd_prev = _start_state(rng, config, rng.random() < cfg.outside_fraction)
        q_lo, q_hi = lim.q_min + lim.position_margin, lim.q_max - lim.position_margin
        started_inside = bool(np.all((q >= q_lo) & (q <= q_hi)) and not np.any(qd_prev))
        for refs in _references(rng, cfg, cfg.steps):
            qd, diag = servo.step(q, qd_prev, refs)
            for kind, mask in check_command(config, q, qd_prev, qd, cfg.tol).items():
                report.violations[kind] += int(mask.sum())
            report.conflict_cycles += diag.status == "conflict"
            report.nonfinite_reference_cycles += diag.status == "nonfinite_reference"
            report.solver_failures += diag.status == "solver_failed"
            q = q + qd * dt
            qd_prev = qd
            if started_inside:
                report.worst_margin = min(
                    report.worst_margin, float(np.min(np.minimum(q - lim.q_min, lim.q_max - q)))
                )
            report.cycles += 1
        report.episodes += 1
        if progress is not None:
            progress(episode + 1, cfg.episodes)
    return report
