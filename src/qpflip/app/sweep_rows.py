"""One (variant, book) pair of a sweep and its record: the task, its config hash, the CSV row, and the
resume plan that skips the pairs already recorded (``<out>/sweep.csv``, appended and flushed)."""

from __future__ import annotations

import csv
import hashlib
import json
import math
import os
import re
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

from qpflip.control.stage_config import StageConfig
from qpflip.errors import ConfigError
from qpflip.sim.books import Book

# Outcomes that are not a result of the book: not kept on resume, run again.
_RETRY_OUTCOMES = ("error", "interrupted")


# --- plan ---------------------------------------------------------------------------------------
def config_hash(
    book: Book, stage_config: StageConfig, max_duration: float, robot_toml: str | None = None
) -> str:
    """12 hex digits of SHA-256 over the book's parameters, the stage config and ``max_duration``
    (and the robot file's text when one was named with ``--config``; the packaged one is not
    hashed, so that earlier sweeps still resume)."""
    data: dict[str, Any] = {"book": asdict(book), "stage": asdict(stage_config), "max_duration": max_duration}
    if robot_toml is not None:
        data["robot"] = hashlib.sha256(robot_toml.encode()).hexdigest()
    blob = json.dumps(data, sort_keys=True, default=repr)
    return hashlib.sha256(blob.encode()).hexdigest()[:12]


@dataclass(frozen=True, slots=True)
class SweepTask:
    """One (variant, book) pair to run.

    Attributes:
        variant: The stage config's name. stage_config: The config.
        book: The book. max_duration: Longest simulated episode [s].
        config_hash: :func:`config_hash` of the three (four with a robot file).
        robot_file, robot_toml: The ``--config`` robot file's path and text (None: the packaged
            one); the text travels with the task, so a Dask worker needs no copy of the file.
    """

    variant: str
    stage_config: StageConfig
    book: Book
    max_duration: float
    config_hash: str
    robot_file: str | None = None
    robot_toml: str | None = None

    @property
    def key(self) -> tuple[str, str, str]:
        """(variant, book name, config hash): what a row is matched by on resume."""
        return (self.variant, self.book.name, self.config_hash)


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


COLUMNS: tuple[str, ...] = tuple(f.name for f in fields(SweepRow))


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


# -- judging a row (simulator truth, after the fact) ---------------------------------------

TOLERANCE = 0.15
"""Found 1P_des within +-15 % of the predicted critical force (the issue's criterion)."""


def limit_fault(row: SweepRow) -> bool:
    """The episode ended with the fault saying the force budget (``p_des_limit``) would be exceeded."""
    return row.outcome == "fault" and "p_des_limit" in row.reason


def within_tolerance(row: SweepRow, tolerance: float = TOLERANCE) -> bool:
    """Found 1P_des within ``tolerance`` of the predicted critical force."""
    return math.isfinite(row.rel_error) and abs(row.rel_error) <= tolerance


def outcome_label(row: SweepRow) -> str:
    """A short class of the outcome for grouping and figures ("done, held", "fault: contact lost")."""
    if row.outcome == "done":
        return "done, held" if row.held else "done, page not held"
    if row.outcome == "fault":
        return "fault: " + re.sub(r"\s*[=(][^ ]*[\d)]\)?", "", row.reason).strip()
    if row.outcome == "timeout":
        return "timeout (max_duration)"
    return row.outcome
