"""Timing statistics for benchmarks: median, p95, p99, max and overruns against cycle budgets."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TimingStats:
    """Statistics of a series of durations, in microseconds."""

    n: int
    median_us: float
    p95_us: float
    p99_us: float
    max_us: float
    overruns_2ms: int
    overruns_8ms: int

    @classmethod
    def from_seconds(cls, durations: np.ndarray) -> TimingStats:
        """Summarise durations given in seconds."""
        us = np.asarray(durations, dtype=float) * 1e6
        if us.size == 0:
            raise ValueError("no durations to summarise")
        p50, p95, p99 = np.percentile(us, [50, 95, 99])
        return cls(
            int(us.size),
            float(p50),
            float(p95),
            float(p99),
            float(us.max()),
            int((us > 2000).sum()),
            int((us > 8000).sum()),
        )

    def row(self) -> list[str]:
        """Cells for a Markdown table: median, p95, p99, max, overruns 2 ms, overruns 8 ms."""
        return [
            f"{self.median_us:.1f}",
            f"{self.p95_us:.1f}",
            f"{self.p99_us:.1f}",
            f"{self.max_us:.1f}",
            str(self.overruns_2ms),
            str(self.overruns_8ms),
        ]


def markdown_table(header: list[str], rows: list[list[str]]) -> str:
    """A GitHub-flavoured Markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)
