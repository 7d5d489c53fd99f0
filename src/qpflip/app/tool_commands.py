"""``qpflip bench`` (servo step timing, benchmarks/servo_step.py) and ``qpflip safety`` (the
joint-limit stress test of :mod:`qpflip.app.stress`)."""

from __future__ import annotations

import argparse
import runpy
from pathlib import Path

from qpflip.config import load_robot_config
from qpflip.errors import QpflipError

REPO_ROOT = Path(__file__).resolve().parents[3]


def _benchmark_script(name: str) -> Path:
    """A script in ``benchmarks/`` of the source checkout (or of the working folder)."""
    for root in (REPO_ROOT, Path.cwd()):
        script = root / "benchmarks" / name
        if script.is_file():
            return script
    raise QpflipError(f"benchmarks/{name} not found: run this command from a qpflip source checkout")


def _cmd_bench(args: argparse.Namespace) -> int:
    script = _benchmark_script("servo_step.py")
    module = runpy.run_path(str(script), run_name="qpflip_bench")
    argv = ["--steps", str(args.steps), "--period", str(args.period), "--solvers", args.solvers]
    if args.out:
        argv += ["--out", str(args.out)]
    return int(module["main"](argv))


def _cmd_safety(args: argparse.Namespace) -> int:
    from qpflip.app.progress import ProgressBar
    from qpflip.app.stress import (
        PlaneStressConfig,
        PlaneStressReport,
        StressConfig,
        StressReport,
        run_plane_stress,
        run_stress,
    )

    config = (
        load_robot_config(args.config).with_period(args.period)
        if args.period
        else load_robot_config(args.config)
    )
    if args.episodes < 1 or args.steps < 1:
        raise QpflipError("--episodes and --steps must be at least 1")
    report: StressReport | PlaneStressReport
    if args.planes:
        pcfg = PlaneStressConfig(
            episodes=args.episodes,
            steps=args.steps,
            planes=args.planes,
            reference_scale=args.scale,
            seed=args.seed,
        )
        report = run_plane_stress(config, pcfg, solver=args.solver, progress=ProgressBar("safety"))
    else:
        cfg = StressConfig(
            episodes=args.episodes, steps=args.steps, reference_scale=args.scale, seed=args.seed
        )
        report = run_stress(config, cfg, solver=args.solver, progress=ProgressBar("safety"))
    print(f"period {config.period * 1e3:g} ms, solver {args.solver or config.servo.solver}")
    print(report.summary())
    if report.total_violations:
        print(f"FAIL: {report.total_violations} violation(s)")
        return 1
    print("PASS: zero violations")
    return 0


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``bench`` and ``safety``."""
    bench = sub.add_parser(
        "bench",
        help="time the servo step per solver, against the bare solver and Pink",
        description="Time QPServo.step per solver on a page-flip trajectory "
        "(benchmarks/servo_step.py): median, p95, p99, max, overruns.",
    )
    bench.add_argument("--steps", type=int, default=10_000, help="cycles per solver (default 10000)")
    bench.add_argument("--period", type=float, default=0.008, help="control period [s] (default 0.008)")
    bench.add_argument("--solvers", default="daqp,osqp,proxqp", help="comma-separated solvers")
    bench.add_argument("--out", type=Path, help="also write the Markdown table to this file")
    bench.set_defaults(func=_cmd_bench)

    safety = sub.add_parser(
        "safety",
        help="joint-limit stress test: random closed-loop episodes, count violations",
        description="Random closed-loop episodes from random start states (inside, at and "
        "beyond the limits) under random and adversarial references; exits 1 on any "
        "violation.",
    )
    safety.add_argument("--config", default=None, help="robot file (default: robots/ur5.toml)")
    safety.add_argument("--episodes", type=int, default=200, help="episodes (default 200)")
    safety.add_argument("--steps", type=int, default=400, help="cycles per episode (default 400)")
    safety.add_argument(
        "--scale", type=float, default=1e3, help="largest reference, times nominal (default 1000)"
    )
    safety.add_argument(
        "--period", type=float, default=None, help="control period [s] (default: the robot file's)"
    )
    safety.add_argument("--solver", default=None, help="QP solver (default: the robot file's)")
    safety.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    safety.add_argument(
        "--planes",
        type=int,
        default=0,
        help="stress Cartesian constraints instead: this many random half-spaces per episode on "
        "random robot points, some starting on or past them (default 0: joint limits, with the "
        "robot file's constraints)",
    )
    safety.set_defaults(func=_cmd_safety)
