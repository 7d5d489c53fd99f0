"""The ``qpflip`` command. ``qpflip <command> --help`` describes each command."""

from __future__ import annotations

import argparse
import runpy
import sys
from pathlib import Path

from .config import load_robot_config
from .errors import QpflipError

REPO_ROOT = Path(__file__).resolve().parents[2]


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
    from .progress import ProgressBar
    from .stress import StressConfig, run_stress

    config = load_robot_config(args.config).with_period(args.period) if args.period else load_robot_config(args.config)
    if args.episodes < 1 or args.steps < 1:
        raise QpflipError("--episodes and --steps must be at least 1")
    cfg = StressConfig(episodes=args.episodes, steps=args.steps, reference_scale=args.scale, seed=args.seed)
    report = run_stress(config, cfg, solver=args.solver, progress=ProgressBar("safety"))
    print(report.summary())
    if report.total_violations:
        print(f"FAIL: {report.total_violations} violation(s)")
        return 1
    print("PASS: zero violations")
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    """The paper's method on the real rig: UR5 over ur_rtde, XELA pad over its websocket server."""
    from .backends.ur import URBackend
    from .backends.ur_from_robot import ur_config_from_robot
    from .backends.xela import XelaClient
    from .backends.xela_config import OffsetClock
    from .controller import Controller, ControllerConfig
    from .log import check_output_dir
    from .plots import plot_first_three_stages
    from .servo import QPServo
    from .stages import StageMachine

    robot = load_robot_config(args.config)
    out = check_output_dir(args.out)
    clock = OffsetClock()
    xela_url = args.xela or f"ws://{args.robot_host_for_xela or args.robot}:5000"
    with XelaClient(xela_url, clock=clock) as xela:
        ur_config = ur_config_from_robot(robot, args.robot, dry_run=args.dry_run, mode=args.mode)
        with URBackend(ur_config, tactile=xela.latest) as backend:
            clock.sync(backend.read().t)  # tactile timestamps on the controller's clock
            servo = QPServo(robot.with_period(backend.period))
            config = ControllerConfig(max_duration=args.duration, latency_cycles=args.latency_cycles)
            controller = Controller(backend, servo, StageMachine(), config=config)
            result = controller.run()
            paths = result.log.save(out, "run")
    if args.dry_run:
        print(f"dry run: {len(backend.dry_commands)} commands logged in {paths['log']}, none sent")
    plot_first_three_stages(result.log, out / "run.png", title=f"qpflip run on {args.robot}")
    print(f"{result.outcome}: {result.reason} ({result.cycles} cycles, {result.duration:.1f} s); log in {out}")
    if args.dry_run:  # nothing moves, so the run ends on its duration: that is a success
        return 0 if result.outcome in ("done", "timeout") else 1
    return 0 if result.ok else 1


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="qpflip",
        description="Tactile/visual page flipping with a UR5: a per-cycle QP servo for the paper's three objectives.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    bench = sub.add_parser("bench", help="time the servo step per solver, against the bare solver and Pink",
                           description="Time QPServo.step per solver on a page-flip trajectory "
                                       "(benchmarks/servo_step.py): median, p95, p99, max, overruns.")
    bench.add_argument("--steps", type=int, default=10_000, help="cycles per solver (default 10000)")
    bench.add_argument("--period", type=float, default=0.008, help="control period [s] (default 0.008)")
    bench.add_argument("--solvers", default="daqp,osqp,proxqp", help="comma-separated solvers")
    bench.add_argument("--out", type=Path, help="also write the Markdown table to this file")
    bench.set_defaults(func=_cmd_bench)

    safety = sub.add_parser("safety", help="joint-limit stress test: random closed-loop episodes, count violations",
                            description="Random closed-loop episodes from random start states (inside, at and "
                                        "beyond the limits) under random and adversarial references; exits 1 on any "
                                        "violation.")
    safety.add_argument("--config", default=None, help="robot file (default: robots/ur5.toml)")
    safety.add_argument("--episodes", type=int, default=200, help="episodes (default 200)")
    safety.add_argument("--steps", type=int, default=400, help="cycles per episode (default 400)")
    safety.add_argument("--scale", type=float, default=1e3, help="largest reference, times nominal (default 1000)")
    safety.add_argument("--period", type=float, default=None, help="control period [s] (default: the robot file's)")
    safety.add_argument("--solver", default=None, help="QP solver (default: the robot file's)")
    safety.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    safety.set_defaults(func=_cmd_safety)

    run = sub.add_parser("run", help="run on the real UR5 + XELA pad (with --dry-run: read only, send nothing)",
                         description="The paper's method on the rig: ur_rtde to the UR5, the XELA server's "
                                     "websocket for the pad. See docs/hardware.md first.")
    run.add_argument("--config", default=None, help="robot file (default: robots/ur5.toml)")
    run.add_argument("--robot", required=True, metavar="HOST", help="UR controller address")
    run.add_argument("--xela", default=None, metavar="URL", help="XELA server (default ws://HOST:5000)")
    run.add_argument("--dry-run", action="store_true", help="read the robot and sensors, log the commands, send none")
    run.add_argument("--mode", choices=("speedj", "servoj"), default="speedj", help="UR command (default speedj)")
    run.add_argument("--duration", type=float, default=120.0, help="longest run [s] (default 120)")
    run.add_argument("--latency-cycles", type=int, default=2,
                     help="commands not yet visible in the measured joints (default 2; see docs/hardware.md)")
    run.add_argument("--out", type=Path, default=Path("runs/rig"), help="output folder (default runs/rig)")
    run.set_defaults(func=_cmd_run, robot_host_for_xela=None)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``qpflip`` command."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except QpflipError as exc:
        print(f"qpflip {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"qpflip {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
