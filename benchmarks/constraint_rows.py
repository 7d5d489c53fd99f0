"""Timing of the Cartesian rows' exact evaluation inside whole simulated episodes (issue 15).

Run: ``python benchmarks/constraint_rows.py [--books 1,3] [--duration 90] [--repeats 5]``.
Nothing is asserted.

When the activation test fails, :class:`~qpflip.servo.constraints.ConstraintStack` evaluates every
row exactly (``_evaluate``) and, for the rows that may bind, builds their QP rows
(``_update_near``). These cycles are a few per cent of an episode, but they are most of its
slowest cycles (the cycle p99). This script runs one episode per book through the real
controller and records the arguments of every ``_update_near`` call; then it replays those
calls on two stacks built from the same constraints, the compiled one (``RowKernel`` in
``servo/_kernel.c``) and the pure-Python loop, alternating call by call (A B, B A, ...) with the
garbage collector paused, and reports the median, p99 and max per call of each and their ratio,
measured in the same run. The two stacks' outputs are compared bit for bit on every call.
"""

from __future__ import annotations

import argparse
import copy
import gc
import time

import numpy as np


def record_calls(book: str, duration: float) -> tuple[list[tuple], object, dict[str, int]]:
    """One episode of ``book``; every ``_update_near`` call's arguments, the stack, counts."""
    from qpflip.app.episodes import run_sim_episode
    from qpflip.control.controller import ControllerConfig
    from qpflip.servo.constraints import ConstraintStack

    calls: list[tuple] = []
    stacks: list[ConstraintStack] = []
    original = ConstraintStack._update_near

    def recording(self, c_all, g_all, lb, ub, near):
        calls.append((c_all.copy(), g_all.copy(), lb.copy(), ub.copy(), list(near)))
        if not stacks:
            stacks.append(self)
        return original(self, c_all, g_all, lb, ub, near)

    ConstraintStack._update_near = recording  # type: ignore[method-assign]  # this script only
    try:
        ep = run_sim_episode(book, controller_config=ControllerConfig(max_duration=duration))
    finally:
        ConstraintStack._update_near = original  # type: ignore[method-assign]
    counts = {
        "cycles": len(ep.log.rows),
        "calls": len(calls),
        "evaluations": stacks[0].evaluations if stacks else 0,
    }
    return calls, stacks[0] if stacks else None, counts


def time_calls(stack, calls: list[tuple], repeats: int) -> dict[str, dict[str, float]]:
    """Both paths on the recorded calls, alternated; per-call wall times [us]."""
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
    gc.disable()
    try:
        for r in range(repeats):
            for i, (c, g, lb, ub, near) in enumerate(calls):
                order = list(pair) if (i + r) % 2 == 0 else list(pair)[::-1]
                out = {}
                for k in order:
                    s = pair[k]
                    s._clear()
                    t0 = time.perf_counter_ns()
                    got = s._update_near(c, g, lb, ub, near)
                    times[k].append(time.perf_counter_ns() - t0)
                    out[k] = (got, s.G.tobytes(), s.h.tobytes(), s.room.tobytes(), s.conflicts)
                if out["compiled"] != out["python"]:
                    raise SystemExit(f"the two paths differ on call {i}")
    finally:
        gc.enable()
    res = {}
    for k, v in times.items():
        us = np.array(v) * 1e-3
        res[k] = {"median": float(np.median(us)), "p99": float(np.percentile(us, 99)), "max": float(us.max())}
    return res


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
        "rows built (calls)",
        "rows per call, median",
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
            print(f"| book{book} | {counts['cycles']} | {counts['evaluations']} | 0 | | | | | | |")
            continue
        res = time_calls(stack, calls, args.repeats)
        ratio = res["python"]["median"] / res["compiled"]["median"]
        rows = float(np.median([len(c[4]) for c in calls]))
        for k in ("python", "compiled"):
            r = res[k]
            tail = f"{ratio:.2f}x" if k == "compiled" else ""
            head = (
                f"| book{book} | {counts['cycles']} | {counts['evaluations']} | {counts['calls']} | {rows:g}"
            )
            print(f"{head} | {k} | {r['median']:.1f} | {r['p99']:.1f} | {r['max']:.1f} | {tail} |")
    print(
        f"\n({args.repeats} replays of every recorded call, the two paths alternated; "
        "outputs equal bit for bit)"
    )


if __name__ == "__main__":
    main()
