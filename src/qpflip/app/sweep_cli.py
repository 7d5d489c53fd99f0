"""``qpflip sweep``: the robustness sweep from the command line.

Every option is checked, and the book and stage files are read, before anything runs or is
written; a bad one is a usage error (exit 2). The exit code is 0 when the sweep completed (the
outcomes are data), or 1 with ``--require-success RATE`` when the success rate among the
feasible books is below RATE.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

DESCRIPTION = """\
Run many books through the whole simulated flip (Press, Rub, Up, Shape Control holding the page;
no camera), each with every stage-config variant, in parallel worker processes or on a Dask
cluster. A row per (variant, book) is appended to OUT/sweep.csv as it finishes; a rerun with the
same OUT skips the pairs already there (a changed book, stage config or --max-duration runs
again). Then OUT/summary.md (success among the feasible books with its 95 % Wilson interval,
1P_des accuracy, failures by reason and stage, the infeasible books) and two figures
(found_vs_predicted.png, outcome_map.png) are written from the whole CSV."""

EPILOG = """\
examples:
  qpflip sweep --random 200 --seed 1 --jobs 2
  qpflip sweep --presets --stages variants.toml --out runs/presets
  qpflip sweep --books ../shared/books/random24.toml --require-success 0.97
  qpflip sweep --random 2000 --seed 3 --scheduler tcp://SCHEDULER-HOST:8786   # pip install "qpflip[cluster]"

--stages FILE: top-level keys are StageConfig fields (nested [press_gains] / [tilt_gains] tables),
or [[variant]] tables each with name = "..." and its overrides of the top-level keys."""


def add_parser(subparsers: Any) -> None:
    """Register ``sweep`` on the ``qpflip`` command's subparsers.

    Args:
        subparsers: What ``ArgumentParser.add_subparsers`` returned.
    """
    from qpflip.app.sweep import DEFAULT_MAX_DURATION

    p = subparsers.add_parser(
        "sweep",
        help="robustness sweep: many books x stage configs, CSV + summary + figures",
        description=DESCRIPTION,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    src = p.add_argument_group("books (exactly one)").add_mutually_exclusive_group(required=True)
    src.add_argument("--random", type=int, metavar="N", help="N random books from the physical ranges")
    src.add_argument("--presets", action="store_true", help="the seven books of the paper's Table I")
    src.add_argument("--books", type=Path, metavar="FILE.toml", help="books from a file of [[book]] tables")
    p.add_argument("--seed", type=int, default=None, metavar="S", help="seed of --random (default 0)")
    p.add_argument(
        "--stages",
        type=Path,
        metavar="FILE.toml",
        help="stage config, or [[variant]] tables of them (default: StageConfig() as 'default')",
    )
    p.add_argument(
        "--max-duration",
        type=float,
        default=DEFAULT_MAX_DURATION,
        metavar="S",
        help=f"longest simulated episode per pair [s] (default {DEFAULT_MAX_DURATION:g})",
    )
    run_on = p.add_mutually_exclusive_group()
    run_on.add_argument(
        "--jobs",
        type=int,
        default=None,
        metavar="J",
        help=f"worker processes (default: all cores, {os.cpu_count()} here)",
    )
    run_on.add_argument(
        "--scheduler",
        metavar="tcp://HOST:8786",
        help='run on this Dask scheduler instead (pip install "qpflip[cluster]")',
    )
    p.add_argument(
        "--out",
        type=Path,
        default=Path("runs/sweep"),
        metavar="DIR",
        help="output folder; rerun with the same one to resume (default runs/sweep)",
    )
    from qpflip.app.cli_args import add_config_option, add_quiet_option

    add_config_option(p)
    add_quiet_option(p)
    p.add_argument(
        "--require-success",
        type=float,
        default=None,
        metavar="RATE",
        help="exit 1 when the success rate among the feasible books is below RATE (0..1)",
    )
    p.set_defaults(func=run, sweep_parser=p)


def _validate(args: argparse.Namespace) -> str | None:
    """The first usage error of the options, or None (nothing is read or written here)."""
    if args.random is not None and args.random < 1:
        return f"--random N needs N >= 1, got {args.random}"
    if args.seed is not None and args.random is None:
        return "--seed only applies to --random"
    if args.seed is not None and args.seed < 0:
        return f"--seed needs S >= 0, got {args.seed}"
    if args.jobs is not None and args.jobs < 1:
        return f"--jobs needs J >= 1, got {args.jobs}"
    if not (math.isfinite(args.max_duration) and args.max_duration > 0):
        return f"--max-duration needs a finite number of seconds > 0, got {args.max_duration}"
    if args.require_success is not None and not 0.0 <= args.require_success <= 1.0:
        return f"--require-success needs a rate in [0, 1] (e.g. 0.97), got {args.require_success}"
    for opt, path in (("--books", args.books), ("--stages", args.stages)):
        if path is not None and not path.is_file():
            return f"{opt}: no such file: {path}"
    if args.scheduler is not None and "://" not in args.scheduler:
        return f"--scheduler needs an address like tcp://HOST:8786, got {args.scheduler!r}"
    if args.out.exists() and not args.out.is_dir():
        return f"--out {args.out} exists and is not a folder"
    return None


def run(args: argparse.Namespace) -> int:
    """Run ``qpflip sweep`` with parsed options.

    Args:
        args: From the parser :func:`add_parser` registered.

    Returns:
        0 when the sweep completed; 1 when ``--require-success`` is not met. Usage errors exit
        2 through the parser; errors in the files raise.

    Raises:
        SystemExit: A usage error (exit 2), before anything runs.
        QpflipError: A book or stage file that does not load, an unwritable folder, an
            unreachable Dask scheduler (the ``qpflip`` command prints it and exits 2).
    """
    from qpflip.app import sweep, sweep_books
    from qpflip.app.progress import ProgressBar
    from qpflip.app.stage_file import load_stage_variants
    from qpflip.app.sweep_report import write_report
    from qpflip.control.stage_config import StageConfig
    from qpflip.errors import ConfigError

    parser: argparse.ArgumentParser = args.sweep_parser
    problem = _validate(args)
    if problem:
        parser.error(problem)
    if args.scheduler is not None:
        sweep.import_distributed()  # missing dask: say so before anything runs
    if args.random is not None:
        seed = 0 if args.seed is None else args.seed
        books, source = (
            sweep_books.sweep_random_books(args.random, seed),
            f"--random {args.random} --seed {seed}",
        )
    elif args.presets:
        books, source = sweep_books.preset_books(), "--presets"
    else:
        books, source = sweep_books.load_books_file(args.books), f"--books {args.books}"
    from qpflip.app.cli_args import load_robot

    robot = load_robot(args)  # checked (and named) here; the workers read its text from the tasks
    variants = load_stage_variants(args.stages) if args.stages else [("default", StageConfig())]
    try:
        config = sweep.SweepConfig(
            books=tuple(books),
            variants=tuple(variants),
            out=args.out,
            max_duration=args.max_duration,
            jobs=args.jobs or os.cpu_count() or 1,
            scheduler=args.scheduler,
            robot_file=robot.source if args.config is not None else None,
        )
    except ConfigError as exc:
        parser.error(str(exc))

    def say(msg: str) -> None:
        print(f"qpflip sweep: {msg}", file=sys.stderr, flush=True)

    say(
        f"{len(books)} book(s) x {len(variants)} variant(s) ({', '.join(n for n, _ in variants)}), "
        f"max_duration {args.max_duration:g} s, into {args.out}"
    )
    t0 = time.perf_counter()
    try:
        result = sweep.run_sweep(config, progress=ProgressBar("sweep", quiet=args.quiet), notify=say)
    except KeyboardInterrupt:
        say(f"the rows finished so far are in {config.csv_path}: rerun the same command to resume")
        raise
    elapsed = time.perf_counter() - t0
    rows = sweep.sweep_rows(result)
    notes = [
        f"Command: `qpflip sweep {source}"
        + (f" --stages {args.stages}" if args.stages else "")
        + (f" --config {args.config}" if args.config else "")
        + f" --max-duration {args.max_duration:g}`",
        f"Robot file: `{robot.source}`",
        f"Pairs: {result.total} ({result.skipped} from an earlier run, {result.ran} run now"
        + (f" in {elapsed:.1f} s" if result.ran else "")
        + ")",
    ]
    report = write_report(rows, args.out, notes=notes)
    print(
        f"{result.total} pairs: {result.ran} run in {elapsed:.1f} s, {result.skipped} skipped (already in "
        f"{result.csv_path})" + (f", {result.errors} raised an error" if result.errors else "")
    )
    for v in report.variants:
        print(v.headline())
    print(f"summary: {report.summary_path}")
    print("figures: " + ", ".join(str(f) for f in report.figures))
    print(f"rows: {result.csv_path}")
    if args.require_success is not None:
        short = [v for v in report.variants if not (v.success.n and v.success.value >= args.require_success)]
        for v in short:
            print(
                f"below --require-success {args.require_success:g}: {v.variant} "
                f"({v.success.k}/{v.success.n} feasible books succeeded)"
            )
        return 1 if short else 0
    return 0
