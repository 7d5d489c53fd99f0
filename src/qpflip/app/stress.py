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


# --- Cartesian constraints -----------------------------------------------------------------------

PLANE_POINTS = (
    "finger",
    "pad_corners",
    "tool0",
    "wrist_3_joint",
    "wrist_2_joint",
    "wrist_1_joint",
    "elbow_joint",
)
"""Frames the plane stress puts random planes on (``pad_corners``: the pad's four corners)."""

PLANE_VIOLATION_KINDS = ("crossing", "deeper")


@dataclass(frozen=True)
class PlaneStressConfig:
    """Random half-spaces around random start states (``qpflip safety --planes N``).

    Attributes:
        episodes, steps: Episode count and cycles per episode.
        planes: Half-spaces per episode, each on a random point of :data:`PLANE_POINTS`.
        reference_scale: Largest reference, times nominal.
        start_on_fraction: Planes that start with their point inside the margin, on the plane or
            up to ``beyond`` past it.
        beyond: How far past its plane a point may start [m].
        max_margin: Margins are uniform in [0, max_margin] [m].
        nan_probability: Per cycle, a non-finite reference.
        seed: Random seed.
        tol: Tolerance of the counts [m].
        first_episode: Episodes before this one are drawn but not run (to replay one episode of
            a seed: ``first_episode=k, episodes=k + 1``); the report counts the episodes run.
    """

    episodes: int = 100
    steps: int = 400
    planes: int = 6
    reference_scale: float = 1e3
    start_on_fraction: float = 0.3
    beyond: float = 0.01
    max_margin: float = 0.02
    nan_probability: float = 0.01
    seed: int = 0
    tol: float = 1e-9
    first_episode: int = 0


@dataclass
class PlaneStressReport:
    """Totals over all plane-stress episodes.

    ``crossing``: a point on the allowed side of its plane (``n . p >= d``, exact kinematics) at
    one cycle and past it (by more than ``tol``) at the next. ``deeper``: a point past its plane
    that moves further past it. Joint-limit violations as in :class:`StressReport`.
    """

    episodes: int = 0
    cycles: int = 0
    violations: dict[str, int] = field(
        default_factory=lambda: dict.fromkeys(PLANE_VIOLATION_KINDS + VIOLATION_KINDS, 0)
    )
    worst_clearance: float = np.inf  # smallest n.p - d - margin of planes that started clear [m]
    constraint_conflict_cycles: int = 0
    infeasible_cycles: int = 0
    stopping_cycles: int = 0
    nonfinite_reference_cycles: int = 0
    solver_failures: int = 0
    binding_cycles: int = 0
    violating_episodes: int = 0  # episodes with at least one violation of any kind
    violating_episode_ids: list[int] = field(default_factory=list)  # their numbers in the seed's draw

    @property
    def total_violations(self) -> int:
        return sum(self.violations.values())

    def _ids(self) -> str:
        ids = self.violating_episode_ids
        if not ids:
            return ""
        shown = ", ".join(str(k) for k in ids[:20]) + (", ..." if len(ids) > 20 else "")
        return f" (episode {shown}; qpflip safety --planes N --seed S --episode K replays one)"

    def summary(self) -> str:
        """Human-readable lines for the CLI."""
        return "\n".join(
            [
                f"plane episodes: {self.episodes}, cycles: {self.cycles}",
                "violations: " + ", ".join(f"{k} {v}" for k, v in self.violations.items()),
                f"episodes with a violation: {self.violating_episodes} of {self.episodes}" + self._ids(),
                f"worst clearance to margin (planes that started clear): {self.worst_clearance * 1e3:.4f} mm",
                f"cycles with a binding plane: {self.binding_cycles}",
                f"cycles with a plane in conflict (best effort along n): {self.constraint_conflict_cycles}",
                f"cycles solved by the elastic QP (rows infeasible or missed): {self.infeasible_cycles}",
                f"cycles braked by the stopping check (a path could cross): {self.stopping_cycles}",
                f"cycles with non-finite references (held still): {self.nonfinite_reference_cycles}",
                f"solver failures (fell back to the safest command): {self.solver_failures}",
            ]
        )


def _plane_candidates(config: RobotConfig) -> RobotConfig:
    """``config`` with one placeholder half-space per point of :data:`PLANE_POINTS` (``rand@<point>``)."""
    from qpflip.config import parse_constraints

    tables = [
        {"name": "rand", "kind": "halfspace", "frame": list(PLANE_POINTS), "normal": [0, 0, 1], "offset": 0.0}
    ]
    return config.with_constraints(parse_constraints({"constraints": tables}, config.finger, config.pad))


def run_plane_stress(
    config: RobotConfig,
    cfg: PlaneStressConfig = PlaneStressConfig(),
    solver: str | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> PlaneStressReport:
    """Closed-loop episodes among random half-spaces; count crossings with exact kinematics."""
    from dataclasses import replace

    from qpflip.servo.robot import FingerRobot

    rng = np.random.default_rng(cfg.seed)
    base = _plane_candidates(config)
    robot = FingerRobot(base)  # has a frame for every candidate point
    checker = robot.clone()
    lim, dt = config.limits, config.period
    q_lo, q_hi = lim.q_min + lim.position_margin, lim.q_max - lim.position_margin
    report = PlaneStressReport()
    stress = StressConfig(reference_scale=cfg.reference_scale, nan_probability=cfg.nan_probability)
    for episode in range(cfg.episodes):
        q = rng.uniform(q_lo, q_hi)
        qd_prev = np.zeros(NQ)
        picks = rng.choice(len(base.constraints), size=cfg.planes)
        frame_ids = [robot.constraint_frames[base.constraints[i].name] for i in picks]
        p0 = checker.frame_positions(q, frame_ids)
        normals = rng.normal(size=(cfg.planes, 3))
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        margins = rng.uniform(0.0, cfg.max_margin, cfg.planes)
        on = rng.random(cfg.planes) < cfg.start_on_fraction
        start = np.where(
            on,
            rng.uniform(-cfg.beyond, 1.0, cfg.planes) * margins,
            rng.uniform(0.0, 0.3, cfg.planes) + margins,
        )
        offsets = np.einsum("ij,ij->i", normals, p0) - start
        references = _references(rng, stress, cfg.steps)
        if episode < cfg.first_episode:
            continue
        planes = []
        for k, i in enumerate(picks):
            c = base.constraints[i]
            planes.append(
                replace(
                    c, normal=tuple(normals[k].tolist()), offset=float(offsets[k]), margin=float(margins[k])
                )
            )
        # Names must be unique per row; two rows may share a point: reuse its frame under a new name.
        named = []
        for k, c in enumerate(planes):
            named.append(replace(c, name=f"{c.name}#{k}"))
            robot.constraint_frames[f"{c.name}#{k}"] = robot.constraint_frames[c.name]
        servo = QPServo(config.with_constraints(named), robot=robot, solver=solver)
        n, d = normals, offsets
        value = np.einsum("ij,ij->i", n, p0) - d
        clear = value >= margins
        before = report.total_violations
        for refs in references:
            qd, diag = servo.step(q, qd_prev, refs)
            for kind, mask in check_command(config, q, qd_prev, qd, cfg.tol).items():
                report.violations[kind] += int(mask.sum())
            status = diag.status
            report.constraint_conflict_cycles += status == "constraint_conflict"
            report.infeasible_cycles += status == "constraint_infeasible"
            report.stopping_cycles += status == "stopping"
            report.nonfinite_reference_cycles += status == "nonfinite_reference"
            report.solver_failures += status == "solver_failed"
            report.binding_cycles += len(diag.binding) > NQ
            q = q + qd * dt
            qd_prev = qd
            new = np.einsum("ij,ij->i", n, checker.frame_positions(q, frame_ids)) - d
            report.violations["crossing"] += int(np.sum((value >= 0.0) & (new < -cfg.tol)))
            report.violations["deeper"] += int(np.sum((value < 0.0) & (new < value - cfg.tol)))
            if clear.any():
                report.worst_clearance = min(report.worst_clearance, float(np.min((new - margins)[clear])))
            value = new
            report.cycles += 1
        report.episodes += 1
        if report.total_violations > before:
            report.violating_episodes += 1
            report.violating_episode_ids.append(episode)
        if progress is not None:
            progress(episode + 1 - cfg.first_episode, cfg.episodes - cfg.first_episode)
    return report
