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
import hashlib
import json
import math
import os
import signal
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from qpflip.app.tables import build_dataclass, did_you_mean, read_toml
from qpflip.control.stage_config import StageConfig
from qpflip.errors import ConfigError, QpflipError
from qpflip.sim.books import BOOKS, Book, random_books

CSV_NAME = "sweep.csv"
"""The rows' file inside the output folder."""

BOOK_FILE_EXTRA_KEYS = ("predicted_counts", "observed")
"""Keys a book file may hold besides :class:`Book` fields (notes, ignored)."""

DEFAULT_MAX_DURATION = 300.0
"""Longest simulated episode per pair [s] (the issue's ``ControllerConfig(max_duration=300)``)."""

# Outcomes that are not a result of the book: not kept on resume, run again.
_RETRY_OUTCOMES = ("error", "interrupted")


# --- book sources -------------------------------------------------------------------------------
def preset_books() -> list[Book]:
    """The seven books of the paper's Table I (:data:`qpflip.sim.books.BOOKS`)."""
    return list(BOOKS.values())


def sweep_random_books(n: int, seed: int) -> list[Book]:
    """``n`` random books of generator ``seed`` (:func:`qpflip.sim.books.random_books`).

    Raises:
        ConfigError: ``n < 1`` or ``seed < 0``.
    """
    if n < 1 or seed < 0:
        raise ConfigError(f"need at least one random book and a seed >= 0, got n={n}, seed={seed}")
    return random_books(n, seed)


def load_books_file(path: str | Path) -> list[Book]:
    """The books of a TOML file: a ``[[book]]`` array of tables with :class:`Book` fields.

    ``predicted_counts`` and ``observed`` (notes, as in ``random24.toml``) are allowed and ignored;
    ``table_i`` is optional.

    Args:
        path: The book file.

    Returns:
        The books, in file order.

    Raises:
        ConfigError: The file is missing or not TOML; no ``[[book]]`` tables; an unknown key
            (with a "did you mean"); a missing key or a value of the wrong type (naming the book
            and the key); a book outside the physical ranges; two books with one name.
    """
    p = Path(path)
    data = read_toml(p, "book file")
    for key in data:
        if key != "book":
            raise ConfigError(
                f"{p}: unknown top-level key {key!r}{did_you_mean(key, ['book'])} "
                "(a book file holds [[book]] tables)"
            )
    tables = data.get("book")
    if not isinstance(tables, list) or not tables or not all(isinstance(t, dict) for t in tables):
        raise ConfigError(f"{p}: no books; write one [[book]] table per book (Book fields as keys)")
    books: list[Book] = []
    for i, table in enumerate(tables, 1):
        label = f"book {table['name']!r}" if isinstance(table.get("name"), str) else f"book #{i}"
        book = build_dataclass(Book, table, where=f"{p}: {label}", ignore=BOOK_FILE_EXTRA_KEYS)
        if any(b.name == book.name for b in books):
            raise ConfigError(f"{p}: book name {book.name!r} is used twice; names key the sweep's rows")
        books.append(book)
    return books


# --- plan ---------------------------------------------------------------------------------------
def config_hash(book: Book, stage_config: StageConfig, max_duration: float) -> str:
    """12 hex digits of SHA-256 over the book's parameters, the stage config and ``max_duration``."""
    blob = json.dumps(
        {"book": asdict(book), "stage": asdict(stage_config), "max_duration": max_duration},
        sort_keys=True,
        default=repr,
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:12]


@dataclass(frozen=True, slots=True)
class SweepTask:
    """One (variant, book) pair to run.

    Attributes:
        variant: The stage config's name. stage_config: The config.
        book: The book. max_duration: Longest simulated episode [s].
        config_hash: :func:`config_hash` of the three.
    """

    variant: str
    stage_config: StageConfig
    book: Book
    max_duration: float
    config_hash: str

    @property
    def key(self) -> tuple[str, str, str]:
        """(variant, book name, config hash): what a row is matched by on resume."""
        return (self.variant, self.book.name, self.config_hash)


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
    """

    books: tuple[Book, ...]
    variants: tuple[tuple[str, StageConfig], ...] = (("default", StageConfig()),)
    out: Path = Path("runs/sweep")
    max_duration: float = DEFAULT_MAX_DURATION
    jobs: int = field(default_factory=lambda: os.cpu_count() or 1)
    scheduler: str | None = None
    scheduler_timeout: float = 20.0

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
        return [
            SweepTask(name, cfg, book, self.max_duration, config_hash(book, cfg, self.max_duration))
            for name, cfg in self.variants
            for book in self.books
        ]


# --- rows ---------------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class SweepRow:
    """One finished pair: the book, its label, what the episode did (a CSV row).

    Missing values are NaN (floats) or None and are written as empty cells.

    Attributes:
        variant, book: Names. length .. table_i: the :class:`Book` parameters. stiffness_class.
        predicted_counts: The model's critical force at the nominal press point [counts].
        p_des_limit: The variant's force budget [counts]. feasible: predicted <= p_des_limit.
        found_p_des_1: 1P_des at the end of Rub [counts]. rel_error: (found - predicted) / predicted.
        outcome: done, fault, tripped, timeout, backend_fault or error. reason: why it ended.
        last_stage: The stage the episode was in when it ended (press, rub, return, up, shape).
        trials: Rub trials started. joint_limit_violations: Cycles x joints outside the limits.
        max_p_s: Largest measured P_s [counts]. p_max: The variant's ceiling [counts].
        held: Done, in contact on every Shape Control cycle and the page still lifted at the end.
        sim_time_s, wall_time_s: Simulated and host time of the episode [s].
        config_hash: :func:`config_hash` of the pair.
    """

    variant: str
    book: str
    length: float
    width: float
    bending_stiffness: float
    grammage: float
    mu_finger_static: float
    mu_finger_kinetic: float
    mu_paper_static: float
    mu_paper_kinetic: float
    support_modulus: float
    table_i: float
    stiffness_class: str
    predicted_counts: float
    p_des_limit: float
    feasible: bool
    found_p_des_1: float
    rel_error: float
    outcome: str
    reason: str
    last_stage: str
    trials: int | None
    joint_limit_violations: int | None
    max_p_s: float
    p_max: float
    held: bool
    sim_time_s: float
    wall_time_s: float
    config_hash: str

    @property
    def key(self) -> tuple[str, str, str]:
        """(variant, book name, config hash)."""
        return (self.variant, self.book, self.config_hash)

    @property
    def success(self) -> bool:
        """Done with the page held."""
        return self.outcome == "done" and self.held


COLUMNS: tuple[str, ...] = tuple(f.name for f in fields(SweepRow))
"""The CSV header."""

_BOOK_PARAMS = (
    "length",
    "width",
    "bending_stiffness",
    "grammage",
    "mu_finger_static",
    "mu_finger_kinetic",
    "mu_paper_static",
    "mu_paper_kinetic",
    "support_modulus",
    "table_i",
)


def _num(x: Any) -> float:
    try:
        return float(x) if x is not None else math.nan
    except (TypeError, ValueError):
        return math.nan


def _base_row(task: SweepTask) -> dict[str, Any]:
    from qpflip.sim.feasibility import feasibility

    book, cfg = task.book, task.stage_config
    label = feasibility(book, cfg.p_des_limit)
    row: dict[str, Any] = {
        "variant": task.variant,
        "book": book.name,
        "stiffness_class": book.stiffness_class,
        "predicted_counts": label.predicted_counts,
        "p_des_limit": cfg.p_des_limit,
        "feasible": label.feasible,
        "p_max": cfg.p_max,
        "config_hash": task.config_hash,
    }
    row.update({k: float(getattr(book, k)) for k in _BOOK_PARAMS})
    return row


def _last_stage(stages: Iterable[Any]) -> str:
    """The last stage of the log that is not a terminal or stopping row."""
    last = ""
    for s in stages:
        if isinstance(s, str) and s not in ("stopping", "done", "fault"):
            last = s
    return last


def episode_row(task: SweepTask, episode: Any, wall_time: float) -> SweepRow:
    """Judge one finished :class:`~qpflip.app.episodes.SimEpisode` as a row.

    Args:
        task: The pair it ran.
        episode: The episode (its summary, log and the backend's page state).
        wall_time: Host time of the pair [s].

    Returns:
        The row.
    """
    import numpy as np

    s = episode.summary
    base = _base_row(task)
    found = _num(s.get("p_des_1"))
    predicted = base["predicted_counts"]
    stage = episode.log.column("stage")
    in_shape = np.array([x == "shape" for x in stage], dtype=bool)
    contact = np.asarray(episode.log.column("contact"), dtype=float)[in_shape]
    held = bool(
        s["outcome"] == "done"
        and in_shape.any()
        and np.all(contact == 1.0)
        and episode.backend.contact.separated
    )
    trials = s.get("rub_trials")
    return SweepRow(
        **base,
        found_p_des_1=found,
        rel_error=(found - predicted) / predicted if math.isfinite(found) and predicted > 0 else math.nan,
        outcome=str(s["outcome"]),
        reason=str(s["reason"]),
        last_stage=_last_stage(stage),
        trials=int(trials) if trials is not None else None,
        joint_limit_violations=int(s["joint_limit_violations"]),
        max_p_s=_num(s.get("max_p_s")),
        held=held,
        sim_time_s=_num(s.get("duration_s")),
        wall_time_s=wall_time,
    )


def error_row(task: SweepTask, exc: BaseException, wall_time: float) -> SweepRow:
    """The row of a pair whose episode raised (outcome ``error``; run again on resume)."""
    return SweepRow(
        **_base_row(task),
        found_p_des_1=math.nan,
        rel_error=math.nan,
        outcome="error",
        reason=f"{type(exc).__name__}: {exc}".replace("\n", " "),
        last_stage="",
        trials=None,
        joint_limit_violations=None,
        max_p_s=math.nan,
        held=False,
        sim_time_s=math.nan,
        wall_time_s=wall_time,
    )


# --- workers ------------------------------------------------------------------------------------
_WORKER = threading.local()
"""Per worker thread (one per process in a pool): the robot description and its kinematics,
built once and reused by every pair that worker runs. Private; never shared between threads."""


def _worker_models() -> tuple[Any, Any]:
    models = getattr(_WORKER, "models", None)
    if models is None:
        from qpflip.config import load_robot_config
        from qpflip.servo.robot import FingerRobot

        robot = load_robot_config()
        models = _WORKER.models = (robot, FingerRobot(robot))
    return models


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
        robot, kinematics = _worker_models()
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


# --- the CSV ------------------------------------------------------------------------------------
def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "True" if value else "False"
    if isinstance(value, float):
        return "" if not math.isfinite(value) else f"{value:.10g}"
    return str(value)


def _parse(value: str, tp: Any) -> Any:
    if tp in ("float", float):
        return float(value) if value != "" else math.nan
    if tp in ("int | None", int):
        return int(value) if value != "" else None
    if tp in ("bool", bool):
        if value not in ("True", "False"):
            raise ValueError(f"not a boolean: {value!r}")
        return value == "True"
    return value


_TYPES = {f.name: f.type for f in fields(SweepRow)}


def row_to_cells(row: SweepRow) -> list[str]:
    """The CSV cells of a row (missing values: empty)."""
    return [_cell(getattr(row, c)) for c in COLUMNS]


def row_from_record(record: dict[str, str]) -> SweepRow:
    """A row from a ``csv.DictReader`` record.

    Raises:
        ValueError: A cell that does not parse as its column's type.
    """
    return SweepRow(**{c: _parse(record[c], _TYPES[c]) for c in COLUMNS})


def _drop_partial_last_line(path: Path) -> None:
    """A run killed mid-write can leave a line without its newline: cut it off."""
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        path.write_bytes(data[: data.rfind(b"\n") + 1])


def read_rows(path: str | Path) -> list[SweepRow]:
    """The rows of a sweep CSV (none if the file does not exist).

    Raises:
        ConfigError: The file has other columns (another qpflip version) or a row that does not
            parse; the message says to sweep into another folder.
    """
    p = Path(path)
    if not p.exists():
        return []
    with p.open(newline="") as fh:
        reader = csv.DictReader(fh)
        if tuple(reader.fieldnames or ()) != COLUMNS:
            raise ConfigError(
                f"{p} has other columns than this qpflip writes (an older version?): "
                "sweep into another --out folder, or move the file away"
            )
        rows = []
        for n, record in enumerate(reader, 2):
            try:
                rows.append(row_from_record(record))
            except (ValueError, TypeError, KeyError) as exc:
                raise ConfigError(
                    f"{p}, line {n}: cannot read the row ({exc}); fix or remove that line, "
                    "or sweep into another --out folder"
                ) from None
    return rows


def write_rows(path: str | Path, rows: Iterable[SweepRow]) -> None:
    """Write a sweep CSV with these rows (header first), replacing the file atomically."""
    path = Path(path)
    tmp = path.with_suffix(".csv.tmp")
    with tmp.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(COLUMNS)
        w.writerows(row_to_cells(r) for r in rows)
    os.replace(tmp, path)


# --- the sweep ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class ResumePlan:
    """What a sweep still has to run, given its CSV.

    Attributes:
        todo: The pairs without a row of the same key.
        skipped: Pairs with one (not run again).
        changed: Pairs of ``todo`` whose variant and book have a row with another config hash.
        retried: Rows of errors / interruptions removed from the CSV (their pairs are in ``todo``).
    """

    todo: list[SweepTask]
    skipped: int
    changed: int
    retried: int


def resume_plan(path: str | Path, tasks: Sequence[SweepTask]) -> ResumePlan:
    """Prepare the CSV at ``path`` for appending and say which pairs still have to run.

    A missing CSV is created with its header; a line cut off by a killed run is dropped; rows
    of pairs that raised or were interrupted are removed (they run again).

    Args:
        path: The sweep CSV.
        tasks: Every pair of the sweep.

    Returns:
        The plan.

    Raises:
        ConfigError: The CSV has other columns or an unreadable row.
    """
    path = Path(path)
    if path.exists():
        _drop_partial_last_line(path)
    existing = read_rows(path)
    kept = [r for r in existing if r.outcome not in _RETRY_OUTCOMES]
    retried = len(existing) - len(kept)
    if retried or not path.exists():
        write_rows(path, kept)  # a fresh header, or the CSV without the rows to retry
    done_keys = {r.key for r in kept}
    old_names = {(r.variant, r.book) for r in kept}
    todo = [t for t in tasks if t.key not in done_keys]
    changed = sum((t.variant, t.book.name) in old_names for t in todo)
    return ResumePlan(todo, len(tasks) - len(todo), changed, retried)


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
