"""Where a simulated episode's time goes: the controller alone against the simulated world (issue 15).

Run: ``python benchmarks/episode_split.py [--books 1,3,5] [--duration 200] [--rounds 3]``.

For each book, one episode as ``benchmarks/episode_rtf.py`` runs it (the real controller, QP
servo and stage machine on the simulated rig, 125 Hz, no camera) with every observation the
controller reads and every command it sends recorded on the way. Then the same episode again,
with the simulator replaced by that record: ``read()`` hands back the recorded observations in
turn and ``command()`` only keeps the command, so the world costs nothing and the controller does
all of its work (tactile features, stage machine, guard, kinematics, servo, log). The replay is
checked: its commands must equal the recorded ones bit for bit, and its log rows the recorded
rows apart from the timing columns, or the script stops.

The record is made once per book (an untimed run, which also warms that book's paths); then
each round times the whole episode (recorded again, so both runs pay the same bookkeeping)
and the replay, in alternating order, in one process, so both see the same machine. Per book
and round:

- real-time factor of the whole episode, and of the controller alone (simulated time / wall
  time of ``run_sim_episode``, set-up included in both);
- the world's cost per cycle: (whole - controller alone) / cycles, i.e. the simulator's page
  model, pad frame, pad pose and joint integration, and the backend's read and command;
- what 100x would leave the world: 8 ms / 100 minus the controller's own cost per cycle.

Nothing is asserted: timing only (docs/benchmarks.md).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from qpflip.app.episodes import run_sim_episode
from qpflip.backends.sim import SimBackend
from qpflip.config import load_robot_config
from qpflip.control.controller import ControllerConfig
from qpflip.control.log import COLUMNS
from qpflip.servo.robot import FingerRobot
from qpflip.sim.elastica import cantilever_table, hump_table
from qpflip.testing.replay import RecordingBackend, ReplayBackend

_TIMING = {COLUMNS.index("solve_us"), COLUMNS.index("step_us")}  # the log's wall-clock columns


def _rows_without_timing(rows: list[tuple[Any, ...]]) -> list[tuple[Any, ...]]:
    return [tuple(v for i, v in enumerate(r) if i not in _TIMING) for r in rows]


def _same_rows(a: list[tuple[Any, ...]], b: list[tuple[Any, ...]]) -> bool:
    """Equal rows apart from the timing columns; NaN equal to NaN (``repr`` of the floats)."""
    return repr(_rows_without_timing(a)) == repr(_rows_without_timing(b))


@dataclass
class Record:
    """One book's recorded episode: what the controller read and sent, and its log rows."""

    backend: RecordingBackend
    rows: list[tuple[Any, ...]]


def record_book(book: str, config: ControllerConfig, robot: Any, kin: FingerRobot) -> Record:
    """Run ``book`` on the simulator once, with what the controller reads and sends recorded."""
    recorders: list[RecordingBackend] = []

    def record(sim: SimBackend) -> RecordingBackend:
        recorders.append(RecordingBackend(sim))
        return recorders[-1]

    episode = run_sim_episode(
        book, robot=robot, kinematics=kin, controller_config=config, wrap_backend=record
    )
    return Record(recorders[-1], episode.log.rows)


def timed_pair(
    book: str, config: ControllerConfig, robot: Any, kin: FingerRobot, record: Record, replay_first: bool
) -> dict[str, float]:
    """The whole episode and the controller alone on ``record``'s replay, in the given order:
    the wall time of each, and the replay checked against the record.

    Raises:
        RuntimeError: the replay's commands or log rows differ from the recorded episode's.
    """
    replays: list[ReplayBackend] = []

    def replay(sim: SimBackend) -> ReplayBackend:
        replays.append(ReplayBackend(sim.period, record.backend.observations))
        return replays[-1]

    walls: dict[str, float] = {}
    episodes = {}
    for which in ("alone", "whole") if replay_first else ("whole", "alone"):
        wrap = replay if which == "alone" else RecordingBackend  # both runs keep the commands
        t0 = time.perf_counter()
        episodes[which] = run_sim_episode(
            book, robot=robot, kinematics=kin, controller_config=config, wrap_backend=wrap
        )
        walls[which] = time.perf_counter() - t0
    commands, recorded = replays[-1].commands, record.backend.commands
    if len(commands) != len(recorded) or not all(np.array_equal(a, b) for a, b in zip(commands, recorded)):
        raise RuntimeError(f"book {book}: the replay's commands differ from the recorded episode's")
    if not all(_same_rows(episodes[k].log.rows, record.rows) for k in episodes):
        raise RuntimeError(f"book {book}: a run's log differs from the recorded episode's")
    whole = episodes["whole"]
    return {
        "sim_s": float(whole.summary["duration_s"]),
        "log_rows": len(whole.log.rows),
        "wall_whole": walls["whole"],
        "wall_alone": walls["alone"],
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--books", default="1,3,5", help="comma-separated books (default 1,3,5)")
    parser.add_argument("--duration", type=float, default=200.0, help="longest simulated time [s]")
    parser.add_argument("--rounds", type=int, default=3, help="rounds (each: the episode, then its replay)")
    args = parser.parse_args(argv)
    books = [x for x in args.books.split(",") if x]
    if args.rounds < 1 or not books:
        parser.error("need at least one book and one round")
    robot = load_robot_config()
    kin = FingerRobot(robot)
    cantilever_table(), hump_table()  # process-wide caches the first episode would otherwise build
    budget_us = robot.period * 1e6 / 100.0  # a cycle's share of wall time at 100x real time
    print(
        f"Episodes at {1 / robot.period:.0f} Hz without the camera: whole, and the controller alone "
        f"on a replay of the world (commands and log rows checked equal); {args.rounds} round(s).\n"
    )
    header = [
        "book",
        "round",
        "sim s",
        "cycles",
        "whole wall s",
        "whole RTF",
        "controller alone wall s",
        "controller alone RTF",
        "controller us/cycle",
        "world us/cycle",
        "world's share",
        "100x leaves the world, us/cycle",
    ]
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    medians: list[list[str]] = []
    for book in books:
        config = ControllerConfig(max_duration=args.duration)
        record = record_book(book, config, robot, kin)  # also the warm-up of this book's paths
        per_round = []
        for k in range(1, args.rounds + 1):
            r = timed_pair(book, config, robot, kin, record, replay_first=k % 2 == 0)
            n = r["log_rows"]  # every row is a cycle of the controller (control or settling)
            ctrl_us = r["wall_alone"] / n * 1e6
            world_us = (r["wall_whole"] - r["wall_alone"]) / n * 1e6
            values = (
                r["sim_s"] / r["wall_whole"],
                r["sim_s"] / r["wall_alone"],
                ctrl_us,
                world_us,
                world_us / (world_us + ctrl_us),
                budget_us - ctrl_us,
            )
            per_round.append(values)
            print(
                f"| {book} | {k} | {r['sim_s']:.1f} | {n} | {r['wall_whole']:.3f} | {values[0]:.1f}x | "
                f"{r['wall_alone']:.3f} | {values[1]:.1f}x | {ctrl_us:.1f} | {world_us:.1f} | "
                f"{100 * values[4]:.0f} % | {values[5]:.1f} |",
                flush=True,
            )
        med = [statistics.median(v[i] for v in per_round) for i in range(6)]
        medians.append(
            [
                book,
                f"{med[0]:.1f}x",
                f"{med[1]:.1f}x",
                f"{med[2]:.1f}",
                f"{med[3]:.1f}",
                f"{100 * med[4]:.0f} %",
                f"{med[5]:.1f}",
            ]
        )
    print("\nMedians over the rounds:\n")
    cols = [
        "book",
        "whole RTF",
        "controller alone RTF",
        "controller us/cycle",
        "world us/cycle",
        "world's share",
        "100x leaves the world, us/cycle",
    ]
    print("| " + " | ".join(cols) + " |")
    print("|" + "---|" * len(cols))
    for row in medians:
        print("| " + " | ".join(row) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
