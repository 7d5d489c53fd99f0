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

CPU time as well as wall time: on a loaded machine the wall time of a cycle includes the time
the process waited for a core (a preempted cycle shows as ~8-20 ms). The CPU columns count only
the time this thread ran: the episode's process CPU time (real-time factor, CPU time), each
cycle's thread CPU time, and that minus the QP servo's step in the cycle ("without servo": the
page model, the pad, the sim's kinematics, the tactile features, the stage machine, the guard,
the log row and the cycle's own wiring).

``--baseline-path`` times another checkout of the package (its ``src`` folder, e.g. the code
before a change) in the same run: each round runs the books once with this checkout's code and
once with the other's, each in a fresh subprocess (``PYTHONPATH`` set to that ``src``), the
order alternating between rounds (A B, B A, A B, ...), so that both see the same machine load
(this machine's speed drifts up to 2x within minutes). The table gives every round's figures and
the ratio of each pair (> 1: the after-code is faster), then the medians over the rounds.
``--components`` adds the median CPU time per call of the page model step, the pad frame,
the sim's pad pose (forward kinematics), and the number and median time of the servo's exact
evaluations of its Cartesian rows (``ConstraintStack._evaluate``, inside the servo step: the
cycles where the activation test fails), with the share of the cycles above the p99 that had
one (wrapped calls: each wrapper adds about a microsecond to the cycle, in both codes).
Nothing is asserted.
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
    cycle_ns: list[int] = []  # wall time of each cycle
    cycle_cpu_ns: list[int] = []  # this thread's CPU time in each cycle (the time it ran)
    rest_cpu_ns: list[int] = []  # ... minus the QP servo's step(s) inside that cycle
    servo_in_cycle = [0]
    parts: dict[str, list[int]] = {}
    patched: list[tuple[type, str, object]] = []

    def wrap(cls: type, name: str, record: list[int] | None) -> None:
        original = getattr(cls, name)

        def timed(*args, **kwargs):
            c = time.thread_time_ns()
            try:
                return original(*args, **kwargs)
            finally:
                e = time.thread_time_ns() - c
                if record is not None:
                    record.append(e)
                else:
                    servo_in_cycle[0] += e

        patched.append((cls, name, original))
        setattr(cls, name, timed)

    original_cycle = Controller._cycle

    evaluated: list[bool] = []  # with --components: the cycle evaluated the Cartesian rows exactly

    def timed_cycle(self, obs, processor):
        servo_in_cycle[0] = 0
        before = len(parts.get("rows_eval", ()))
        t, c = time.perf_counter_ns(), time.thread_time_ns()
        try:
            return original_cycle(self, obs, processor)
        finally:
            e = time.thread_time_ns() - c
            cycle_ns.append(time.perf_counter_ns() - t)
            cycle_cpu_ns.append(e)
            rest_cpu_ns.append(e - servo_in_cycle[0])
            evaluated.append(len(parts.get("rows_eval", ())) > before)

    patched.append((Controller, "_cycle", original_cycle))
    Controller._cycle = timed_cycle  # instrument the cycle for this script only
    from qpflip.servo.qp import QPServo

    wrap(QPServo, "step", None)
    if components:
        from qpflip.backends.sim import SimBackend
        from qpflip.servo.constraints import ConstraintStack
        from qpflip.sim.page import PageModel
        from qpflip.sim.taxels import TaxelModel

        for cls, name, key in (
            (PageModel, "step", "page_step"),
            (TaxelModel, "frame", "pad_frame"),
            (SimBackend, "pad_pose", "pad_pose"),
            (ConstraintStack, "_evaluate", "rows_eval"),  # inside the servo step, when it runs
        ):
            parts[key] = []
            wrap(cls, name, parts[key])
    rows = []
    try:
        for b in books:
            for v in (cycle_ns, cycle_cpu_ns, rest_cpu_ns, evaluated, *parts.values()):
                v.clear()
            t_ep, cpu_ep = time.perf_counter(), time.process_time()
            ep = run_sim_episode(
                b, robot=robot, kinematics=kin, controller_config=ControllerConfig(max_duration=duration)
            )
            _ = ep.log.rows  # the per-cycle log rows (built during the run, or after it): count them
            wall = time.perf_counter() - t_ep
            cpu = time.process_time() - cpu_ep
            s = ep.summary
            c = np.array(cycle_ns) * 1e-3  # [us]
            cc = np.array(cycle_cpu_ns) * 1e-3
            rest = np.array(rest_cpu_ns) * 1e-3
            row = {
                "book": ep.book.name,
                "outcome": s["outcome"],
                "sim_s": s["duration_s"],
                "wall_s": wall,
                "rtf": s["duration_s"] / wall,
                "cpu_s": cpu,
                "rtf_cpu": s["duration_s"] / cpu,
                "cycles": len(c),
                "median_us": float(np.median(c)),
                "p99_us": float(np.percentile(c, 99)),
                "max_us": float(c.max()),
                "over_8ms": int((c > robot.period * 1e6).sum()),
                "cpu_median_us": float(np.median(cc)),
                "cpu_p99_us": float(np.percentile(cc, 99)),
                "rest_median_us": float(np.median(rest)),
                "rest_mean_us": float(np.mean(rest)),
            }
            for key, v in parts.items():  # median per call, CPU time
                row[key + "_us"] = float(np.median(np.array(v))) * 1e-3 if v else float("nan")
            if "rows_eval" in parts:
                row["rows_eval_calls"] = len(parts["rows_eval"])
                slow = c > np.percentile(c, 99)  # the cycles above the p99: how many evaluated
                row["slow_evaluated_pct"] = (
                    100.0 * float(np.mean(np.array(evaluated)[slow])) if slow.any() else 0.0
                )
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


# (key, column title, format, larger is better) of each figure in the tables
_FIGURES = [
    ("wall_s", "wall s", "{:.2f}", False),
    ("rtf", "real-time factor", "{:.1f}x", True),
    ("median_us", "cycle median us", "{:.0f}", False),
    ("p99_us", "cycle p99 us", "{:.0f}", False),
    ("max_us", "cycle max us", "{:.0f}", False),
    ("over_8ms", "cycles > 8 ms", "{:d}", False),
    ("rtf_cpu", "real-time factor, CPU time", "{:.1f}x", True),
    ("cpu_median_us", "cycle CPU median us", "{:.0f}", False),
    ("cpu_p99_us", "cycle CPU p99 us", "{:.0f}", False),
    ("rest_median_us", "cycle CPU without servo, median us", "{:.1f}", False),
    ("rest_mean_us", "cycle CPU without servo, mean us", "{:.1f}", False),
]
_PARTS = [
    ("page_step_us", "page step, median us", "{:.1f}", False),
    ("pad_frame_us", "pad frame, median us", "{:.1f}", False),
    ("pad_pose_us", "pad pose, median us", "{:.1f}", False),
    ("rows_eval_calls", "Cartesian rows evaluated exactly (cycles)", "{:.0f}", False),
    ("rows_eval_us", "... their evaluation, median us", "{:.1f}", False),
    ("slow_evaluated_pct", "... share of the cycles above the p99 %", "{:.0f}", False),
]


def _figures(components: bool) -> list[tuple[str, str, str, bool]]:
    return _FIGURES + (_PARTS if components else [])


def _cells(r: dict, components: bool) -> list[str]:
    return [r["outcome"], f"{r['sim_s']:.1f}"] + [fmt.format(r[k]) for k, _, fmt, _ in _figures(components)]


def _ratio(before: float, after: float, larger_is_better: bool) -> str:
    """after / before for a rate, before / after for a time: > 1 means the after-code is faster."""
    num, den = (after, before) if larger_is_better else (before, after)
    return f"{num / den:.2f}" if den else ""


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
    figures = _figures(args.components)
    header = ["outcome", "sim s"] + [title for _, title, _, _ in figures]
    if args.baseline_path is None:
        res = _worker(books, args.duration, args.components)
        print(
            f"Whole simulated episodes at {1 / res['period_s']:.0f} Hz, {res['package']} (once per "
            f"process, not in the rows: model load {res['model_load_s']:.2f} s, elastica tables "
            f"{res['tables_s']:.2f} s)\n"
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
        f"(round 1: after first). Ratios: > 1 = the after-code is faster.\n"
    )
    for k, (b, a) in enumerate(runs, 1):
        print(
            f"round {k}: one-time costs before / after: model load {b['model_load_s']:.2f} / "
            f"{a['model_load_s']:.2f} s, elastica tables {b['tables_s']:.2f} / {a['tables_s']:.2f} s"
        )
    print()
    rows = []
    for i in range(len(books)):
        for k, (b, a) in enumerate(runs, 1):
            rb, ra = b["rows"][i], a["rows"][i]
            rows.append([f"{rb['book']} r{k}", "before", *_cells(rb, args.components)])
            rows.append([f"{ra['book']} r{k}", "after", *_cells(ra, args.components)])
            same = "same" if (ra["outcome"], ra["sim_s"]) == (rb["outcome"], rb["sim_s"]) else "DIFFERENT"
            rows.append(
                [f"{ra['book']} r{k}", "ratio", same, ""]
                + [
                    _ratio(rb[key], ra[key], better) if key != "over_8ms" else ""
                    for key, _, _, better in figures
                ]
            )
    print(_table(["book, round", "code", *header], rows))
    print(
        "\nMedians over the rounds (max and sum for the worst cycle and the overruns; ratio = median of the"
    )
    print("per-round ratios):\n")
    summary = []
    for i in range(len(books)):
        name = runs[0][0]["rows"][i]["book"]
        for which, idx in (("before", 0), ("after", 1)):
            rs = [run[idx]["rows"][i] for run in runs]
            cells = []
            for key, _, fmt, _ in figures:
                values = [r[key] for r in rs]
                v = (
                    max(values)
                    if key == "max_us"
                    else sum(values)
                    if key == "over_8ms"
                    else statistics.median(values)
                )
                cells.append(fmt.format(v) if key != "over_8ms" else str(v))
            summary.append([name, which, *cells])
        ratios = []
        for key, _, _, better in figures:
            if key in ("max_us", "over_8ms"):
                ratios.append("")
                continue
            per_round = [
                (run[1]["rows"][i][key] / run[0]["rows"][i][key])
                if better
                else (run[0]["rows"][i][key] / run[1]["rows"][i][key])
                for run in runs
            ]
            ratios.append(f"{statistics.median(per_round):.2f}")
        summary.append([name, "ratio", *ratios])
    print(_table(["book", "code", *[title for _, title, _, _ in figures]], summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
