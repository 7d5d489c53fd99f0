"""The log's CSV text formatted in batches elsewhere while the episode runs (app/csv_prefetch.py):
the file is byte for byte the one formatted at the end, whatever the batches' fate."""

from __future__ import annotations

import math
from concurrent.futures import Future, ThreadPoolExecutor

import numpy as np
import pytest

from qpflip.app.csv_prefetch import CsvPrefetch
from qpflip.control.log import COLUMNS, EpisodeLog, csv_text


def _rows(n: int, seed: int = 0) -> list[tuple]:
    """Rows shaped like the controller's: floats (some NaN, inf, tiny, huge), None, ints and
    strings that need quoting."""
    g = np.random.default_rng(seed)
    words = ["press", "rub", "a,b", 'say "x"', "", "line\nbreak"]
    out = []
    for _ in range(n):
        row = []
        for _ in COLUMNS:
            pick = int(g.integers(0, 6))
            if pick == 0:
                row.append(None)
            elif pick == 1:
                row.append(words[int(g.integers(0, len(words)))])
            elif pick == 2:
                row.append(int(g.integers(-5, 5)))
            elif pick == 3:
                row.append(float(g.choice([math.nan, math.inf, -0.0, 5e-324, 1.7e308])))
            else:
                row.append(float(g.normal() * 10.0 ** g.integers(-12, 12)))
        out.append(tuple(row))
    return out


def _saved(log: EpisodeLog, folder) -> bytes:
    folder.mkdir()
    return log.save(folder, "log")["log"].read_bytes()


def test_batches_formatted_by_workers_give_the_same_file(tmp_path):
    rows = _rows(230)
    plain = EpisodeLog(rows=list(rows))
    log = EpisodeLog()
    with ThreadPoolExecutor(2) as pool:
        prefetch = CsvPrefetch(log, pool, batch=32)
        for row in rows:  # as the controller logs them, polled every cycle
            log.rows.append(row)
            prefetch.poll()
        covered, text = prefetch.prefix()
        assert covered == 224 and text == csv_text(rows[:224])  # 7 full batches, the rest not sent
        assert _saved(log, tmp_path / "a") == _saved(plain, tmp_path / "b")


class _FailingJobs:
    """Runs each job now; the ``fail``-th fails (as a dead worker's batch does)."""

    def __init__(self, fail: int) -> None:
        self.fail, self.calls = fail, 0

    def submit(self, fn, *args):
        future: Future = Future()
        self.calls += 1
        if self.calls == self.fail:
            future.set_exception(RuntimeError("worker died"))
        else:
            future.set_result(fn(*args))
        return future


@pytest.mark.parametrize("fail", [1, 2, 4])
def test_a_failed_batch_and_those_after_it_are_formatted_by_save(tmp_path, fail):
    rows = _rows(100, seed=fail)
    log = EpisodeLog()
    prefetch = CsvPrefetch(log, _FailingJobs(fail), batch=25)
    for row in rows:
        log.rows.append(row)
        prefetch.poll()
    assert prefetch.prefix()[0] == 25 * (fail - 1)
    assert _saved(log, tmp_path / "a") == _saved(EpisodeLog(rows=list(rows)), tmp_path / "b")


def test_a_prefix_that_is_not_the_logs_is_ignored_and_bad_batches_refused(tmp_path):
    rows = _rows(10)
    log = EpisodeLog(rows=list(rows))
    log.csv_prefix = lambda: (11, "not these rows\r\n")  # more rows than the log holds
    assert _saved(log, tmp_path / "a") == _saved(EpisodeLog(rows=list(rows)), tmp_path / "b")
    with pytest.raises(ValueError, match="batch"):
        CsvPrefetch(EpisodeLog(), _FailingJobs(0), batch=0)


def test_rows_changed_after_their_batch_was_sent_are_formatted_again(tmp_path):
    rows = _rows(100, seed=9)
    log = EpisodeLog()
    with ThreadPoolExecutor(1) as pool:
        prefetch = CsvPrefetch(log, pool, batch=20)
        for row in rows:
            log.rows.append(row)
            prefetch.poll()
        log.rows[47] = (None,) * len(COLUMNS)  # an edit inside the third batch
        assert prefetch.prefix()[0] == 40
        edited = EpisodeLog(rows=list(log.rows))
        assert _saved(log, tmp_path / "a") == _saved(edited, tmp_path / "b")
        log.rows = log.rows[:10]  # a shorter log than was sent
        assert prefetch.prefix()[0] == 0
