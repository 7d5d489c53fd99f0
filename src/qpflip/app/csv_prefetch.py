"""An episode log's CSV text formatted in figure workers while the episode runs (issue 15).

Writing a log takes ~0.3-0.6 s, almost all of it Python's float formatting (~280k values for the
demo's 7664 rows), at the end of the command, when two figure workers are drawing on the two
cores as well. During the episode the second core is mostly idle: :class:`CsvPrefetch` hands
each full batch of rows to a worker as soon as the controller has logged it, and
:meth:`~qpflip.control.log.EpisodeLog.save` writes the texts the workers returned, then formats
only the rows after them. The file is byte for byte the same (``tests/test_csv_prefetch.py``);
a batch whose worker failed or was cancelled is formatted in the process, so no row can be
lost.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import Future
from typing import Any, Protocol, TypeVar

from qpflip.control.log import EpisodeLog, csv_text

__all__ = ["CsvPrefetch", "Jobs"]

T = TypeVar("T")


class Jobs(Protocol):
    """Where the batches go: :class:`~qpflip.app.figure_jobs.FigureJobs`, or any executor."""

    def submit(self, fn: Callable[..., T], /, *args: Any) -> Future[T]: ...


class CsvPrefetch:
    """Formats ``log``'s rows in batches of ``batch`` on ``jobs``' workers, as they are logged.

    Installs itself as the log's ``csv_prefix``; call :meth:`poll` as the episode runs (each
    cycle: a length test unless a batch is full).

    Args:
        log: The episode's log (its rows must only grow: a controller's log does).
        jobs: Where the batches are formatted: a started
            :class:`~qpflip.app.figure_jobs.FigureJobs` with workers (its ``parallel``), or an
            executor.
        batch: Rows per batch.

    Raises:
        ValueError: ``batch`` < 1.
    """

    def __init__(self, log: EpisodeLog, jobs: Jobs, batch: int = 2048) -> None:
        if batch < 1:
            raise ValueError(f"batch must be >= 1 row, got {batch}")
        self.log, self.batch = log, batch
        self._jobs = jobs
        self._submitted = 0
        # (the batch's rows, the future of their text), in order
        self._futures: list[tuple[list[tuple], Future[str]]] = []
        log.csv_prefix = self.prefix

    def poll(self) -> None:
        """Hand every full batch not yet handed out to a worker."""
        rows = self.log.rows
        while len(rows) - self._submitted >= self.batch:
            end = self._submitted + self.batch
            batch = rows[self._submitted : end]
            self._futures.append((batch, self._jobs.submit(csv_text, batch)))
            self._submitted = end

    def prefix(self) -> tuple[int, str]:
        """``(n, text)``: the rows formatted by the workers, from the first up to the first batch
        that failed or whose rows are no longer the log's (the very row objects, checked one by
        one), and their CSV text. Waits for the batches still being formatted (a worker that dies
        fails its batch rather than leave it waiting)."""
        rows = self.log.rows
        covered, parts = 0, []
        for batch, future in self._futures:
            end = covered + len(batch)
            if len(rows) < end or any(a is not b for a, b in zip(rows[covered:end], batch)):
                break  # the log was changed since: save() formats these rows itself
            try:
                parts.append(future.result())
            except Exception:  # failed or cancelled (worker gone, pool shut down): save() formats the rest
                break
            covered = end
        return covered, "".join(parts)
