"""``qpflip bench`` (servo step timing, benchmarks/servo_step.py) and ``qpflip safety`` (the
joint-limit stress test of :mod:`qpflip.app.stress`)."""

from __future__ import annotations

import argparse
import runpy
from pathlib import Path

from qpflip.errors import QpflipError

REPO_ROOT = Path(__file__).resolve().parents[3]


def _benchmark_script(name: str) -> Path:
    """A script in ``benchmarks/`` of the source checkout (or of the working folder)."""
    for root in (REPO_ROOT, Path.cwd()):
        script = root / "benchmarks" / name
        if script.is_file():
            return script
    raise QpflipError(f"benchmarks/{name} not found: run this command from a qpflip source checkout")


def _check_bench_out(out: Path | None) -> None:
    """``bench --out FILE``: a file whose folder exists and is writable (checked before the run)."""
    import os

    if out is None:
        return
    if out.is_dir():
        raise QpflipError(f"--out {str(out)!r} is a folder: give a file name, e.g. {str(out / 'bench.md')!r}")
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise QpflipError(f"--out {str(out)!r}: the folder {str(parent)!r} does not exist")
    if not os.access(parent, os.W_OK) or (out.exists() and not os.access(out, os.W_OK)):
        raise QpflipError(f"--out {str(out)!r} is not writable")


def _cmd_bench(args: argparse.Namespace) -> int:
    from qpflip.app.cli_args import load_robot
    from qpflip.servo.solvers import NATIVE_SOLVERS

    _check_bench_out(args.out)
    solvers = [s for s in args.solvers.split(",") if s]
    unknown = [s for s in solvers if s not in NATIVE_SOLVERS]
    if unknown or not solvers:
        raise QpflipError(
            f"--solvers: unknown solver(s) {', '.join(unknown) or '(none given)'}; "
            f"choose from {', '.join(NATIVE_SOLVERS)}"
        )
    robot = load_robot(args)
    script = _benchmark_script("servo_step.py")
    module = runpy.run_path(str(script), run_name="qpflip_bench")
    # Every value is checked above, so the script's own parser never reports an error.
    argv = ["--steps", str(args.steps), "--period", repr(args.period), "--solvers", ",".join(solvers)]
    if args.out:
        argv += ["--out", str(args.out)]
    if args.config is not None:
        argv += ["--config", str(robot.source)]
    return int(module["main"](argv))


def _cmd_safety(args: argparse.Namespace) -> int:
    from qpflip.app.cli_args import load_robot
    from qpflip.app.progress import ProgressBar
    from qpflip.app.stress import (
        PlaneStressConfig,
        PlaneStressReport,
        StressConfig,
        StressReport,
        run_plane_stress,
        run_stress,
    )
    from qpflip.errors import ConfigError

    if args.episode is not None and not args.planes:
        raise ConfigError("--episode replays one episode of the plane stress: add --planes N")
    config = load_robot(args)
    if args.period is not None:
        config = config.with_period(args.period)
    report: StressReport | PlaneStressReport
    bar = ProgressBar("safety", quiet=args.quiet)
    if args.planes:
        pcfg = PlaneStressConfig(
            episodes=args.episodes if args.episode is None else args.episode + 1,
            steps=args.steps,
            planes=args.planes,
            reference_scale=args.scale,
            seed=args.seed,
            first_episode=0 if args.episode is None else args.episode,
        )
        report = run_plane_stress(config, pcfg, solver=args.solver, progress=bar)
    else:
        cfg = StressConfig(
            episodes=args.episodes, steps=args.steps, reference_scale=args.scale, seed=args.seed
        )
        report = run_stress(config, cfg, solver=args.solver, progress=bar)
    bar.close()
    print(f"period {config.period * 1e3:g} ms, solver {args.solver or config.servo.solver}")
    print(report.summary())
    if report.total_violations:
        print(f"FAIL: {report.total_violations} violation(s)")
        return 1
    print("PASS: zero violations")
    return 0


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``bench`` and ``safety``."""
    from qpflip.app.cli_args import (
        COUNT,
        EXIT_CODES,
        POSITIVE,
        SEED,
        add_config_option,
        add_quiet_option,
        number,
    )

    bench = sub.add_parser(
        "bench",
        help="time the servo step per solver, against the bare solver and Pink",
        description="Time QPServo.step per solver on a page-flip trajectory "
        "(benchmarks/servo_step.py): median, p95, p99, max, overruns.",
        epilog=EXIT_CODES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_config_option(bench)
    bench.add_argument(
        "--steps",
        type=number(minimum=100, integer=True),
        default=10_000,
        help="cycles per solver, >= 100 (default 10000)",
    )
    bench.add_argument(
        "--period", type=POSITIVE, default=0.008, metavar="S", help="control period [s] (default 0.008)"
    )
    bench.add_argument("--solvers", default="daqp,osqp,proxqp", help="comma-separated solvers")
    bench.add_argument("--out", type=Path, metavar="FILE", help="also write the Markdown table to this file")
    bench.set_defaults(func=_cmd_bench)

    safety = sub.add_parser(
        "safety",
        help="joint-limit stress test: random closed-loop episodes, count violations",
        description="Random closed-loop episodes from random start states (inside, at and "
        "beyond the limits) under random and adversarial references; exits 1 on any "
        "violation.",
        epilog=EXIT_CODES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_config_option(safety)
    safety.add_argument("--episodes", type=COUNT, default=200, help="episodes, >= 1 (default 200)")
    safety.add_argument("--steps", type=COUNT, default=400, help="cycles per episode, >= 1 (default 400)")
    safety.add_argument(
        "--scale", type=POSITIVE, default=1e3, help="largest reference, times nominal, > 0 (default 1000)"
    )
    safety.add_argument(
        "--period",
        type=POSITIVE,
        default=None,
        metavar="S",
        help="control period [s] (default: the robot file's)",
    )
    safety.add_argument("--solver", default=None, help="QP solver (default: the robot file's)")
    safety.add_argument("--seed", type=SEED, default=0, help="random seed, an integer >= 0 (default 0)")
    safety.add_argument(
        "--planes",
        type=number(minimum=0, integer=True),
        default=0,
        metavar="N",
        help="stress Cartesian constraints instead: this many random half-spaces per episode on "
        "random robot points, some starting on or past them (default 0: joint limits, with the "
        "robot file's constraints)",
    )
    safety.add_argument(
        "--episode",
        type=SEED,
        default=None,
        metavar="K",
        help="with --planes: run only episode K of the seed, drawn as in the whole run (to replay "
        "one that the summary lists; --steps, --scale and --period must be the run's)",
    )
    add_quiet_option(safety)
    safety.set_defaults(func=_cmd_safety)
