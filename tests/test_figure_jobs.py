"""Figures drawn by worker processes are the figures drawn in the process, byte for byte; a
worker's error reaches the caller; the automatic choice keeps the figures in the process when
workers would not pay."""

from __future__ import annotations

import sys
import threading
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

import numpy as np
import pytest

from qpflip.app import figure_jobs
from qpflip.app.episodes import resolve_paths, run_sim_episode, submit_episode_files
from qpflip.app.figure_jobs import FigureJobs
from qpflip.app.plots import plot_shape_control
from qpflip.control.controller import ControllerConfig


def failing_figure(path: Path) -> Path:
    raise RuntimeError(f"cannot draw {path.name}")


@pytest.fixture
def short_episode():
    return run_sim_episode(1, controller_config=ControllerConfig(max_duration=1.0))


def shape_args(path: Path) -> tuple:
    rng = np.random.default_rng(3)
    t = np.linspace(0.0, 20.0, 600)
    theta = 183.2 + 5.0 * np.exp(-t / 2.0) + rng.normal(0.0, 0.1, t.size)
    x_c = 780.0 - 30.0 * np.exp(-t / 3.0)
    frame = rng.integers(0, 255, (120, 160, 3), dtype=np.uint8)
    return (t, theta, x_c, 183.198, 780.0, path, frame, (1.0, 3.0), 15.0, "synthetic")


def test_worker_figures_are_the_in_process_ones_and_errors_reach_the_caller(short_episode, tmp_path):
    """One worker process (its start-up is the cost of this test): the episode's figure and a
    Fig. 5.1 drawn there are the in-process files byte for byte; a figure that fails raises at
    its ``result()``; an error in the block ends the worker and propagates."""
    here, there = tmp_path / "here", tmp_path / "workers"
    here.mkdir()
    there.mkdir()
    with FigureJobs(0) as jobs:
        expected = resolve_paths(
            {
                **submit_episode_files(short_episode, here, "ep", jobs),
                "shape": jobs.submit(plot_shape_control, *shape_args(here / "shape.png")),
            }
        )
    jobs = FigureJobs(1)
    with pytest.raises(KeyError, match="episode failed"), jobs:
        pending = submit_episode_files(short_episode, there, "ep", jobs)
        pending["shape"] = jobs.submit(plot_shape_control, *shape_args(there / "shape.png"))
        failing = jobs.submit(failing_figure, there / "x.png")
        got = resolve_paths(pending)
        with pytest.raises(RuntimeError, match="cannot draw x.png"):
            failing.result()
        raise KeyError("episode failed")
    assert jobs._pool is None  # shut down on the way out
    assert got["figure"] == there / "ep.png" and not (there / "x.png").exists()
    for key in ("figure", "shape", "log", "events"):
        assert expected[key].read_bytes() == got[key].read_bytes(), key


def test_an_in_process_error_is_raised_at_submit(tmp_path):
    with pytest.raises(RuntimeError, match="cannot draw y.png"), FigureJobs(0) as jobs:
        jobs.submit(failing_figure, tmp_path / "y.png")


def test_auto_draws_in_process_on_one_cpu_or_once_matplotlib_is_loaded(monkeypatch):
    monkeypatch.setattr(figure_jobs, "available_cpus", lambda: 2)
    monkeypatch.delitem(sys.modules, "matplotlib.pyplot", raising=False)
    assert FigureJobs.auto(2).workers == 2
    assert FigureJobs.auto(0).workers == 0
    monkeypatch.setitem(sys.modules, "matplotlib.pyplot", object())
    assert FigureJobs.auto(2).workers == 0
    monkeypatch.delitem(sys.modules, "matplotlib.pyplot")
    monkeypatch.setattr(figure_jobs, "available_cpus", lambda: 1)
    assert FigureJobs.auto(2).workers == 0


def test_negative_workers_are_refused():
    with pytest.raises(ValueError, match="workers must be >= 0"):
        FigureJobs(-1)


def test_auto_never_spawns_workers_it_cannot_fork(monkeypatch):
    monkeypatch.setattr(figure_jobs, "available_cpus", lambda: 2)
    monkeypatch.delitem(sys.modules, "matplotlib.pyplot", raising=False)
    monkeypatch.setattr(figure_jobs, "_start_method", lambda: "fork")
    assert FigureJobs.auto(2).workers == 2
    monkeypatch.setattr(figure_jobs, "_start_method", lambda: "spawn")  # threads, or not Linux
    assert FigureJobs.auto(2).workers == 0


def test_the_start_method_is_fork_only_while_single_threaded():
    stop = threading.Event()
    helper = threading.Thread(target=stop.wait)
    helper.start()
    try:
        assert figure_jobs._start_method() == "spawn"
    finally:
        stop.set()
        helper.join()
    expected = "fork" if sys.platform.startswith("linux") and threading.active_count() == 1 else "spawn"
    assert figure_jobs._start_method() == expected


class _BrokenPool:
    def submit(self, *args, **kwargs):
        raise BrokenProcessPool("a worker died")

    def shutdown(self, wait=True, cancel_futures=False):
        self.shut = (wait, cancel_futures)


def test_figures_are_drawn_here_once_the_workers_are_gone(tmp_path):
    jobs = FigureJobs(0)
    jobs._pool = broken = _BrokenPool()  # as if a worker had died
    future = jobs.submit(plot_shape_control, *shape_args(tmp_path / "s.png"))
    assert future.done() and future.result() == tmp_path / "s.png" and (tmp_path / "s.png").is_file()
    assert jobs._pool is None and broken.shut == (False, True)
