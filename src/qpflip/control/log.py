"""Episode logs: one row per control cycle, the stage events, and a summary (CSV + JSON).

Rows are kept in memory (a few hundred bytes each: an 80 s episode at 125 Hz is ~10k rows) and
written by :meth:`EpisodeLog.save`, which the controller calls on every exit path, so that an
interrupted or faulted run keeps everything it recorded.
"""

from __future__ import annotations

import csv
import json
import math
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


def check_output_dir(path: str | Path) -> Path:
    """Create ``path`` if needed and make sure it is writable, before any work starts.

    Raises:
        ConfigError: if the folder cannot be created or written.
    """
    p = Path(path)
    try:
        p.mkdir(parents=True, exist_ok=True)
        probe = p / ".qpflip-write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise ConfigError(f"output folder {str(p)!r} is not writable: {exc.strerror or exc}") from None
    return p


@dataclass
class EpisodeLog:
    """Per-cycle rows, events and summary values of one episode."""

    rows: list[tuple] = field(default_factory=list)
    events: list[dict[str, Any]] = field(default_factory=list)
    summary: dict[str, Any] = field(default_factory=dict)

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
        with paths["log"].open("w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(COLUMNS)
            writer.writerows(self.rows)
        paths["events"].write_text(json.dumps(self.events, indent=1, default=_json_default))
        paths["summary"].write_text(json.dumps(self.summary, indent=1, default=_json_default))
        return paths


def _json_default(value: Any) -> Any:
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if hasattr(value, "value"):  # enums
        return value.value
    return str(value)
