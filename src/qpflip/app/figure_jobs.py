"""Figures drawn in worker processes while the main process goes on (issue 15).

A command that ends with figures (``qpflip demo``, ``sim``, ``table2``) spends ~0.6 s importing
matplotlib and ~0.7-1.2 s drawing each figure, after its episode, on one core. With
:meth:`FigureJobs.auto`, worker processes are started *before* the episode: they import
matplotlib on the second core while the episode runs on the first, and draw the figures while
the main process writes the CSV and JSON files. The workers are forked (Linux, while the
process runs one thread), so they inherit its imports. On one core, where it cannot fork, or in
a process that has already imported matplotlib (the import is then paid), the figures are drawn
in the process, in order.

The figures are the same either way: a worker calls the very plotting function with the same
(pickled) arguments, with matplotlib's Agg backend and default settings
(``tests/test_figure_jobs.py`` compares the PNG bytes).
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import sys
import threading
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any, TypeVar

__all__ = ["FigureJobs", "available_cpus"]

T = TypeVar("T")


def available_cpus() -> int:
    """CPUs this process may run on (its affinity mask where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def _prepare_worker(one_at_a_time: Any = None) -> None:
    """Worker initializer: ignore Ctrl-C (the main process handles it and shuts the workers
    down), then import matplotlib (Agg) and the plotting modules ahead of the first figure.

    ``one_at_a_time`` (a lock shared by the workers) makes them import one after the other: two
    workers importing at once, beside the episode, make three busy processes on a 2-core
    machine, and the episode's share of a core drops to about two thirds for ~0.6 s; one at a
    time, the episode keeps its core (the figures are needed seconds later).
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    with one_at_a_time if one_at_a_time is not None else contextlib.nullcontext():
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot  # the ~0.6 s import, done while the episode runs

        import qpflip.app.plots  # noqa: F401  (the plotting functions and their imports)


def _start_method() -> str:
    """``"fork"`` on Linux while this process runs a single thread (the workers then inherit its
    imports: numpy, qpflip; ~0.6 s each not paid again), else ``"spawn"``."""
    return "fork" if sys.platform.startswith("linux") and threading.active_count() == 1 else "spawn"


def _ready() -> int:
    return os.getpid()


class FigureJobs:
    """Runs figure functions in ``workers`` processes (forked where :func:`_start_method` allows,
    else spawned), or in this process if 0.

    Use as a context manager around the episode and the writing of its files: the workers start
    (and import matplotlib) on entry; :meth:`submit` hands a figure to them and returns a
    :class:`~concurrent.futures.Future` of its path; the exit waits for every figure, or, when
    the block raised (Ctrl-C included), cancels the figures not started and ends the workers.

    Args:
        workers: Worker processes (0: draw each figure in this process, at :meth:`submit`).

    Raises:
        ValueError: ``workers`` < 0.
    """

    def __init__(self, workers: int = 0) -> None:
        if workers < 0:
            raise ValueError(f"workers must be >= 0, got {workers}")
        self.workers = workers
        self._pool: ProcessPoolExecutor | None = None

    @classmethod
    def auto(cls, figures: int) -> FigureJobs:
        """``figures`` workers when they can be forked (Linux, this process single-threaded: they
        inherit its imports), a second CPU is free to take them and matplotlib is not yet
        imported here; otherwise none.

        A spawned worker would import numpy, Pinocchio, qpflip and matplotlib afresh (~1.5-2 s of
        CPU each, about what it saves) and the main module again (Python's "safe importing of
        main module" rule), so :meth:`auto` never spawns; ``FigureJobs(n)`` does where it cannot
        fork.
        """
        if figures <= 0 or available_cpus() < 2 or "matplotlib.pyplot" in sys.modules:
            return cls(0)
        return cls(figures if _start_method() == "fork" else 0)

    def __enter__(self) -> FigureJobs:
        if self.workers and self._pool is None:
            context = multiprocessing.get_context(_start_method())
            self._pool = ProcessPoolExecutor(
                max_workers=self.workers,
                mp_context=context,
                initializer=_prepare_worker,
                initargs=(context.Lock(),),
            )
            for _ in range(self.workers):  # one start-up job per worker: all of them start now
                self._pool.submit(_ready)
        return self

    @property
    def parallel(self) -> bool:
        """Whether jobs go to worker processes (started, and not broken); else they run here."""
        return self._pool is not None

    def submit(self, draw: Callable[..., T], *args: Any, **kwargs: Any) -> Future[T]:
        """Draw one figure: ``draw(*args, **kwargs)`` (a module-level function returning the
        written path; its arguments are pickled to a worker), or run another job of the files'
        (:class:`~qpflip.app.csv_prefetch.CsvPrefetch`: a log's CSV text). In-process jobs run
        now, and their exception is raised here; a worker's is raised by ``Future.result()``. If
        the workers are gone (one died or could not start), this and later jobs run here."""
        if self._pool is not None:
            try:
                return self._pool.submit(draw, *args, **kwargs)
            except BrokenProcessPool:  # a worker died (or could not start): draw here from now on
                self._pool.shutdown(wait=False, cancel_futures=True)
                self._pool = None
        future: Future[T] = Future()
        future.set_result(draw(*args, **kwargs))
        return future

    def close(self, cancel: bool = False) -> None:
        """Wait for the figures (or, with ``cancel``, for only those already being drawn) and end
        the workers (idempotent)."""
        pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=cancel)

    def __exit__(self, exc_type: object, *rest: object) -> None:
        self.close(cancel=exc_type is not None)
