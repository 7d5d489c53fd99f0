"""The robustness sweep: many books x stage-config variants through the whole simulated flip.

Each (variant, book) pair runs :func:`qpflip.app.episodes.run_sim_episode` (no camera: Shape Control
holds the lifted page) in a worker process, or on a Dask cluster, and becomes one
:class:`SweepRow`, appended and flushed to ``<out>/sweep.csv`` as soon as it finishes. A rerun
with the same folder skips the pairs already there. A pair is keyed by its variant name, book
name and :func:`config_hash` (the book's parameters, the stage config and the episode's
``max_duration``), so a changed book or config runs again instead of reusing an old row. The
hash covers the inputs, not the code: after changing the controller, sweep into a new folder.

The judgement reads the simulator's truth after the fact (the predicted critical force, the
page's contact state); the controller never sees it.
"""

from __future__ import annotations

import csv
import math
import os
import signal
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from qpflip.app.sweep_rows import (
    SweepRow,
    SweepTask,
    config_hash,
    episode_row,
    error_row,
    read_rows,
    resume_plan,
    row_to_cells,
)
from qpflip.control.stage_config import StageConfig
from qpflip.errors import ConfigError, QpflipError
from qpflip.sim.books import Book

CSV_NAME = "sweep.csv"
"""The rows' file inside the output folder."""


DEFAULT_MAX_DURATION = 300.0
"""Longest simulated episode per pair [s] (the issue's ``ControllerConfig(max_duration=300)``)."""


@dataclass(frozen=True)
class SweepConfig:
    """What a sweep runs and where.

    Attributes:
        books: The books.
        variants: ``(name, StageConfig)`` pairs; every book runs with every variant.
        out: Output folder (``sweep.csv``, ``summary.md``, the figures).
        max_duration: Longest simulated episode per pair [s].
        jobs: Worker processes (local runs).
        scheduler: A Dask scheduler address (``tcp://host:8786``): run there instead of locally.
        scheduler_timeout: How long to try to reach the scheduler [s].
        robot_file: The robot file (``--config``); None: the packaged ``robots/ur5.toml``.
    """

    books: tuple[Book, ...]
    variants: tuple[tuple[str, StageConfig], ...] = (("default", StageConfig()),)
    out: Path = Path("runs/sweep")
    max_duration: float = DEFAULT_MAX_DURATION
    jobs: int = field(default_factory=lambda: os.cpu_count() or 1)
    scheduler: str | None = None
    scheduler_timeout: float = 20.0
    robot_file: Path | None = None

    def __post_init__(self) -> None:
        if not self.books:
            raise ConfigError("a sweep needs at least one book")
        if not self.variants:
            raise ConfigError("a sweep needs at least one stage config variant")
        names = [n for n, _ in self.variants]
        if len(set(names)) != len(names):
            raise ConfigError(f"variant names must be unique, got {names}")
        books = [b.name for b in self.books]
        if len(set(books)) != len(books):
            raise ConfigError("book names must be unique: they key the sweep's rows")
        if not (math.isfinite(self.max_duration) and self.max_duration > 0):
            raise ConfigError(f"max_duration must be finite and > 0, got {self.max_duration}")
        if self.jobs < 1:
            raise ConfigError(f"jobs must be >= 1, got {self.jobs}")

    @property
    def csv_path(self) -> Path:
        """``<out>/sweep.csv``."""
        return Path(self.out) / CSV_NAME

    def tasks(self) -> list[SweepTask]:
        """Every (variant, book) pair, variant-major."""
        path = str(Path(self.robot_file).resolve()) if self.robot_file is not None else None
        text = Path(self.robot_file).read_text() if self.robot_file is not None else None
        return [
            SweepTask(
                name,
                cfg,
                book,
                self.max_duration,
                config_hash(book, cfg, self.max_duration, text),
                path,
                text,
            )
            for name, cfg in self.variants
            for book in self.books
        ]


"""The CSV header."""


# --- workers ------------------------------------------------------------------------------------
_WORKER = threading.local()
"""Per worker thread (one per process in a pool): the robot description and its kinematics,
built once and reused by every pair that worker runs. Private; never shared between threads."""


def _worker_models(robot_file: str | None = None, robot_toml: str | None = None) -> tuple[Any, Any]:
    """(robot, kinematics) of the packaged robot file, or of ``robot_toml`` (read from ``robot_file``)."""
    cache = getattr(_WORKER, "models", None)
    if cache is None:
        cache = _WORKER.models = {}
    key = (robot_file, robot_toml)
    if key not in cache:
        import tomllib

        from qpflip.config import load_robot_config, parse_robot_config
        from qpflip.servo.robot import FingerRobot

        if robot_toml is None:
            robot = load_robot_config()
        else:
            robot = parse_robot_config(
                tomllib.loads(robot_toml), source=Path(robot_file) if robot_file else None
            )
        cache[key] = (robot, FingerRobot(robot))
    return cache[key]


def init_worker() -> None:
    """Process-pool initializer: leave Ctrl-C to the parent, build the robot models once."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _worker_models()


def run_task(task: SweepTask) -> SweepRow:
    """Run one pair in this process (what a worker does). An episode that raises gives an
    ``error`` row rather than ending the sweep.

    Args:
        task: The pair.

    Returns:
        Its row.
    """
    from qpflip.app.episodes import run_sim_episode
    from qpflip.control.controller import ControllerConfig

    t0 = time.perf_counter()
    try:
        robot, kinematics = (
            _worker_models() if task.robot_toml is None else _worker_models(task.robot_file, task.robot_toml)
        )
        episode = run_sim_episode(
            task.book,
            robot=robot,
            kinematics=kinematics,
            stage_config=task.stage_config,
            controller_config=ControllerConfig(max_duration=task.max_duration),
        )
        return episode_row(task, episode, time.perf_counter() - t0)
    except Exception as exc:
        return error_row(task, exc, time.perf_counter() - t0)


def _run_local(tasks: Sequence[SweepTask], jobs: int, notify: Callable[[str], None]) -> Iterator[SweepRow]:
    """Rows as they finish, from a pool of ``jobs`` spawned worker processes. On Ctrl-C the
    pairs not started are cancelled and the running ones are finished and yielded (a second
    Ctrl-C abandons them), then KeyboardInterrupt is raised again."""
    import multiprocessing

    pool = ProcessPoolExecutor(
        max_workers=jobs, mp_context=multiprocessing.get_context("spawn"), initializer=init_worker
    )
    pending: set[Future[SweepRow]] = {pool.submit(run_task, t) for t in tasks}
    try:
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for f in done:
                yield f.result()
    except KeyboardInterrupt:
        running = {f for f in pending if not f.cancel()}
        notify(
            f"interrupted: finishing the {len(running)} pair(s) already handed to the workers "
            "(Ctrl-C again to abandon them)"
        )
        try:
            while running:
                done, running = wait(running, return_when=FIRST_COMPLETED)
                for f in done:
                    yield f.result()
        finally:
            pool.shutdown(wait=False, cancel_futures=True)
        raise
    finally:
        pool.shutdown(wait=False, cancel_futures=True)


def import_distributed() -> Any:
    """The ``distributed`` module, or a clear error saying how to install it.

    Raises:
        QpflipError: dask.distributed is not installed.
    """
    try:
        import distributed
    except ImportError:
        raise QpflipError('--scheduler needs dask.distributed: pip install "qpflip[cluster]"') from None
    return distributed


def _run_dask(
    tasks: Sequence[SweepTask], address: str, timeout: float, notify: Callable[[str], None]
) -> Iterator[SweepRow]:
    """Rows as they finish on the Dask cluster at ``address`` (one future per pair). The workers
    need qpflip installed (the same version). On Ctrl-C the remaining futures are cancelled."""
    distributed = import_distributed()
    try:
        client = distributed.Client(address, timeout=timeout)
    except (OSError, TimeoutError) as exc:
        raise QpflipError(
            f"cannot reach the Dask scheduler at {address}: {exc}; is it running "
            "(dask scheduler / dask worker), and is the address right?"
        ) from None
    try:
        futures = [client.submit(run_task, t, pure=False) for t in tasks]
        try:
            for f in distributed.as_completed(futures):
                yield f.result()
        except KeyboardInterrupt:
            notify("interrupted: cancelling the pairs still on the cluster")
            client.cancel(futures)
            raise
    finally:
        client.close()


@dataclass(frozen=True)
class SweepRun:
    """What one call of :func:`run_sweep` did.

    Attributes:
        csv_path: The rows' file.
        total: Pairs in the sweep. skipped: Already in the CSV (same key), not run.
        ran: Pairs run and written now. changed: Of those run, pairs whose variant and book were
            in the CSV with another config hash (their old rows stay, unused).
        retried: Rows of errors from a previous run, removed and run again.
        errors: Pairs of this run that raised (``error`` rows).
        elapsed_s: Host time of this call [s].
        keys: The keys of every pair of the sweep (what the report covers).
    """

    csv_path: Path
    total: int
    skipped: int
    ran: int
    changed: int
    retried: int
    errors: int
    elapsed_s: float
    keys: frozenset[tuple[str, str, str]]


def run_sweep(
    config: SweepConfig,
    progress: Callable[[int, int], None] | None = None,
    notify: Callable[[str], None] | None = None,
) -> SweepRun:
    """Run the pairs not yet in ``<out>/sweep.csv`` and append a row for each as it finishes.

    Args:
        config: Books, variants, folder, duration, jobs or scheduler.
        progress: Called with (pairs finished, pairs to run) after each row.
        notify: Called with one-line notes (what is skipped, interruptions); default: nothing.

    Returns:
        What was run and skipped.

    Raises:
        ConfigError: The folder is not writable, or holds a CSV of another format.
        QpflipError: The Dask scheduler cannot be reached, or dask is not installed.
        KeyboardInterrupt: After Ctrl-C, once the rows that finished are written (rerun to resume).
    """
    from qpflip.control.log import check_output_dir

    t0 = time.perf_counter()
    say = notify or (lambda _msg: None)
    check_output_dir(config.out)
    path = config.csv_path
    tasks = config.tasks()
    plan = resume_plan(path, tasks)
    todo, skipped, changed, retried = plan.todo, plan.skipped, plan.changed, plan.retried
    if skipped:
        say(f"{skipped} of {len(tasks)} pairs already in {path}: skipped")
    if changed:
        say(f"{changed} pair(s) are in {path} with another book/stage config/max-duration: run again")
    if retried:
        say(f"{retried} row(s) of errors or interruptions from an earlier run removed: run again")
    ran = errors = 0
    if todo:
        where = (
            f"on the Dask cluster at {config.scheduler}"
            if config.scheduler
            else f"on {min(config.jobs, len(todo))} worker process(es)"
        )
        say(f"running {len(todo)} pair(s) {where}")
        rows = (
            _run_dask(todo, config.scheduler, config.scheduler_timeout, say)
            if config.scheduler
            else _run_local(todo, min(config.jobs, len(todo)), say)
        )
        with path.open("a", newline="") as fh:
            writer = csv.writer(fh)
            for row in rows:
                if row.outcome == "interrupted":  # not the book's doing: run again next time
                    continue
                writer.writerow(row_to_cells(row))
                fh.flush()
                ran += 1
                errors += row.outcome == "error"
                if progress:
                    progress(ran, len(todo))
    return SweepRun(
        path,
        len(tasks),
        skipped,
        ran,
        changed,
        retried,
        errors,
        time.perf_counter() - t0,
        frozenset(t.key for t in tasks),
    )


def sweep_rows(run: SweepRun) -> list[SweepRow]:
    """The CSV's rows of the sweep's pairs (rows of other configs in the same file left out)."""
    latest = {r.key: r for r in read_rows(run.csv_path) if r.key in run.keys}
    return list(latest.values())
