"""Recorded runs read back: ``qpflip summary RUN_DIR`` (outcome and key figures) and ``qpflip plot
RUN_DIR`` (the figures re-drawn from the CSV and JSON), for any folder that ``sim``, ``demo``,
``table1``, ``table2`` or ``run`` wrote (docs/log_format.md).

A run in a folder is a ``<name>_summary.json`` with its ``<name>.csv`` (and ``<name>_events.json``);
a folder may hold several (``table1`` writes seven).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
from pathlib import Path
from typing import Any

from qpflip.control.log import COLUMNS, EpisodeLog
from qpflip.errors import ConfigError

SUMMARY_SUFFIX = "_summary.json"


def find_runs(folder: str | Path) -> list[str]:
    """The names (stems) of the runs recorded in ``folder``, sorted.

    Raises:
        ConfigError: ``folder`` is not a folder, or holds no run.
    """
    p = Path(folder)
    if not p.is_dir():
        raise ConfigError(f"run folder {str(p)!r} is not a folder")
    stems = sorted(f.name[: -len(SUMMARY_SUFFIX)] for f in p.glob(f"*{SUMMARY_SUFFIX}"))
    if not stems:
        raise ConfigError(
            f"{str(p)!r} holds no recorded run (no <name>{SUMMARY_SUFFIX}): give the --out folder of "
            "qpflip sim, demo, table1, table2 or run"
        )
    return stems


def read_summary(folder: str | Path, stem: str) -> dict[str, Any]:
    """The summary JSON of one run.

    Raises:
        ConfigError: it is not valid JSON or not an object.
    """
    path = Path(folder) / f"{stem}{SUMMARY_SUFFIX}"
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ConfigError(f"cannot read {path}: {exc}") from None
    if not isinstance(data, dict) or "outcome" not in data:
        raise ConfigError(f"{path} is not a qpflip run summary (no 'outcome')")
    return data


def _cell(text: str) -> Any:
    if text == "":
        return None
    try:
        return float(text)
    except ValueError:
        return text


def read_log(folder: str | Path, stem: str) -> EpisodeLog:
    """A run's log (CSV rows, events, summary) as an :class:`EpisodeLog`.

    Raises:
        ConfigError: the CSV is missing or its header is not qpflip's.
    """
    folder = Path(folder)
    path = folder / f"{stem}.csv"
    try:
        with path.open(newline="") as fh:
            reader = csv.reader(fh)
            header = next(reader, [])
            if tuple(header) != COLUMNS:
                raise ConfigError(
                    f"{path}: not a qpflip log (its header is not the columns of docs/log_format.md)"
                )
            rows = [tuple(_cell(c) for c in row) for row in reader]
    except OSError as exc:
        raise ConfigError(f"cannot read the log of run {stem!r}: {exc.strerror or exc} ({path})") from None
    events_path = folder / f"{stem}_events.json"
    events = json.loads(events_path.read_text()) if events_path.is_file() else []
    return EpisodeLog(rows=rows, events=events, summary=read_summary(folder, stem))


def _num(value: Any, spec: str, unit: str = "") -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    return format(value, spec) + unit


def _pct(fraction: Any) -> str:
    return _num(None if fraction is None else 100 * fraction, "+.1f", " %")


def episode_lines(s: dict[str, Any]) -> list[str]:
    """The outcome and key figures of a run's summary, as printed by the commands and ``qpflip
    summary`` (missing values, null in the JSON, print as n/a)."""
    name = f"{s['book']} ({s.get('stiffness_class')})" if "book" in s else "rig run"
    lines = [f"{name}: {s.get('outcome')} - {s.get('reason')}"]
    if s.get("stages_reached"):
        lines.append(f"  stages: {' -> '.join(s['stages_reached'])}; rub trials: {s.get('rub_trials')}")
    elif s.get("last_stage"):
        lines.append(f"  last stage: {s['last_stage']}; rub trials: {s.get('rub_trials')}")
    if "paper_p_des_1" in s:
        err, eff_err = _pct(s.get("p_des_1_error")), _pct(s.get("p_des_effective_error"))
        paper, p1, p3 = (_num(s.get(k), ".0f") for k in ("paper_p_des_1", "p_des_1", "p_des_3"))
        lines.append(f"  1P_des found: {p1} counts (paper: {paper}, error {err}); 3P_des: {p3}")
        lines.append(
            f"  P_des when rubbing turned effective: {_num(s.get('p_des_effective'), '.0f')} ({eff_err}); "
            f"0P_des at the start: {_num(s.get('p_des_0'), '.0f')}"
        )
    elif "p_des_1" in s:
        p0, p1, p3 = (_num(s.get(k), ".0f") for k in ("p_des_0", "p_des_1", "p_des_3"))
        lines.append(f"  0P_des at the start: {p0}; 1P_des: {p1}; 3P_des: {p3}")
    if "joint_limit_violations" in s:
        lines.append(
            f"  joint-limit violations: {s['joint_limit_violations']}; "
            f"max P_s {_num(s.get('max_p_s'), '.0f')} (P_max {_num(s.get('p_max'), '.0f')})"
        )
    rtf = s.get("real_time_factor")
    rows = s.get("log_rows", s.get("cycles"))
    lines.append(
        f"  {_num(s.get('duration_s'), '.1f')} s in {s.get('cycles')} control cycles "
        f"(+{s.get('settle_rows', 0)} to bring the arm to rest = {rows} log rows), "
        f"{_num(s.get('wall_time_s'), '.1f')} s wall time"
        + (f" ({_num(rtf, '.0f')}x real time)" if rtf is not None else "")
    )
    sh = s.get("shape")
    if isinstance(sh, dict):
        if sh.get("frames"):
            lines.append(
                f"  Shape Control to ({sh['theta_des']:g} deg, {sh['x_c_des']:g} px): final "
                f"({_num(sh.get('final_theta'), '.2f')}, {_num(sh.get('final_x_c'), '.1f')}), reached at "
                f"{_num(sh.get('reached_s'), '.1f', ' s')}: {'pass' if sh.get('pass') else 'FAIL'}"
            )
        else:
            lines.append("  Shape Control: did not run (no camera frame in Shape Control)")
    lines.append(
        f"  robot file: {s.get('robot_file')}; stage file: {s.get('stage_file') or 'none (defaults)'}"
    )
    return lines


def _cmd_summary(args: argparse.Namespace) -> int:
    for stem in find_runs(args.run_dir):
        s = read_summary(args.run_dir, stem)
        print(f"{Path(args.run_dir) / stem}:")
        for line in episode_lines(s):
            print("  " + line)
    return 0


def _cmd_plot(args: argparse.Namespace) -> int:
    from qpflip.app.episodes import episode_title, plot_shape_figure
    from qpflip.app.plots import plot_first_three_stages
    from qpflip.control.log import check_output_dir

    stems = find_runs(args.run_dir)
    logs = {stem: read_log(args.run_dir, stem) for stem in stems}  # every file read before writing
    out = check_output_dir(args.out if args.out is not None else args.run_dir)
    for stem, log in logs.items():
        s = log.summary
        written = [plot_first_three_stages(log, out / f"{stem}.png", title=episode_title(s))]
        sh = s.get("shape")
        if isinstance(sh, dict) and sh.get("frames"):
            written.append(plot_shape_figure(log, sh, out / f"{stem}_shape.png", s.get("book", stem)))
        print(f"{stem}: " + ", ".join(str(p) for p in written))
    return 0


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``summary`` and ``plot``."""
    summary = sub.add_parser(
        "summary",
        help="print a recorded run's outcome and key figures",
        description="Print the outcome and key figures of every run recorded in RUN_DIR (the --out "
        "folder of sim, demo, table1, table2 or run), from its <name>_summary.json.",
    )
    summary.add_argument("run_dir", type=Path, metavar="RUN_DIR")
    summary.set_defaults(func=_cmd_summary)

    plot = sub.add_parser(
        "plot",
        help="re-draw a recorded run's figures from its CSV and JSON",
        description="Re-draw the Fig. 4.2 analogue of every run in RUN_DIR (and the Fig. 5.1 analogue "
        "where Shape Control ran; the camera frame is not in the log, so that panel says so) "
        "from <name>.csv and <name>_summary.json.",
    )
    plot.add_argument("run_dir", type=Path, metavar="RUN_DIR")
    plot.add_argument(
        "--out", type=Path, default=None, metavar="DIR", help="write the figures here (default: RUN_DIR)"
    )
    plot.set_defaults(func=_cmd_plot)
