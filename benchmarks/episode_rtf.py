"""Real-time factor of whole simulated episodes at the 125 Hz servo (target >= 50x here).

Run: ``python benchmarks/episode_rtf.py [--books 1,3,5] [--duration 90]``. For each book, one
full episode (tare, Press, Rub with adaptive restarts, Up, ...) through the real controller,
QP servo, stage machine and the simulated rig; reports simulated time / wall time, and the
per-cycle wall time (median, p99, max, overruns of the 8 ms period), measured around each
``Controller`` cycle. The wall time covers the whole episode (set-up of the rig, tare, cycles,
settling, building the log rows and the summary). Two one-time, process-wide costs are measured
and reported apart, before the episodes, so that the first book is not charged for them and the
rows do not depend on the order of ``--books``: loading the robot model, and building the page
model's elastica tables (``qpflip.sim.elastica``, cached for the life of the process; a single
``qpflip sim`` run pays them once, on top of its episode). Nothing is asserted.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from qpflip.app.episodes import run_sim_episode
from qpflip.app.timing import TimingStats, markdown_table
from qpflip.config import load_robot_config
from qpflip.control.controller import Controller, ControllerConfig
from qpflip.servo.robot import FingerRobot
from qpflip.sim.elastica import cantilever_table, hump_table


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--books", default="1,3,5", help="comma-separated books (default 1,3,5)")
    parser.add_argument("--duration", type=float, default=90.0, help="longest simulated time [s]")
    args = parser.parse_args(argv)
    robot = load_robot_config()
    t0 = time.perf_counter()
    kin = FingerRobot(robot)
    startup = time.perf_counter() - t0
    t0 = time.perf_counter()
    cantilever_table(), hump_table()  # process-wide caches the first episode would otherwise build
    tables = time.perf_counter() - t0
    cycle_times: list[float] = []
    original = Controller._cycle

    def timed(self, obs, processor):
        t = time.perf_counter_ns()
        try:
            return original(self, obs, processor)
        finally:
            cycle_times.append((time.perf_counter_ns() - t) * 1e-9)

    Controller._cycle = timed  # instrument the cycle for this script only
    rows = []
    try:
        for b in [x for x in args.books.split(",") if x]:
            cycle_times.clear()
            t_ep = time.perf_counter()
            ep = run_sim_episode(
                b, robot=robot, kinematics=kin, controller_config=ControllerConfig(max_duration=args.duration)
            )
            _ = ep.log.rows  # the per-cycle log rows are built after the run: count them too
            wall = time.perf_counter() - t_ep
            s = ep.summary
            st = TimingStats.from_seconds(np.array(cycle_times))
            rows.append(
                [
                    ep.book.name,
                    s["outcome"],
                    f"{s['duration_s']:.1f}",
                    f"{wall:.2f}",
                    f"{s['duration_s'] / wall:.0f}x",
                    f"{st.median_us:.0f}",
                    f"{st.p99_us:.0f}",
                    f"{st.max_us:.0f}",
                    str(int((np.array(cycle_times) > robot.period).sum())),
                ]
            )
    finally:
        Controller._cycle = original
    print(
        f"Whole simulated episodes at {1 / robot.period:.0f} Hz (once per process, not in the rows: "
        f"model load {startup:.2f} s, elastica tables {tables:.2f} s)\n"
    )
    print(
        markdown_table(
            [
                "book",
                "outcome",
                "sim s",
                "wall s",
                "real-time factor",
                "cycle median us",
                "cycle p99 us",
                "cycle max us",
                "cycles > 8 ms",
            ],
            rows,
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
