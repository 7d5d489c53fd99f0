"""Where a simulated episode's time goes: the controller alone against the simulated world (issue 15).

Run: ``python benchmarks/episode_split.py [--books 1,3,5] [--duration 200] [--rounds 3]
[--camera]``.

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

``--camera``: Table II row 1 (book 1, the camera on, seed 0) instead, timed over its Shape
Control cycles only (from the end of the cycle before the first to the end of the last), against
the issue's 20x. The replayed observations carry the frames already rendered, so the world's
cost there includes the renderer; the marker detection and fit (the shape sensor) run in the
controller in both runs.

Nothing is asserted: timing only (docs/benchmarks.md).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from qpflip.app.episodes import TABLE2_ROWS, run_shape_episode, run_sim_episode
from qpflip.backends.sim import SimBackend, SimConfig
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
    """One recorded episode: what the controller read and sent, and its log rows."""

    backend: RecordingBackend
    rows: list[tuple[Any, ...]]


Wrap = Callable[[SimBackend], Any]
Runner = Callable[[Wrap, Callable[[float, float], None]], Any]  # (wrap_backend, progress) -> episode


def record_episode(run: Runner) -> Record:
    """Run the episode once on the simulator, with what the controller reads and sends recorded."""
    recorders: list[RecordingBackend] = []

    def record(sim: SimBackend) -> RecordingBackend:
        recorders.append(RecordingBackend(sim))
        return recorders[-1]

    episode = run(record, lambda done, total: None)
    return Record(recorders[-1], episode.log.rows)


def timed_pair(
    name: str, run: Runner, record: Record, replay_first: bool, shape_only: bool
) -> dict[str, float]:
    """The whole episode and the controller alone on ``record``'s replay, in the given order:
    the wall time of each (of the whole run, or with ``shape_only`` of its Shape Control cycles),
    and the replay checked against the record.

    Raises:
        RuntimeError: the replay's commands or log rows differ from the recorded episode's.
    """
    replays: list[ReplayBackend] = []

    def replay(sim: SimBackend) -> ReplayBackend:
        replays.append(ReplayBackend(sim.period, record.backend.observations))
        return replays[-1]

    walls: dict[str, float] = {}
    episodes = {}
    ends: dict[str, list[float]] = {}  # wall clock at the end of each control cycle
    for which in ("alone", "whole") if replay_first else ("whole", "alone"):
        wrap = replay if which == "alone" else RecordingBackend  # both runs keep the commands
        marks: list[float] = []
        ends[which] = marks

        def mark(done: float, total: float, marks: list[float] = marks) -> None:
            marks.append(time.perf_counter())

        t0 = time.perf_counter()
        episodes[which] = run(wrap, mark)
        walls[which] = time.perf_counter() - t0
    commands, recorded = replays[-1].commands, record.backend.commands
    if len(commands) != len(recorded) or not all(np.array_equal(a, b) for a, b in zip(commands, recorded)):
        raise RuntimeError(f"{name}: the replay's commands differ from the recorded episode's")
    if not all(_same_rows(episodes[k].log.rows, record.rows) for k in episodes):
        raise RuntimeError(f"{name}: a run's log differs from the recorded episode's")
    whole = episodes["whole"]
    if not shape_only:
        return {
            "sim_s": float(whole.summary["duration_s"]),
            "cycles": len(whole.log.rows),  # every row is a cycle of the controller (or settling)
            "wall_whole": walls["whole"],
            "wall_alone": walls["alone"],
        }
    stage = whole.log.column("stage")[: len(ends["whole"])]  # the control cycles' rows
    shape = np.flatnonzero(stage == "shape")
    if shape.size == 0 or shape[0] == 0:
        raise RuntimeError(f"{name}: no Shape Control cycles to time")
    first, last = int(shape[0]), int(shape[-1])
    return {
        "sim_s": (last - first + 1) * whole.backend.period,
        "cycles": last - first + 1,
        "wall_whole": ends["whole"][last] - ends["whole"][first - 1],
        "wall_alone": ends["alone"][last] - ends["alone"][first - 1],
    }


def _print_row(cells: list[str]) -> None:
    print("| " + " | ".join(cells) + " |", flush=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--books", default="1,3,5", help="comma-separated books (default 1,3,5)")
    parser.add_argument("--duration", type=float, default=200.0, help="longest simulated time [s]")
    parser.add_argument("--rounds", type=int, default=3, help="rounds (each: the episode and its replay)")
    parser.add_argument(
        "--camera",
        action="store_true",
        help="Table II row 1 with the camera instead (book 1, seed 0): its Shape Control cycles, "
        "against the issue's 20x",
    )
    args = parser.parse_args(argv)
    books = [x for x in args.books.split(",") if x]
    if args.rounds < 1 or not books:
        parser.error("need at least one book and one round")
    robot = load_robot_config()
    kin = FingerRobot(robot)
    cantilever_table(), hump_table()  # process-wide caches the first episode would otherwise build
    config = ControllerConfig(max_duration=args.duration)
    cases: list[tuple[str, Runner]] = []
    if args.camera:
        target = 20.0

        def shape_run(wrap: Wrap, progress: Callable[[float, float], None]) -> Any:
            return run_shape_episode(
                TABLE2_ROWS[0],
                sim_config=SimConfig(seed=0),
                robot=robot,
                kinematics=kin,
                wrap_backend=wrap,
                progress=progress,
            )

        cases.append(("Table II row 1, Shape Control", shape_run))
        what = "Shape Control with the camera (Table II row 1), its cycles only"
    else:
        target = 100.0
        for book in books:

            def book_run(wrap: Wrap, progress: Callable[[float, float], None], book: str = book) -> Any:
                return run_sim_episode(
                    book,
                    robot=robot,
                    kinematics=kin,
                    controller_config=config,
                    wrap_backend=wrap,
                    progress=progress,
                )

            cases.append((f"book {book}", book_run))
        what = f"Episodes at {1 / robot.period:.0f} Hz without the camera, set-up included"
    budget_us = robot.period * 1e6 / target  # a cycle's share of wall time at the target
    print(
        f"{what}: whole, and the controller alone on a replay of the world (commands and log rows "
        f"checked equal); {args.rounds} round(s), the two runs' order alternating.\n"
    )
    # the figures of a round, and how each is printed
    figures = [
        ("whole RTF", "{:.1f}x"),
        ("controller alone RTF", "{:.1f}x"),
        ("controller us/cycle", "{:.1f}"),
        ("world us/cycle", "{:.1f}"),
        ("world's share %", "{:.0f}"),
        (f"{target:.0f}x leaves the world, us/cycle", "{:.1f}"),
    ]

    def cells(values: list[float]) -> list[str]:
        return [fmt.format(v) for (_, fmt), v in zip(figures, values)]

    titles = [title for title, _ in figures]
    _print_row(["case", "round", "sim s", "cycles", "whole wall s", "controller alone wall s", *titles])
    print("|" + "---|" * (6 + len(figures)))
    medians: list[list[str]] = []
    for name, run in cases:
        record = record_episode(run)  # also the warm-up of this case's paths
        per_round = []
        for k in range(1, args.rounds + 1):
            r = timed_pair(name, run, record, replay_first=k % 2 == 0, shape_only=args.camera)
            n = r["cycles"]
            ctrl_us = r["wall_alone"] / n * 1e6
            world_us = (r["wall_whole"] - r["wall_alone"]) / n * 1e6
            values = [
                r["sim_s"] / r["wall_whole"],
                r["sim_s"] / r["wall_alone"],
                ctrl_us,
                world_us,
                100.0 * world_us / (world_us + ctrl_us),
                budget_us - ctrl_us,
            ]
            per_round.append(values)
            sizes = [f"{r['sim_s']:.1f}", str(n), f"{r['wall_whole']:.3f}", f"{r['wall_alone']:.3f}"]
            _print_row([name, str(k), *sizes, *cells(values)])
        medians.append(
            [name, *cells([statistics.median(v[i] for v in per_round) for i in range(len(figures))])]
        )
    print("\nMedians over the rounds:\n")
    _print_row(["case", *titles])
    print("|" + "---|" * (1 + len(figures)))
    for row in medians:
        _print_row(row)
    return 0


if __name__ == "__main__":
    sys.exit(main())
