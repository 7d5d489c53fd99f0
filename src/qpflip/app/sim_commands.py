"""The simulated commands: ``qpflip demo``, ``sim``, ``table1`` (the paper's Table I) and ``table2``
(Table II), on :mod:`qpflip.app.episodes`."""

from __future__ import annotations

import argparse
import math
from pathlib import Path


def _progress(label: str):
    """A progress callback on simulated seconds (tenths), and a function that closes the bar."""
    from qpflip.app.progress import ProgressBar

    bar = ProgressBar(label)
    last = [1]

    def update(done: float, total: float) -> None:
        last[0] = int(total * 10)
        bar(min(int(done * 10), last[0]), last[0])

    return update, lambda: bar(last[0], last[0])


def _sim_episode(
    book,
    out: Path,
    stem: str,
    duration: float,
    seed: int,
    label: str,
    p_des_0: float | None = None,
    shape_target=None,
):
    """One simulated episode with a progress bar, written to ``out``. With ``shape_target`` (a
    :class:`~qpflip.app.episodes.Table2Row`) Shape Control runs with the camera to its target."""
    from dataclasses import replace

    from qpflip.app.episodes import run_shape_episode, run_sim_episode, write_episode, write_shape_episode
    from qpflip.backends.sim import SimConfig
    from qpflip.control.controller import ControllerConfig
    from qpflip.control.stage_config import StageConfig

    stage_config = StageConfig() if p_des_0 is None else replace(StageConfig(), p_des_0=p_des_0)
    update, finish = _progress(label)
    common = dict(
        sim_config=SimConfig(seed=seed),
        stage_config=stage_config,
        controller_config=ControllerConfig(max_duration=duration),
        progress=update,
    )
    if shape_target is None:
        episode = run_sim_episode(book, **common)
    else:
        episode = run_shape_episode(shape_target, **common)
    finish()
    write = write_episode if shape_target is None else write_shape_episode
    return episode, write(episode, out, stem)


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
    s = episode.summary
    print(f"{s['book']} ({s['stiffness_class']}): {s['outcome']} - {s['reason']}")
    print(f"  stages: {' -> '.join(s['stages_reached'])}; rub trials: {s.get('rub_trials')}")
    print(
        f"  1P_des found: {s.get('p_des_1')} counts (paper: {s['paper_p_des_1']}, "
        f"error {100 * s['p_des_1_error']:+.1f} %); 3P_des: {s.get('p_des_3')}"
    )
    effective, effective_error = s["p_des_effective"], 100 * s["p_des_effective_error"]
    print(f"  P_des when rubbing turned effective: {effective} ({effective_error:+.1f} %)")
    print(
        f"  joint-limit violations: {s['joint_limit_violations']}; "
        f"max P_s {s['max_p_s']:.0f} (P_max {s['p_max']:.0f})"
    )
    print(
        f"  {s['duration_s']:.1f} s simulated in {s['wall_time_s']:.1f} s "
        f"({s['real_time_factor']:.0f}x real time)"
    )
    print("  files: " + ", ".join(str(p) for p in paths.values()))


def _cmd_sim(args: argparse.Namespace) -> int:
    from qpflip.control.log import check_output_dir
    from qpflip.sim.books import get_book

    book = get_book(args.book)  # unknown book -> error before any work
    out = check_output_dir(args.out)
    episode, paths = _sim_episode(
        book, out, f"{book.name}", args.duration, args.seed, book.name, args.p_des_0
    )
    _print_episode(episode, paths)
    return 0 if episode.summary["joint_limit_violations"] == 0 else 1


def _cmd_table1(args: argparse.Namespace) -> int:
    from qpflip.app.episodes import TABLE1_TOLERANCE
    from qpflip.control.log import check_output_dir
    from qpflip.sim.books import BOOKS

    out = check_output_dir(args.out)
    rows = []
    for n, book in BOOKS.items():
        episode, _ = _sim_episode(book, out, book.name, args.duration, args.seed, f"book {n}/7")
        s = episode.summary
        err = 100 * s["p_des_1_error"]
        ok = bool(s["table1_pass"]) and s["joint_limit_violations"] == 0
        stages = " -> ".join(dict.fromkeys(x for x in s["stages_reached"] if x != "stopping"))
        rows.append(
            [
                book.name,
                book.stiffness_class,
                f"{s['paper_p_des_1']:.0f}",
                f"{s['p_des_1']:.0f}",
                f"{err:+.1f}",
                f"{s['p_des_effective']:.0f}",
                f"{100 * s['p_des_effective_error']:+.1f}",
                str(s.get("rub_trials")),
                stages,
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
    _write_table(out, "table1", "Table I in simulation", header, rows, csv_header)
    return 0 if all(r[-1] == "pass" for r in rows) else 1


def _cmd_table2(args: argparse.Namespace) -> int:
    from qpflip.app.episodes import REACH_LIMIT_S, TABLE2_ROWS
    from qpflip.control.log import check_output_dir
    from qpflip.sim.books import get_book

    out = check_output_dir(args.out)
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
    rows = []
    for k, row in enumerate(TABLE2_ROWS, 1):
        book = get_book(row.book)
        episode, paths = _sim_episode(
            row.book,
            out,
            f"table2_{book.name}",
            args.duration,
            args.seed,
            f"row {k}/{len(TABLE2_ROWS)} {book.name}",
            shape_target=row,
        )
        s, sh = episode.summary, episode.summary["shape"]
        ok = sh["pass"] and s["joint_limit_violations"] == 0 and s["outcome"] == "done"
        rows.append(
            [
                book.name,
                book.stiffness_class,
                f"{s['p_des_1']:.0f}",
                f"({row.theta_des:g}, {row.x_c_des:g})",
                f"{sh.get('final_theta', math.nan):.2f}",
                f"{sh.get('final_x_c', math.nan):.1f}",
                f"{sh['final_e_theta']:+.2f}",
                f"{sh['final_e_x_c']:+.1f}",
                f"{sh['reached_s']:.1f}",
                str(s["joint_limit_violations"]),
                "pass" if ok else "FAIL",
            ]
        )
        print(
            f"  {book.name}: {s['outcome']} - {s['reason']}; "
            f"files: {', '.join(str(p) for p in paths.values())}"
        )
    _write_table(out, "table2", "Table II in simulation", header, rows)
    return 0 if all(r[-1] == "pass" for r in rows) else 1


def _cmd_demo(args: argparse.Namespace) -> int:
    from qpflip.app.episodes import TABLE2_ROWS, Table2Row
    from qpflip.control.log import check_output_dir
    from qpflip.sim.books import get_book

    book = get_book(args.book)
    out = check_output_dir(args.out)
    # Shape Control towards the Table II target of the book's stiffness class (low: row 1,
    # medium: row 2); a high-stiffness book has none in the paper, so its page is held.
    targets = {get_book(r.book).stiffness_class: r for r in TABLE2_ROWS}
    target = None if args.no_camera else targets.get(book.stiffness_class)
    if target is not None:
        target = Table2Row(args.book, target.theta_des, target.x_c_des)
    episode, paths = _sim_episode(
        book, out, "demo", args.duration, args.seed, "demo", args.p_des_0, shape_target=target
    )
    _print_episode(episode, paths)
    s = episode.summary
    if "shape" in s:
        sh = s["shape"]
        print(
            f"  Shape Control to ({sh['theta_des']:g} deg, {sh['x_c_des']:g} px): final "
            f"({sh.get('final_theta', math.nan):.2f}, {sh.get('final_x_c', math.nan):.1f}), reached "
            f"at {sh['reached_s']:.1f} s: {'pass' if sh['pass'] else 'FAIL'}"
        )
    safe = s["joint_limit_violations"] == 0 and s["max_p_s"] <= s["p_max"]
    print("safe run: zero joint-limit violations, P_s within P_max" if safe else "UNSAFE run")
    return 0 if safe else 1


def _add_sim_options(parser: argparse.ArgumentParser, out: str, duration_help: str) -> None:
    """The options every simulated command shares: output folder, duration, seed."""
    parser.add_argument("--out", type=Path, default=Path(out), help=f"output folder (default {out})")
    parser.add_argument("--duration", type=float, default=250.0, help=duration_help)
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``demo``, ``sim``, ``table1`` and ``table2``."""
    demo = sub.add_parser(
        "demo",
        help="the main job: one simulated book through all four stages",
        description="Simulate book 1 through Press, Rub (adaptive press force, Return "
        "between trials), Up and Shape Control (camera, eq. 7-9, to the book's "
        "Table II target); writes the log, summary and figures. Exit 0 when the "
        "run was safe.",
    )
    demo.add_argument("--book", default="1", help="book 1..7 (default 1)")
    demo.add_argument(
        "--no-camera",
        action="store_true",
        help="hold the page in Shape Control instead of shaping it (no camera frames)",
    )
    demo.add_argument(
        "--p-des-0", type=float, default=None, help="initial press force 0P_des [counts] (default 1000)"
    )
    _add_sim_options(demo, "runs/demo", "longest simulated time [s] (default 250)")
    demo.set_defaults(func=_cmd_demo)

    sim = sub.add_parser(
        "sim",
        help="simulate one book of Table I",
        description="One simulated episode of book N: log (CSV), events and summary (JSON), "
        "and the paper's Fig. 4.2 analogue (PNG).",
    )
    sim.add_argument("--book", required=True, help="book 1..7 (paper Table I)")
    _add_sim_options(sim, "runs/sim", "longest simulated time [s] (default 250)")
    sim.add_argument(
        "--p-des-0", type=float, default=None, help="initial press force 0P_des [counts] (default 1000)"
    )
    sim.set_defaults(func=_cmd_sim)

    table1 = sub.add_parser(
        "table1",
        help="the paper's Table I in simulation: all seven books",
        description="Run the seven books and write the Table I analogue (paper value, found "
        "value, trials, pass/fail) as Markdown and CSV.",
    )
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
    )
    _add_sim_options(table2, "runs/table2", "longest simulated time per row [s] (default 250)")
    table2.set_defaults(func=_cmd_table2)
