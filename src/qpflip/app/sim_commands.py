"""The simulated commands: ``qpflip demo``, ``sim``, ``table1`` (the paper's Table I) and ``table2``
(Table II), on :mod:`qpflip.app.episodes`."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from qpflip.app.figure_jobs import FigureJobs


def _progress(label: str, quiet: bool):
    """A progress callback on simulated seconds (tenths), and a function that ends the bar."""
    from qpflip.app.progress import ProgressBar

    bar = ProgressBar(label, quiet=quiet, upper_bound=True)
    last = [1]

    def update(done: float, total: float) -> None:
        last[0] = int(total * 10)
        bar(min(int(done * 10), last[0]), last[0])

    return update, bar.close


def _sim_episode(
    book,
    out: Path,
    stem: str,
    args: argparse.Namespace,
    robot,
    stage_config,
    label: str,
    shape_target=None,
    figures: FigureJobs | None = None,
):
    """One simulated episode with progress, written to ``out``. With ``shape_target`` (a
    :class:`~qpflip.app.episodes.Table2Row`) Shape Control runs with the camera to its target.

    ``figures`` draws the figures (:class:`~qpflip.app.figure_jobs.FigureJobs`, whose workers a
    command starts before its first episode); the returned paths then hold a future for each
    figure, which the command resolves (:func:`~qpflip.app.episodes.resolve_paths`) when it needs
    them, so that the next episode can run meanwhile. Without ``figures`` the figures are drawn
    here, by workers started now (:meth:`FigureJobs.auto`), and every path is a written file.
    """
    from qpflip.app.cli_args import stage_file_text
    from qpflip.app.csv_prefetch import CsvPrefetch
    from qpflip.app.episodes import resolve_paths, run_shape_episode, run_sim_episode, submit_episode_files
    from qpflip.backends.sim import SimConfig
    from qpflip.control.controller import ControllerConfig
    from qpflip.control.log import EpisodeLog

    if figures is None:
        with FigureJobs.auto(1 if shape_target is None else 2) as jobs:
            episode, paths = _sim_episode(
                book, out, stem, args, robot, stage_config, label, shape_target, figures=jobs
            )
            return episode, resolve_paths(paths)
    update, finish = _progress(label, args.quiet)
    log = EpisodeLog()
    if figures.parallel:  # the log's CSV text formatted by the workers as the episode runs
        prefetch = CsvPrefetch(log, figures)

        def progress(done: float, total: float) -> None:
            update(done, total)
            prefetch.poll()

    else:
        progress = update
    common = dict(
        robot=robot,
        sim_config=SimConfig(seed=args.seed),
        stage_config=stage_config,
        controller_config=ControllerConfig(max_duration=args.duration),
        progress=progress,
        log=log,
    )
    if shape_target is None:
        episode = run_sim_episode(book, **common)
    else:
        episode = run_shape_episode(shape_target, **common)
    finish()
    episode.summary["stage_file"] = stage_file_text(args)
    return episode, submit_episode_files(episode, out, stem, figures, shape=shape_target is not None)


def _exit_code(episode, ok: bool) -> int:
    """130 for an interrupted run (after its files are written), else 0 if ``ok``, else 1."""
    from qpflip.app.cli_args import EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK

    if episode.summary["outcome"] == "interrupted":
        print("interrupted (Ctrl-C): the files above hold what was recorded")
        return EXIT_INTERRUPTED
    return EXIT_OK if ok else EXIT_FAILED


def _write_table(
    out: Path,
    stem: str,
    title: str,
    header: list[str],
    rows: list[list[str]],
    csv_header: list[str] | None = None,
) -> None:
    """Write ``<stem>.md`` and ``<stem>.csv`` (``csv_header``, default ``header``) in ``out`` and
    print the Markdown table."""
    import csv

    from qpflip.app.timing import markdown_table

    table = markdown_table(header, rows)
    (out / f"{stem}.md").write_text(f"# {title}\n\n" + table + "\n")
    with (out / f"{stem}.csv").open("w", newline="") as fh:
        csv.writer(fh).writerows([csv_header or header, *rows])
    print(table)
    print(f"written: {out / (stem + '.md')}, {out / (stem + '.csv')}")


def _print_episode(episode, paths) -> None:
    from qpflip.app.run_files import episode_lines

    for line in episode_lines(episode.summary):
        print(line)
    print("  files: " + ", ".join(str(p) for p in paths.values()))


def _cmd_sim(args: argparse.Namespace) -> int:
    from qpflip.app.cli_args import load_robot, load_stages, output_folder
    from qpflip.sim.books import get_book

    book = get_book(args.book)  # unknown book -> error before any work
    robot, stages = load_robot(args), load_stages(args)
    with output_folder(args) as out:
        episode, paths = _sim_episode(book, out, book.name, args, robot, stages, book.name)
    _print_episode(episode, paths)
    s = episode.summary
    return _exit_code(episode, s["outcome"] == "done" and s["joint_limit_violations"] == 0)


def _cmd_table1(args: argparse.Namespace) -> int:
    from qpflip.app.cli_args import load_robot, load_stages, output_folder
    from qpflip.app.episodes import TABLE1_TOLERANCE, resolve_paths
    from qpflip.sim.books import BOOKS

    robot, stages = load_robot(args), load_stages(args)
    rows = []
    # One figure worker for the seven books: each book's figure is drawn while the next one runs.
    with output_folder(args) as out, FigureJobs.auto(1) as figures:
        pending = []
        for n, book in BOOKS.items():
            episode, paths = _sim_episode(
                book, out, book.name, args, robot, stages, f"book {n}/7", figures=figures
            )
            pending.append(paths)
            s = episode.summary
            if s["outcome"] == "interrupted":
                return _exit_code(episode, False)
            ok = bool(s["table1_pass"]) and s["joint_limit_violations"] == 0
            stages_seen = " -> ".join(dict.fromkeys(x for x in s["stages_reached"] if x != "stopping"))
            rows.append(
                [
                    book.name,
                    book.stiffness_class,
                    _fmt(s["paper_p_des_1"], ".0f"),
                    _fmt(s["p_des_1"], ".0f"),
                    _fmt(100 * s["p_des_1_error"], "+.1f"),
                    _fmt(s["p_des_effective"], ".0f"),
                    _fmt(100 * s["p_des_effective_error"], "+.1f"),
                    str(s.get("rub_trials")),
                    stages_seen,
                    str(s["joint_limit_violations"]),
                    "pass" if ok else "FAIL",
                ]
            )
        header = [
            "book",
            "stiffness",
            "paper 1P_des",
            "found 1P_des (end of Rub)",
            "error %",
            "P_des when rubbing turned effective",
            "error %",
            "rub trials",
            "stages",
            "limit violations",
            f"1P_des within +-{100 * TABLE1_TOLERANCE:.0f} %",
        ]
        csv_header = [
            "book",
            "stiffness",
            "paper_p_des_1",
            "found_p_des_1",
            "error_pct",
            "p_des_effective",
            "effective_error_pct",
            "rub_trials",
            "stages",
            "joint_limit_violations",
            "pass",
        ]
        for paths in pending:  # every figure written (a worker's error is raised here)
            resolve_paths(paths)
        _write_table(out, "table1", "Table I in simulation", header, rows, csv_header)
    return 0 if all(r[-1] == "pass" for r in rows) else 1


def _fmt(value, spec: str) -> str:
    """A number in ``spec``, or "-" for a missing one (None or NaN)."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return format(value, spec)


def _cmd_table2(args: argparse.Namespace) -> int:
    from qpflip.app.cli_args import load_robot, load_stages, output_folder
    from qpflip.app.episodes import REACH_LIMIT_S, TABLE2_ROWS, resolve_paths
    from qpflip.sim.books import get_book

    robot, stages = load_robot(args), load_stages(args)
    header = [
        "book",
        "stiffness",
        "1P_des found",
        "target (Theta, X_c)",
        "final Theta",
        "final X_c",
        "E_Theta [deg]",
        "E_X_c [px]",
        f"reached [s] (<= {REACH_LIMIT_S:g})",
        "limit violations",
        "pass",
    ]
    rows, done = [], []
    # Two figure workers for the command: a row's two figures are drawn while the next row runs.
    with output_folder(args) as out, FigureJobs.auto(2) as figures:
        for k, row in enumerate(TABLE2_ROWS, 1):
            book = get_book(row.book)
            episode, paths = _sim_episode(
                row.book,
                out,
                f"table2_{book.name}",
                args,
                robot,
                stages,
                f"row {k}/{len(TABLE2_ROWS)} {book.name}",
                shape_target=row,
                figures=figures,
            )
            s, sh = episode.summary, episode.summary["shape"]
            if s["outcome"] == "interrupted":
                return _exit_code(episode, False)
            ok = sh["pass"] and s["joint_limit_violations"] == 0 and s["outcome"] == "done"
            rows.append(
                [
                    book.name,
                    book.stiffness_class,
                    _fmt(s["p_des_1"], ".0f"),
                    f"({row.theta_des:g}, {row.x_c_des:g})",
                    _fmt(sh.get("final_theta"), ".2f"),
                    _fmt(sh.get("final_x_c"), ".1f"),
                    _fmt(sh["final_e_theta"], "+.2f"),
                    _fmt(sh["final_e_x_c"], "+.1f"),
                    _fmt(sh["reached_s"], ".1f"),
                    str(s["joint_limit_violations"]),
                    "pass" if ok else "FAIL",
                ]
            )
            done.append((book.name, s, paths))
        for name, s, paths in done:  # once its figures are written
            written = resolve_paths(paths)
            files = ", ".join(str(p) for p in written.values())
            print(f"  {name}: {s['outcome']} - {s['reason']}; files: {files}")
        _write_table(out, "table2", "Table II in simulation", header, rows)
    return 0 if all(r[-1] == "pass" for r in rows) else 1


def _cmd_demo(args: argparse.Namespace) -> int:
    from qpflip.app.cli_args import load_robot, load_stages, output_folder
    from qpflip.app.episodes import TABLE2_ROWS, Table2Row
    from qpflip.sim.books import get_book

    book = get_book(args.book)
    robot, stages = load_robot(args), load_stages(args)
    # Shape Control towards the Table II target of the book's stiffness class (low: row 1,
    # medium: row 2); a high-stiffness book has none in the paper, so its page is held.
    targets = {get_book(r.book).stiffness_class: r for r in TABLE2_ROWS}
    target = None if args.no_camera else targets.get(book.stiffness_class)
    if target is not None:
        target = Table2Row(args.book, target.theta_des, target.x_c_des)
    with output_folder(args) as out:
        episode, paths = _sim_episode(book, out, "demo", args, robot, stages, "demo", shape_target=target)
    _print_episode(episode, paths)
    s = episode.summary
    shape_ok = bool(s["shape"]["pass"]) if "shape" in s else True  # printed with the episode
    safe = s["joint_limit_violations"] == 0 and s["max_p_s"] is not None and s["max_p_s"] <= s["p_max"]
    print("safe run: zero joint-limit violations, P_s within P_max" if safe else "UNSAFE run")
    done = s["outcome"] == "done"
    if not done:
        print(f"the run did not reach Done: {s['outcome']} - {s['reason']}")
    return _exit_code(episode, safe and done and shape_ok)


def _add_sim_options(parser: argparse.ArgumentParser, out: str, duration_help: str) -> None:
    """The options every simulated command shares: robot and stage files, output folder,
    duration, seed, quiet."""
    from qpflip.app.cli_args import (
        POSITIVE,
        SEED,
        add_config_option,
        add_output_options,
        add_quiet_option,
        add_stages_option,
    )

    add_config_option(parser)
    add_stages_option(parser)
    add_output_options(parser, out)
    parser.add_argument("--duration", type=POSITIVE, default=250.0, metavar="S", help=duration_help)
    parser.add_argument("--seed", type=SEED, default=0, help="random seed, an integer >= 0 (default 0)")
    add_quiet_option(parser)


def _add_p_des_0(parser: argparse.ArgumentParser) -> None:
    from qpflip.app.cli_args import POSITIVE

    parser.add_argument(
        "--p-des-0",
        type=POSITIVE,
        default=None,
        metavar="COUNTS",
        help="initial press force 0P_des [counts] (default: the stage file's, else 1000)",
    )


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``demo``, ``sim``, ``table1`` and ``table2``."""
    from qpflip.app.cli_args import EXIT_CODES

    demo = sub.add_parser(
        "demo",
        help="the main job: one simulated book through all four stages",
        description="Simulate book 1 through Press, Rub (adaptive press force, Return "
        "between trials), Up and Shape Control (camera, eq. 7-9, to the book's "
        "Table II target); writes the log, summary and figures. Exit 0 when the "
        "run reached Done safely (no joint-limit violation, P_s within P_max) and "
        "Shape Control reached its target.",
        epilog=EXIT_CODES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    demo.add_argument("--book", default="1", help="book 1..7 (default 1)")
    demo.add_argument(
        "--no-camera",
        action="store_true",
        help="hold the page in Shape Control instead of shaping it (no camera frames)",
    )
    _add_p_des_0(demo)
    _add_sim_options(demo, "runs/demo", "longest simulated time [s] (default 250)")
    demo.set_defaults(func=_cmd_demo)

    sim = sub.add_parser(
        "sim",
        help="simulate one book of Table I",
        description="One simulated episode of book N: log (CSV), events and summary (JSON), "
        "and the paper's Fig. 4.2 analogue (PNG). Exit 0 when it reached Done with no "
        "joint-limit violation.",
        epilog=EXIT_CODES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sim.add_argument("--book", required=True, help="book 1..7 (paper Table I)")
    _add_p_des_0(sim)
    _add_sim_options(sim, "runs/sim", "longest simulated time [s] (default 250)")
    sim.set_defaults(func=_cmd_sim)

    table1 = sub.add_parser(
        "table1",
        help="the paper's Table I in simulation: all seven books",
        description="Run the seven books and write the Table I analogue (paper value, found "
        "value, trials, pass/fail) as Markdown and CSV. Exit 0 when every row passes.",
        epilog=EXIT_CODES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _add_p_des_0(table1)
    _add_sim_options(
        table1, "runs/table1", "longest simulated time per book [s] (default 250; book 7 needs ~130)"
    )
    table1.set_defaults(func=_cmd_table1)

    table2 = sub.add_parser(
        "table2",
        help="the paper's Table II in simulation: shape control to both targets",
        description="Run both Table II rows (book 1 -> (183.198 deg, 780 px), book 3 -> "
        "(215.0 deg, 979 px)) through all four stages with the simulated camera; "
        "write the table (Markdown, CSV) and a Fig. 5.1 analogue per row. Exit 0 "
        "when both targets are reached within 15 s and held, with no limit "
        "violation.",
        epilog=EXIT_CODES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _add_p_des_0(table2)
    _add_sim_options(table2, "runs/table2", "longest simulated time per row [s] (default 250)")
    table2.set_defaults(func=_cmd_table2)
