"""Real-time factor of whole simulated episodes at the 125 Hz servo, no camera (issue 15).

Run: ``python benchmarks/episode_rtf.py [--books 1,3,5] [--duration 90] [--baseline-path
/path/to/other/src --rounds 3] [--components]``.

For each book, one full episode (tare, Press, Rub with adaptive restarts, Up, ...) through the
real controller, QP servo, stage machine and the simulated rig; reports simulated time / wall
time, and the per-cycle wall time (median, p99, max, cycles over the 8 ms period), measured
around each ``Controller`` cycle. The wall time covers the whole episode (set-up of the rig,
tare, cycles, settling, the log rows and the summary). Two one-time, process-wide costs are
measured and reported apart, before the episodes, so that the first book is not charged for
them: loading the robot model, and building the page model's elastica tables
(``qpflip.sim.elastica``, cached for the life of the process; a single ``qpflip sim`` run pays
them once, on top of its episode).

``--baseline-path`` times another checkout of the package (its ``src`` folder, e.g. the code
before a change) in the same run: each round runs the books once with this checkout's code and
once with the other's, each in a fresh subprocess (``PYTHONPATH`` set to that ``src``), the
order alternating between rounds (A B, B A, A B, ...), so that both see the same machine load
(this machine's speed drifts up to 2x within minutes). The table gives every round's figures and
the ratio of each pair (after / before for the real-time factor, before / after for times),
then the medians over the rounds. ``--components`` adds, per book, the mean time per cycle of
the page model step, the pad frame, the sim's pad pose (forward kinematics) and the servo step
(wrapped calls: a few tenths of a microsecond each are added to the cycle). Nothing is asserted.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

_HERE = Path(__file__).resolve()
_OWN_SRC = _HERE.parents[1] / "src"


def _worker(books: list[str], duration: float, components: bool) -> dict:
    """Run the episodes in this process (with whatever ``qpflip`` is importable) and return the
    figures as plain data."""
    import numpy as np

    import qpflip
    from qpflip.app.episodes import run_sim_episode
    from qpflip.config import load_robot_config
    from qpflip.control.controller import Controller, ControllerConfig
    from qpflip.servo.robot import FingerRobot
    from qpflip.sim.elastica import cantilever_table, hump_table

    robot = load_robot_config()
    t0 = time.perf_counter()
    kin = FingerRobot(robot)
    startup = time.perf_counter() - t0
    t0 = time.perf_counter()
    cantilever_table(), hump_table()  # process-wide caches the first episode would otherwise build
    tables = time.perf_counter() - t0
    cycle_ns: list[int] = []
    parts: dict[str, list[int]] = {}
    patched: list[tuple[type, str, object]] = []

    def wrap(cls: type, name: str, key: str, record: list[int]) -> None:
        original = getattr(cls, name)

        def timed(*args, **kwargs):
            t = time.perf_counter_ns()
            try:
                return original(*args, **kwargs)
            finally:
                record.append(time.perf_counter_ns() - t)

        patched.append((cls, name, original))
        setattr(cls, name, timed)

    wrap(Controller, "_cycle", "cycle", cycle_ns)  # instrument the cycle for this script only
    if components:
        from qpflip.backends.sim import SimBackend
        from qpflip.servo.qp import QPServo
        from qpflip.sim.page import PageModel
        from qpflip.sim.taxels import TaxelModel

        for cls, name, key in (
            (PageModel, "step", "page_step"),
            (TaxelModel, "frame", "pad_frame"),
            (SimBackend, "pad_pose", "pad_pose"),
            (QPServo, "step", "servo_step"),
        ):
            parts[key] = []
            wrap(cls, name, key, parts[key])
    rows = []
    try:
        for b in books:
            cycle_ns.clear()
            for v in parts.values():
                v.clear()
            t_ep = time.perf_counter()
            ep = run_sim_episode(
                b, robot=robot, kinematics=kin, controller_config=ControllerConfig(max_duration=duration)
            )
            _ = ep.log.rows  # the per-cycle log rows (built during the run, or after it): count them
            wall = time.perf_counter() - t_ep
            s = ep.summary
            c = np.array(cycle_ns) * 1e-3  # [us]
            row = {
                "book": ep.book.name,
                "outcome": s["outcome"],
                "sim_s": s["duration_s"],
                "wall_s": wall,
                "rtf": s["duration_s"] / wall,
                "cycles": len(c),
                "median_us": float(np.median(c)),
                "p99_us": float(np.percentile(c, 99)),
                "max_us": float(c.max()),
                "over_8ms": int((c > robot.period * 1e6).sum()),
            }
            for key, v in parts.items():
                row[key + "_us"] = float(np.sum(v)) * 1e-3 / max(len(c), 1)  # mean per control cycle
            rows.append(row)
    finally:
        for cls, name, original in reversed(patched):
            setattr(cls, name, original)
    return {
        "package": str(Path(qpflip.__file__).parent),
        "period_s": robot.period,
        "model_load_s": startup,
        "tables_s": tables,
        "rows": rows,
    }


def _run_subprocess(src: Path, books: list[str], duration: float, components: bool) -> dict:
    env = dict(os.environ, PYTHONPATH=str(src))
    cmd = [sys.executable, str(_HERE), "--worker", "--books", ",".join(books), "--duration", str(duration)]
    if components:
        cmd.append("--components")
    out = subprocess.run(cmd, env=env, check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def _table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def _cells(r: dict, components: bool) -> list[str]:
    cells = [
        r["outcome"],
        f"{r['sim_s']:.1f}",
        f"{r['wall_s']:.2f}",
        f"{r['rtf']:.1f}x",
        f"{r['median_us']:.0f}",
        f"{r['p99_us']:.0f}",
        f"{r['max_us']:.0f}",
        str(r["over_8ms"]),
    ]
    if components:
        cells += [f"{r[k]:.1f}" for k in ("page_step_us", "pad_frame_us", "pad_pose_us", "servo_step_us")]
    return cells


_HEADER = [
    "outcome",
    "sim s",
    "wall s",
    "real-time factor",
    "cycle median us",
    "cycle p99 us",
    "cycle max us",
    "cycles > 8 ms",
]
_PARTS = ["page step us/cycle", "pad frame us/cycle", "pad pose us/cycle", "servo step us/cycle"]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--books", default="1,3,5", help="comma-separated books (default 1,3,5)")
    parser.add_argument("--duration", type=float, default=90.0, help="longest simulated time [s]")
    parser.add_argument(
        "--baseline-path", type=Path, default=None, help="src folder of the code to compare against"
    )
    parser.add_argument("--rounds", type=int, default=3, help="alternated rounds with --baseline-path")
    parser.add_argument("--components", action="store_true", help="add per-component times per cycle")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    books = [x for x in args.books.split(",") if x]
    if args.worker:
        print(json.dumps(_worker(books, args.duration, args.components)))
        return 0
    header = _HEADER + (_PARTS if args.components else [])
    if args.baseline_path is None:
        res = _worker(books, args.duration, args.components)
        print(
            f"Whole simulated episodes at {1 / res['period_s']:.0f} Hz, {res['package']} (once per process, "
            f"not in the rows: model load {res['model_load_s']:.2f} s, elastica tables {res['tables_s']:.2f} s)\n"
        )
        print(_table(["book", *header], [[r["book"], *_cells(r, args.components)] for r in res["rows"]]))
        return 0
    before_src = args.baseline_path.resolve()
    runs: list[tuple[dict, dict]] = []  # (before, after) per round
    for k in range(args.rounds):
        order = ("after", "before") if k % 2 == 0 else ("before", "after")
        got = {}
        for which in order:
            got[which] = _run_subprocess(
                _OWN_SRC if which == "after" else before_src, books, args.duration, args.components
            )
        runs.append((got["before"], got["after"]))
    print(
        f"Whole simulated episodes at {1 / runs[0][1]['period_s']:.0f} Hz, no camera: before = {before_src}, "
        f"after = {_OWN_SRC}; {args.rounds} rounds, each a fresh process per code, order alternating "
        f"(round 1: after first)\n"
    )
    for k, (b, a) in enumerate(runs, 1):
        print(
            f"round {k}: one-time costs before / after: model load {b['model_load_s']:.2f} / "
            f"{a['model_load_s']:.2f} s, elastica tables {b['tables_s']:.2f} / {a['tables_s']:.2f} s"
        )
    print()
    rows = []
    for i, book in enumerate(books):
        for k, (b, a) in enumerate(runs, 1):
            rb, ra = b["rows"][i], a["rows"][i]
            rows.append([f"{rb['book']} r{k}", "before", *_cells(rb, args.components)])
            rows.append([f"{ra['book']} r{k}", "after", *_cells(ra, args.components)])
            rows.append(
                [
                    f"{ra['book']} r{k}",
                    "ratio",
                    "same" if ra["outcome"] == rb["outcome"] else "DIFFERENT",
                    "",
                    f"{rb['wall_s'] / ra['wall_s']:.2f}",
                    f"{ra['rtf'] / rb['rtf']:.2f}",
                    f"{rb['median_us'] / ra['median_us']:.2f}",
                    f"{rb['p99_us'] / ra['p99_us']:.2f}",
                    f"{rb['max_us'] / ra['max_us']:.2f}",
                    "",
                    *(
                        [f"{rb[k2] / ra[k2]:.2f}" for k2 in ("page_step_us", "pad_frame_us", "pad_pose_us", "servo_step_us")]
                        if args.components
                        else []
                    ),
                ]
            )
    print(_table(["book, round", "code", *header], rows))
    print("\nMedians over the rounds (ratio = median of the per-round ratios):\n")
    summary = []
    for i, book in enumerate(books):
        name = runs[0][0]["rows"][i]["book"]
        for which, idx in (("before", 0), ("after", 1)):
            rs = [run[idx]["rows"][i] for run in runs]
            summary.append(
                [
                    name,
                    which,
                    f"{statistics.median(r['rtf'] for r in rs):.1f}x",
                    f"{statistics.median(r['median_us'] for r in rs):.0f}",
                    f"{statistics.median(r['p99_us'] for r in rs):.0f}",
                    f"{max(r['max_us'] for r in rs):.0f}",
                    str(sum(r["over_8ms"] for r in rs)),
                ]
            )
        ratio_rtf = statistics.median(run[1]["rows"][i]["rtf"] / run[0]["rows"][i]["rtf"] for run in runs)
        ratio_med = statistics.median(
            run[0]["rows"][i]["median_us"] / run[1]["rows"][i]["median_us"] for run in runs
        )
        ratio_p99 = statistics.median(run[0]["rows"][i]["p99_us"] / run[1]["rows"][i]["p99_us"] for run in runs)
        summary.append([name, "ratio", f"{ratio_rtf:.2f}", f"{ratio_med:.2f}", f"{ratio_p99:.2f}", "", ""])
    print(
        _table(
            [
                "book",
                "code",
                "real-time factor (median)",
                "cycle median us (median)",
                "cycle p99 us (median)",
                "cycle max us (max)",
                "cycles > 8 ms (sum)",
            ],
            summary,
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
