"""The ``qpflip`` command. ``qpflip <command> --help`` describes each command."""

from __future__ import annotations

import argparse
import math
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
    xela_url = args.xela  # the XELA server runs on this PC, not on the robot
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


def _progress(label: str):
    """A progress callback on simulated seconds (tenths), and a function that closes the bar."""
    from .progress import ProgressBar

    bar = ProgressBar(label)
    last = [1]

    def update(done: float, total: float) -> None:
        last[0] = int(total * 10)
        bar(min(int(done * 10), last[0]), last[0])

    return update, lambda: bar(last[0], last[0])


def _sim_episode(book, out: Path, stem: str, duration: float, seed: int, label: str,
                 p_des_0: float | None = None, shape_target=None):
    """One simulated episode with a progress bar, written to ``out``. With ``shape_target`` (a
    :class:`~qpflip.shape_episodes.Table2Row`) Shape Control runs with the camera to its target."""
    from dataclasses import replace

    from .backends.sim import SimConfig
    from .controller import ControllerConfig
    from .episodes import run_sim_episode, write_episode
    from .shape_episodes import run_shape_episode, write_shape_episode
    from .stage_config import StageConfig

    stage_config = StageConfig() if p_des_0 is None else replace(StageConfig(), p_des_0=p_des_0)
    update, finish = _progress(label)
    common = dict(sim_config=SimConfig(seed=seed), stage_config=stage_config,
                  controller_config=ControllerConfig(max_duration=duration), progress=update)
    if shape_target is None:
        episode = run_sim_episode(book, **common)
    else:
        episode = run_shape_episode(shape_target, **common)
    finish()
    write = write_episode if shape_target is None else write_shape_episode
    return episode, write(episode, out, stem)


def _write_table(out: Path, stem: str, title: str, header: list[str], rows: list[list[str]],
                 csv_header: list[str] | None = None) -> None:
    """Write ``<stem>.md`` and ``<stem>.csv`` (``csv_header``, default ``header``) in ``out`` and
    print the Markdown table."""
    import csv

    from .timing import markdown_table

    table = markdown_table(header, rows)
    (out / f"{stem}.md").write_text(f"# {title}\n\n" + table + "\n")
    with (out / f"{stem}.csv").open("w", newline="") as fh:
        csv.writer(fh).writerows([csv_header or header, *rows])
    print(table)
    print(f"written: {out / (stem + '.md')}, {out / (stem + '.csv')}")


def _print_episode(episode, paths) -> None:
    s = episode.summary
    print(f"{s['book']} ({s['stiffness_class']}): {s['outcome']} - {s['reason']}")
    print(f"  stages: {' -> '.join(s['stages_reached'])}; rub trials: {s.get('rub_trials')}")
    print(f"  1P_des found: {s.get('p_des_1')} counts (paper: {s['paper_p_des_1']}, "
          f"error {100 * s['p_des_1_error']:+.1f} %); 3P_des: {s.get('p_des_3')}")
    print(f"  P_des when rubbing turned effective: {s['p_des_effective']} ({100 * s['p_des_effective_error']:+.1f} %)")
    print(f"  joint-limit violations: {s['joint_limit_violations']}; max P_s {s['max_p_s']:.0f} (P_max {s['p_max']:.0f})")
    print(f"  {s['duration_s']:.1f} s simulated in {s['wall_time_s']:.1f} s ({s['real_time_factor']:.0f}x real time)")
    print("  files: " + ", ".join(str(p) for p in paths.values()))


def _cmd_sim(args: argparse.Namespace) -> int:
    from .log import check_output_dir
    from .sim.books import get_book

    book = get_book(args.book)  # unknown book -> error before any work
    out = check_output_dir(args.out)
    episode, paths = _sim_episode(book, out, f"{book.name}", args.duration, args.seed, book.name, args.p_des_0)
    _print_episode(episode, paths)
    return 0 if episode.summary["joint_limit_violations"] == 0 else 1


def _cmd_table1(args: argparse.Namespace) -> int:
    from .episodes import TABLE1_TOLERANCE
    from .log import check_output_dir
    from .sim.books import BOOKS
    from .timing import markdown_table

    out = check_output_dir(args.out)
    rows = []
    for n, book in BOOKS.items():
        episode, _ = _sim_episode(book, out, book.name, args.duration, args.seed, f"book {n}/7")
        s = episode.summary
        err = 100 * s["p_des_1_error"]
        ok = bool(s["table1_pass"]) and s["joint_limit_violations"] == 0
        stages = " -> ".join(dict.fromkeys(x for x in s["stages_reached"] if x != "stopping"))
        rows.append([book.name, book.stiffness_class, f"{s['paper_p_des_1']:.0f}", f"{s['p_des_1']:.0f}",
                     f"{err:+.1f}", f"{s['p_des_effective']:.0f}", f"{100 * s['p_des_effective_error']:+.1f}",
                     str(s.get("rub_trials")), stages, str(s["joint_limit_violations"]), "pass" if ok else "FAIL"])
    header = ["book", "stiffness", "paper 1P_des", "found 1P_des (end of Rub)", "error %",
              "P_des when rubbing turned effective", "error %", "rub trials", "stages", "limit violations",
              f"1P_des within +-{100 * TABLE1_TOLERANCE:.0f} %"]
    csv_header = ["book", "stiffness", "paper_p_des_1", "found_p_des_1", "error_pct", "p_des_effective",
                  "effective_error_pct", "rub_trials", "stages", "joint_limit_violations", "pass"]
    _write_table(out, "table1", "Table I in simulation", header, rows, csv_header)
    return 0 if all(r[-1] == "pass" for r in rows) else 1


def _cmd_table2(args: argparse.Namespace) -> int:
    from .log import check_output_dir
    from .shape_episodes import REACH_LIMIT_S, TABLE2_ROWS
    from .sim.books import get_book

    out = check_output_dir(args.out)
    header = ["book", "stiffness", "1P_des found", "target (Theta, X_c)", "final Theta", "final X_c",
              "E_Theta [deg]", "E_X_c [px]", f"reached [s] (<= {REACH_LIMIT_S:g})", "limit violations",
              "pass"]
    rows = []
    for k, row in enumerate(TABLE2_ROWS, 1):
        book = get_book(row.book)
        episode, paths = _sim_episode(row.book, out, f"table2_{book.name}", args.duration, args.seed,
                                      f"row {k}/{len(TABLE2_ROWS)} {book.name}", shape_target=row)
        s, sh = episode.summary, episode.summary["shape"]
        ok = sh["pass"] and s["joint_limit_violations"] == 0 and s["outcome"] == "done"
        rows.append([book.name, book.stiffness_class, f"{s['p_des_1']:.0f}",
                     f"({row.theta_des:g}, {row.x_c_des:g})", f"{sh.get('final_theta', math.nan):.2f}",
                     f"{sh.get('final_x_c', math.nan):.1f}", f"{sh['final_e_theta']:+.2f}",
                     f"{sh['final_e_x_c']:+.1f}", f"{sh['reached_s']:.1f}", str(s["joint_limit_violations"]),
                     "pass" if ok else "FAIL"])
        print(f"  {book.name}: {s['outcome']} - {s['reason']}; files: {', '.join(str(p) for p in paths.values())}")
    _write_table(out, "table2", "Table II in simulation", header, rows)
    return 0 if all(r[-1] == "pass" for r in rows) else 1


def _cmd_demo(args: argparse.Namespace) -> int:
    from .log import check_output_dir
    from .shape_episodes import TABLE2_ROWS, Table2Row
    from .sim.books import get_book

    book = get_book(args.book)
    out = check_output_dir(args.out)
    # Shape Control towards the Table II target of the book's stiffness class (low: row 1,
    # medium: row 2); a high-stiffness book has none in the paper, so its page is held.
    targets = {get_book(r.book).stiffness_class: r for r in TABLE2_ROWS}
    target = None if args.no_camera else targets.get(book.stiffness_class)
    if target is not None:
        target = Table2Row(args.book, target.theta_des, target.x_c_des)
    episode, paths = _sim_episode(book, out, "demo", args.duration, args.seed, "demo", args.p_des_0,
                                  shape_target=target)
    _print_episode(episode, paths)
    s = episode.summary
    if "shape" in s:
        sh = s["shape"]
        print(f"  Shape Control to ({sh['theta_des']:g} deg, {sh['x_c_des']:g} px): final "
              f"({sh.get('final_theta', math.nan):.2f}, {sh.get('final_x_c', math.nan):.1f}), reached "
              f"at {sh['reached_s']:.1f} s: {'pass' if sh['pass'] else 'FAIL'}")
    safe = s["joint_limit_violations"] == 0 and s["max_p_s"] <= s["p_max"]
    print("safe run: zero joint-limit violations, P_s within P_max" if safe else "UNSAFE run")
    return 0 if safe else 1


def _add_sim_options(parser: argparse.ArgumentParser, out: str, duration_help: str) -> None:
    """The options every simulated command shares: output folder, duration, seed."""
    parser.add_argument("--out", type=Path, default=Path(out), help=f"output folder (default {out})")
    parser.add_argument("--duration", type=float, default=250.0, help=duration_help)
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")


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

    demo = sub.add_parser("demo", help="the main job: one simulated book through all four stages",
                          description="Simulate book 1 through Press, Rub (adaptive press force, Return "
                                      "between trials), Up and Shape Control (camera, eq. 7-9, to the book's "
                                      "Table II target); writes the log, summary and figures. Exit 0 when the "
                                      "run was safe.")
    demo.add_argument("--book", default="1", help="book 1..7 (default 1)")
    demo.add_argument("--no-camera", action="store_true",
                      help="hold the page in Shape Control instead of shaping it (no camera frames)")
    demo.add_argument("--p-des-0", type=float, default=None, help="initial press force 0P_des [counts] (default 1000)")
    _add_sim_options(demo, "runs/demo", "longest simulated time [s] (default 250)")
    demo.set_defaults(func=_cmd_demo)

    sim = sub.add_parser("sim", help="simulate one book of Table I",
                         description="One simulated episode of book N: log (CSV), events and summary (JSON), "
                                     "and the paper's Fig. 4.2 analogue (PNG).")
    sim.add_argument("--book", required=True, help="book 1..7 (paper Table I)")
    _add_sim_options(sim, "runs/sim", "longest simulated time [s] (default 250)")
    sim.add_argument("--p-des-0", type=float, default=None, help="initial press force 0P_des [counts] (default 1000)")
    sim.set_defaults(func=_cmd_sim)

    table1 = sub.add_parser("table1", help="the paper's Table I in simulation: all seven books",
                            description="Run the seven books and write the Table I analogue (paper value, found "
                                        "value, trials, pass/fail) as Markdown and CSV.")
    _add_sim_options(table1, "runs/table1", "longest simulated time per book [s] (default 250; book 7 needs ~130)")
    table1.set_defaults(func=_cmd_table1)

    table2 = sub.add_parser("table2", help="the paper's Table II in simulation: shape control to both targets",
                            description="Run both Table II rows (book 1 -> (183.198 deg, 780 px), book 3 -> "
                                        "(215.0 deg, 979 px)) through all four stages with the simulated camera; "
                                        "write the table (Markdown, CSV) and a Fig. 5.1 analogue per row. Exit 0 "
                                        "when both targets are reached within 15 s and held, with no limit "
                                        "violation.")
    _add_sim_options(table2, "runs/table2", "longest simulated time per row [s] (default 250)")
    table2.set_defaults(func=_cmd_table2)

    run = sub.add_parser("run", help="run on the real UR5 + XELA pad (with --dry-run: read only, send nothing)",
                         description="The paper's method on the rig: ur_rtde to the UR5, the XELA server's "
                                     "websocket for the pad. See docs/hardware.md first.")
    run.add_argument("--config", default=None, help="robot file (default: robots/ur5.toml)")
    run.add_argument("--robot", required=True, metavar="HOST", help="UR controller address")
    run.add_argument("--xela", default="ws://127.0.0.1:5000", metavar="URL",
                     help="XELA server on this PC (default ws://127.0.0.1:5000; pass its LAN address if it "
                          "listens only there)")
    run.add_argument("--dry-run", action="store_true", help="read the robot and sensors, log the commands, send none")
    run.add_argument("--mode", choices=("speedj", "servoj"), default="speedj", help="UR command (default speedj)")
    run.add_argument("--duration", type=float, default=120.0, help="longest run [s] (default 120)")
    run.add_argument("--latency-cycles", type=int, default=2,
                     help="commands not yet visible in the measured joints (default 2; see docs/hardware.md)")
    run.add_argument("--out", type=Path, default=Path("runs/rig"), help="output folder (default runs/rig)")
    run.set_defaults(func=_cmd_run)

    from .app import sweep_cli
    sweep_cli.add_parser(sub)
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
