"""Episode logs: one row per control cycle, the stage events, and a summary (CSV + JSON).

Rows are kept in memory (a few hundred bytes each: an 80 s episode at 125 Hz is ~10k rows) and
written by :meth:`EpisodeLog.save`, which the controller calls on every exit path, so that an
interrupted or faulted run keeps everything it recorded.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from qpflip.errors import ConfigError, ShapeError

JOINT_COLUMNS = tuple(f"q{i}" for i in range(6)) + tuple(f"qd_cmd{i}" for i in range(6))
SCALAR_COLUMNS = (
    "t",
    "stage",
    "p_s",
    "p_dif",
    "t_s",
    "mu",
    "contact",
    "p_des",
    "alpha",
    "delta_alpha",
    "slide",
    "v_t",
    "v_v",
    "omega_x",
    "trial",
    "finger_x",
    "finger_y",
    "finger_z",
    "theta",
    "x_c",
    "solve_us",
    "step_us",
    "servo_status",
    "binding",
    "events",
)
COLUMNS = SCALAR_COLUMNS[:1] + JOINT_COLUMNS + SCALAR_COLUMNS[1:]
_N_SCALARS = len(SCALAR_COLUMNS) - 1


def check_output_dir(path: str | Path, force: bool = True) -> Path:
    """Create ``path`` if needed and make sure it is writable, before any work starts.

    Args:
        path: The folder.
        force: Allow a folder that already holds files (they are overwritten by name); without it
            such a folder is refused, so that no earlier run is overwritten by accident.

    Raises:
        ConfigError: the folder cannot be created or written, or holds files and not ``force``.
    """
    p = Path(path)
    if not force and p.is_dir() and any(p.iterdir()):
        raise ConfigError(
            f"output folder {str(p)!r} is not empty: pass --force to overwrite its files, or choose "
            "another --out"
        )
    try:
        p.mkdir(parents=True, exist_ok=True)
        probe = p / ".qpflip-write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise ConfigError(f"output folder {str(p)!r} is not writable: {exc.strerror or exc}") from None
    return p


def csv_text(rows: Sequence[tuple]) -> str:
    """``rows`` as the CSV text that :meth:`EpisodeLog.save` writes for them (the csv module's
    default dialect: ``\r\n`` line ends); the text of consecutive row ranges, joined, is the
    text of all of them."""
    buffer = io.StringIO()
    csv.writer(buffer).writerows(rows)
    return buffer.getvalue()


@dataclass
class EpisodeLog:
    """Per-cycle rows, events and summary values of one episode.

    ``csv_prefix``, when set, is asked by :meth:`save` for the CSV text of the log's first rows
    already formatted elsewhere (a figure worker during the episode,
    :class:`qpflip.app.csv_prefetch.CsvPrefetch`): it returns ``(n, text)``, ``text`` being
    :func:`csv_text` of ``rows[:n]``; :meth:`save` formats the rest. The file is the same.
    """

    rows: list[tuple] = field(default_factory=list)
    events: list[dict[str, Any]] = field(default_factory=list)
    summary: dict[str, Any] = field(default_factory=dict)
    csv_prefix: Callable[[], tuple[int, str]] | None = field(default=None, repr=False, compare=False)

    def append(self, values: dict[str, Any], q: np.ndarray, qd_cmd: np.ndarray) -> None:
        """Add one cycle (``values`` holds the scalar columns; missing ones are blank)."""
        row = [values.get("t")] + q.tolist() + qd_cmd.tolist() + [values.get(c) for c in SCALAR_COLUMNS[1:]]
        self.rows.append(tuple(row))

    def append_row(self, t: float, q: np.ndarray, qd_cmd: np.ndarray, scalars: tuple) -> None:
        """Add one cycle from values already in column order: the per-cycle path of the controller.

        Args:
            t: The cycle's time [s].
            q, qd_cmd: (6,) float arrays.
            scalars: One value (or None) per column of ``SCALAR_COLUMNS[1:]``, in that order.

        Raises:
            ShapeError: ``scalars`` does not have one value per scalar column.
        """
        if len(scalars) != _N_SCALARS:
            raise ShapeError(f"a log row needs {_N_SCALARS} scalar values after t, got {len(scalars)}")
        self.rows.append((t, *q.tolist(), *qd_cmd.tolist(), *scalars))

    def column(self, name: str) -> np.ndarray:
        """One column as an array (floats where possible)."""
        i = COLUMNS.index(name)
        values = [r[i] for r in self.rows]
        try:
            return np.array([math.nan if v is None else v for v in values], dtype=float)
        except (TypeError, ValueError):
            return np.array(values, dtype=object)

    def save(self, folder: str | Path, stem: str = "episode") -> dict[str, Path]:
        """Write ``<stem>.csv``, ``<stem>_events.json`` and ``<stem>_summary.json``."""
        folder = Path(folder)
        paths = {
            "log": folder / f"{stem}.csv",
            "events": folder / f"{stem}_events.json",
            "summary": folder / f"{stem}_summary.json",
        }
        covered, text = self.csv_prefix() if self.csv_prefix is not None else (0, "")
        if not 0 <= covered <= len(self.rows):  # (not this log's rows: format them all here)
            covered, text = 0, ""
        with paths["log"].open("w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(COLUMNS)
            fh.write(text)
            writer.writerows(self.rows[covered:] if covered else self.rows)
        write_json(paths["events"], self.events)
        write_json(paths["summary"], self.summary)
        return paths


def json_value(value: Any) -> Any:
    """``value`` as plain JSON data: NaN and infinities become ``None`` (JSON has neither),
    numpy scalars and arrays plain numbers and lists, enums their value, paths and anything
    else their text; dicts, lists and tuples element by element."""
    if isinstance(value, dict):
        return {str(k): json_value(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_value(v) for v in value]
    if isinstance(value, np.ndarray):
        return [json_value(v) for v in value.tolist()]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if value is None or isinstance(value, str):
        return value
    if hasattr(value, "value"):  # enums
        return json_value(value.value)
    return str(value)


def write_json(path: str | Path, data: Any) -> Path:
    """Write ``data`` as strict JSON (:func:`json_value`; ``allow_nan=False`` proves no NaN is left)."""
    path = Path(path)
    path.write_text(json.dumps(json_value(data), indent=1, allow_nan=False) + "\n")
    return path
