"""Timing of the Cartesian rows' exact evaluation inside whole simulated episodes (issue 15).

Run: ``python benchmarks/constraint_rows.py [--books 1,3] [--duration 90] [--repeats 5]``.
Nothing is asserted.

When the activation test fails, :class:`~qpflip.servo.constraints.ConstraintStack` evaluates every
row exactly (``_evaluate``: the exact values, then the rows that may bind get their QP rows, or a
new activation test is derived). These cycles are a few per cent of an episode, but they are
most of its slowest cycles (the cycle p99). This script runs one episode per book through the
real controller and records, at every ``_evaluate`` call, the exact values and the box; then it
replays those calls on two stacks built from the same constraints, the compiled one
(``RowKernel`` in ``servo/_kernel.c``) and the pure-Python one, alternating call by call (A B,
B A, ...) with the garbage collector paused and the exact values given (their kinematics pass,
the same in both, is not timed), and reports the median, p99 and max per call of each and their
ratio, measured in the same run. The two stacks' outputs (result, rows, rooms, the new test) are
compared bit for bit on every call.
"""

from __future__ import annotations

import argparse
import copy
import gc
import time

import numpy as np


def record_calls(book: str, duration: float) -> tuple[list[tuple], object, dict[str, int]]:
    """One episode of ``book``; every ``_evaluate`` call's exact values and box, the stack, counts."""
    from qpflip.app.episodes import run_sim_episode
    from qpflip.control.controller import ControllerConfig
    from qpflip.servo.constraints import ConstraintStack

    calls: list[tuple] = []
    stacks: list[ConstraintStack] = []
    original = ConstraintStack._evaluate

    def recording(self, robot, J_finger, q, lb, ub):
        c, g = self.exact_values(robot, J_finger)
        calls.append((c.copy(), g.copy(), q.copy(), lb.copy(), ub.copy()))
        if not stacks:
            stacks.append(self)
        return original(self, robot, J_finger, q, lb, ub)

    ConstraintStack._evaluate = recording  # type: ignore[method-assign]  # this script only
    try:
        ep = run_sim_episode(book, controller_config=ControllerConfig(max_duration=duration))
    finally:
        ConstraintStack._evaluate = original  # type: ignore[method-assign]
    counts = {"cycles": len(ep.log.rows), "calls": len(calls)}
    return calls, stacks[0] if stacks else None, counts


def time_calls(stack, calls: list[tuple], repeats: int) -> tuple[dict[str, dict[str, float]], int]:
    """Both paths on the recorded calls, alternated; per-call wall times [us], and how many
    calls found rows that may bind."""
    from qpflip.config import load_robot_config
    from qpflip.servo.constraints import ConstraintStack

    constraints = [copy.copy(c) for c in stack.constraints]
    limits = load_robot_config().limits  # the episodes' robot file
    pair = {
        "compiled": ConstraintStack(constraints, limits, stack.dt, compiled=True),
        "python": ConstraintStack(constraints, limits, stack.dt, compiled=False),
    }
    if pair["compiled"]._row_kernel is None:
        raise SystemExit("the compiled kernel was not built (pip install -e .)")
    times: dict[str, list[int]] = {k: [] for k in pair}
    near_calls = 0
    gc.disable()
    try:
        for r in range(repeats):
            for i, (c, g, q, lb, ub) in enumerate(calls):
                order = list(pair) if (i + r) % 2 == 0 else list(pair)[::-1]
                out = {}
                for k in order:
                    s = pair[k]
                    s.exact_values = lambda robot, J, c=c, g=g: (c, g)  # given, not timed
                    t0 = time.perf_counter_ns()
                    got = s._evaluate(None, None, q, lb, ub)
                    times[k].append(time.perf_counter_ns() - t0)
                    out[k] = (
                        got,
                        s.G.tobytes(),
                        s.h.tobytes(),
                        s.room.tobytes(),
                        s._weights.tobytes(),
                        s._delta2,
                        s.conflicts,
                    )
                if out["compiled"] != out["python"]:
                    raise SystemExit(f"the two paths differ on call {i}")
                near_calls += r == 0 and pair["compiled"]._delta2 == -1.0
    finally:
        gc.enable()
    res = {}
    for k, v in times.items():
        us = np.array(v) * 1e-3
        res[k] = {"median": float(np.median(us)), "p99": float(np.percentile(us, 99)), "max": float(us.max())}
    return res, near_calls


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--books", default="1,3")
    ap.add_argument("--duration", type=float, default=90.0)
    ap.add_argument("--repeats", type=int, default=5, help="replays of the recorded calls (default 5)")
    args = ap.parse_args()
    columns = (
        "book",
        "cycles",
        "exact evaluations",
        "of which rows may bind or no test",
        "path",
        "median us",
        "p99 us",
        "max us",
        "python / compiled (medians)",
    )
    print("| " + " | ".join(columns) + " |")
    print("|" + "---|" * len(columns))
    for book in args.books.split(","):
        calls, stack, counts = record_calls(book, args.duration)
        if not calls:
            print(f"| book{book} | {counts['cycles']} | 0 | | | | | | |")
            continue
        res, near = time_calls(stack, calls, args.repeats)
        ratio = res["python"]["median"] / res["compiled"]["median"]
        for k in ("python", "compiled"):
            r = res[k]
            tail = f"{ratio:.2f}x" if k == "compiled" else ""
            head = f"| book{book} | {counts['cycles']} | {counts['calls']} | {near}"
            print(f"{head} | {k} | {r['median']:.1f} | {r['p99']:.1f} | {r['max']:.1f} | {tail} |")
    print(
        f"\n({args.repeats} replays of every recorded call, the two paths alternated; "
        "outputs equal bit for bit)"
    )


if __name__ == "__main__":
    main()
