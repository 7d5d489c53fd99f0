"""Timing of PageModel.step and TaxelModel.read / frame along a full Press-Rub-Up episode.

Run: python benchmarks/page_model_step.py [book]. Replays the poses of one harness episode
through a fresh model and reports median / p99 / max per call and per regime (never asserted
in tests; docs/design.md sec. 7).
"""

from __future__ import annotations

import sys
import time

import numpy as np

from qpflip.sim.books import get_book
from qpflip.sim.page import PageModel
from qpflip.sim.taxels import TaxelModel
from qpflip.testing.page_loop import PlanarLoop


def main(book_id: int = 1) -> None:
    book = get_book(book_id)
    loop = PlanarLoop(book)
    ep = loop.episode()
    poses = [s.pose for s in ep.samples]
    dt = loop.config.dt
    model = PageModel(book)
    taxels = TaxelModel(model.config.pad, rng=np.random.default_rng(1))
    framed = TaxelModel(model.config.pad, rng=np.random.default_rng(1))  # the sim's per-cycle call
    step_us, read_us, frame_us, modes = [], [], [], []
    for i, pose in enumerate(poses):
        t0 = time.perf_counter()
        state = model.step(pose, dt)
        t1 = time.perf_counter()
        taxels.read(i * dt, state)
        t2 = time.perf_counter()
        framed.frame(i * dt, state)
        t3 = time.perf_counter()
        step_us.append((t1 - t0) * 1e6)
        read_us.append((t2 - t1) * 1e6)
        frame_us.append((t3 - t2) * 1e6)
        modes.append(state.mode)
    curve_us = []
    for _ in range(200):
        t0 = time.perf_counter()
        model.state.curve()
        curve_us.append((time.perf_counter() - t0) * 1e6)
    step, read, modes = np.array(step_us), np.array(read_us), np.array(modes)
    print(
        f"{book.name}: {len(poses)} steps of {dt * 1e3:.0f} ms "
        f"({len(poses) * dt:.1f} s simulated), events {[e[1] for e in ep.events]}"
    )
    row = "{:<22} median {:7.1f} us   p99 {:7.1f} us   max {:8.1f} us"
    print(row.format("PageModel.step", *_stats(step)))
    for mode in ("free", "supported", "lifted"):
        if (modes == mode).any():
            print(row.format(f"  {mode} ({(modes == mode).sum()})", *_stats(step[modes == mode])))
    print(row.format("TaxelModel.read", *_stats(read)))
    print(row.format("TaxelModel.frame", *_stats(np.array(frame_us))))
    print(row.format("ContactState.curve", *_stats(np.array(curve_us))))
    budget = step + read
    print(
        f"page + taxels per 8 ms cycle: median {np.median(budget):.1f} us -> "
        f"{8000.0 / np.median(budget):.0f}x real time for the plant alone"
    )


def _stats(x: np.ndarray) -> tuple[float, float, float]:
    return float(np.median(x)), float(np.percentile(x, 99)), float(x.max())


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 1)
