"""qpflip sweep: book files, the resumable CSV, the report, Dask on loopback, the CLI's usage errors.

The sweeps here run a few books for a few simulated seconds only: they test the machinery
(parallel workers, append and resume, report), not the outcomes.
"""

from __future__ import annotations

import csv
import math
from dataclasses import replace

import pytest

from qpflip.app import sweep
from qpflip.app.cli import main
from qpflip.app.sweep import SweepConfig, run_sweep, sweep_rows
from qpflip.app.sweep_books import load_books_file
from qpflip.app.sweep_report import summarize, wilson_interval, write_report
from qpflip.app.sweep_rows import SweepRow, outcome_label, read_rows, resume_plan, write_rows
from qpflip.control.stage_config import StageConfig
from qpflip.errors import ConfigError, QpflipError
from qpflip.sim.books import BOOKS, random_books

SHORT = 3.0  # simulated seconds per pair: Press and the start of Rub


# --- Wilson -------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "k, n, low, high",
    [
        (81, 263, 0.2553, 0.3662),  # Newcombe (1998), Stat. Med. 17:857, table I, method 3
        (15, 148, 0.0624, 0.1605),  # ibid.
        (0, 10, 0.0, 0.2775),  # upper bound z^2 / (n + z^2)
        (10, 10, 0.7225, 1.0),
        (5, 10, 0.2366, 0.7634),
    ],
)
def test_wilson_interval_known_values(k, n, low, high):
    lo, hi = wilson_interval(k, n)
    assert lo == pytest.approx(low, abs=5e-5) and hi == pytest.approx(high, abs=5e-5)


def test_wilson_interval_edges():
    assert wilson_interval(0, 0) == (0.0, 1.0)
    lo, hi = wilson_interval(3, 7, z=2.576)
    assert lo < wilson_interval(3, 7)[0] < 3 / 7 < wilson_interval(3, 7)[1] < hi
    for bad in [(-1, 3), (4, 3), (1, -1)]:
        with pytest.raises(ValueError):
            wilson_interval(*bad)


# --- book files ---------------------------------------------------------------------------------
BOOK = """
[[book]]
name = "b1"
stiffness_class = "low"
length = 0.2
width = 0.15
bending_stiffness = 7.5e-05
grammage = 50
mu_finger_static = 1.0
mu_finger_kinetic = 0.95
mu_paper_static = 0.4
mu_paper_kinetic = 0.3
support_modulus = 6.0e5
predicted_counts = 2200      # notes: allowed, ignored
observed = "done"
"""


def test_book_file_loads_and_ignores_the_notes(tmp_path):
    path = tmp_path / "books.toml"
    path.write_text(BOOK + BOOK.replace('"b1"', '"b2"').replace("0.2\n", "0.25\n", 1))
    books = load_books_file(path)
    assert [b.name for b in books] == ["b1", "b2"]
    assert books[0].grammage == 50.0 and isinstance(books[0].grammage, float)
    assert books[1].length == 0.25 and math.isnan(books[0].table_i)


@pytest.mark.parametrize(
    "edit, message",
    [
        (
            ("bending_stiffness", "bending_stifness"),
            "book 'b1': unknown key 'bending_stifness'; did you mean 'bending_stiffness'?",
        ),
        (("observed", "observd"), "unknown key 'observd'; did you mean 'observed'?"),
        (("length = 0.2", 'length = "0.2"'), "book 'b1': length must be a number, got str '0.2'"),
        (('name = "b1"', "name = 7"), "book #1: name must be a string, got int 7"),
        (("grammage = 50\n", ""), "book 'b1': missing key(s) grammage"),
        (("bending_stiffness = 7.5e-05", "bending_stiffness = 7.5"), "outside the physical range"),
        (("[[book]]", "[[books]]"), "unknown top-level key 'books'; did you mean 'book'?"),
    ],
)
def test_bad_book_files_name_the_book_and_key(tmp_path, edit, message):
    path = tmp_path / "books.toml"
    path.write_text(BOOK.replace(*edit))
    with pytest.raises(ConfigError) as exc:
        load_books_file(path)
    assert message in str(exc.value) and str(path) in str(exc.value)


def test_shared_random24_file_loads():
    from pathlib import Path

    path = Path("/work/shared/books/random24.toml")
    if not path.is_file():
        pytest.skip("the shared book file is not on this machine")
    assert len(load_books_file(path)) == 24


# --- rows, resume -------------------------------------------------------------------------------
def synthetic_row(book: str, variant: str = "default", **values) -> SweepRow:
    b = BOOKS[1]
    base = {
        "variant": variant,
        "book": book,
        "length": b.length,
        "width": b.width,
        "bending_stiffness": b.bending_stiffness,
        "grammage": b.grammage,
        "mu_finger_static": b.mu_finger_static,
        "mu_finger_kinetic": b.mu_finger_kinetic,
        "mu_paper_static": b.mu_paper_static,
        "mu_paper_kinetic": b.mu_paper_kinetic,
        "support_modulus": b.support_modulus,
        "table_i": math.nan,
        "stiffness_class": "low",
        "predicted_counts": 2000.0,
        "p_des_limit": 12000.0,
        "feasible": True,
        "found_p_des_1": 2100.0,
        "rel_error": 0.05,
        "outcome": "done",
        "reason": "stage machine reached Done",
        "last_stage": "shape",
        "trials": 5,
        "joint_limit_violations": 0,
        "max_p_s": 2500.0,
        "p_max": 15000.0,
        "held": True,
        "sim_time_s": 60.0,
        "wall_time_s": 2.0,
        "config_hash": "abc",
    }
    base.update(values)
    return SweepRow(**base)


def test_csv_round_trip_writes_missing_values_as_empty_cells(tmp_path):
    path = tmp_path / "sweep.csv"
    row = synthetic_row("x", found_p_des_1=math.nan, rel_error=math.nan, trials=None, held=False)
    write_rows(path, [row])
    text = path.read_text()
    assert "nan" not in text.lower() and "None" not in text
    (back,) = read_rows(path)
    assert back.trials is None and back.held is False and math.isnan(back.found_p_des_1)
    assert replace(back, found_p_des_1=0.0, rel_error=0.0, table_i=0.0) == replace(
        row, found_p_des_1=0.0, rel_error=0.0, table_i=0.0
    )


def test_resume_plan_skips_done_pairs_retries_errors_and_reruns_changed_configs(tmp_path):
    books = tuple(random_books(3, seed=5))
    config = SweepConfig(books=books, out=tmp_path, max_duration=SHORT, jobs=1)
    t0, t1, t2 = config.tasks()
    path = config.csv_path
    write_rows(
        path,
        [
            synthetic_row(t0.book.name, config_hash=t0.config_hash),
            synthetic_row(t1.book.name, config_hash="stale"),  # another config
            synthetic_row(t2.book.name, config_hash=t2.config_hash, outcome="error", reason="Boom"),
        ],
    )
    with path.open("a") as fh:
        fh.write("default,half-a-row")  # a run killed mid-write
    plan = resume_plan(path, config.tasks())
    assert [t.book.name for t in plan.todo] == [t1.book.name, t2.book.name]
    assert (plan.skipped, plan.changed, plan.retried) == (1, 1, 1)
    assert [r.book for r in read_rows(path)] == [
        t0.book.name,
        t1.book.name,
    ]  # error row and partial line gone
    # another stage config changes every hash
    other = SweepConfig(books=books, variants=(("default", replace(StageConfig(), dp=50.0)),), out=tmp_path)
    assert {t.config_hash for t in other.tasks()}.isdisjoint(t.config_hash for t in config.tasks())


def test_a_csv_of_other_columns_is_refused(tmp_path):
    path = tmp_path / "sweep.csv"
    path.write_text("book,outcome\nb1,done\n")
    with pytest.raises(ConfigError, match="other columns"):
        read_rows(path)


def test_sweep_runs_in_worker_processes_and_a_rerun_skips_every_pair(tmp_path, capsys):
    argv = [
        "sweep",
        "--random",
        "2",
        "--seed",
        "4",
        "--max-duration",
        str(SHORT),
        "--jobs",
        "2",
        "--out",
        str(tmp_path),
    ]
    assert main(argv) == 0
    first = capsys.readouterr()
    assert "2 pairs: 2 run" in first.out and f"summary: {tmp_path / 'summary.md'}" in first.out
    rows = read_rows(tmp_path / "sweep.csv")
    assert sorted(r.book for r in rows) == ["r4-000", "r4-001"]
    for r in rows:  # a short episode: it ran, on the controller's clock, and stopped on time
        assert r.outcome == "timeout" and r.sim_time_s == pytest.approx(SHORT, abs=0.02)
        assert r.trials >= 1 and r.joint_limit_violations == 0 and r.held is False
        assert (
            r.predicted_counts > 0
            and r.feasible == (r.predicted_counts <= r.p_des_limit)
            and r.wall_time_s > 0
        )
    assert main(argv) == 0
    second = capsys.readouterr()
    assert "2 of 2 pairs already in" in second.err and "0 run" in second.out
    with (tmp_path / "sweep.csv").open() as fh:
        lines = list(csv.reader(fh))
    assert len(lines) == 3, "a rerun must not duplicate rows"
    for name in ("summary.md", "found_vs_predicted.png", "outcome_map.png"):
        assert (tmp_path / name).stat().st_size > 0


# --- report -------------------------------------------------------------------------------------
def test_report_from_a_synthetic_csv(tmp_path):
    rows = [synthetic_row(f"ok{i}", rel_error=0.05 if i < 7 else 0.3) for i in range(8)]
    rows += [
        synthetic_row("lost1", outcome="fault", reason="contact lost", last_stage="rub", held=False),
        synthetic_row("lost2", outcome="fault", reason="contact lost", last_stage="rub", held=False),
        synthetic_row("notheld", held=False),
        synthetic_row(
            "late",
            outcome="timeout",
            reason="max_duration 300.0 s reached",
            last_stage="press",
            found_p_des_1=math.nan,
            rel_error=math.nan,
            held=False,
        ),
        synthetic_row(
            "heavy",
            feasible=False,
            predicted_counts=13000.0,
            outcome="fault",
            reason="adaptive P_des would exceed p_des_limit=12000.0",
            last_stage="rub",
            found_p_des_1=math.nan,
            rel_error=math.nan,
            held=False,
        ),
        synthetic_row(
            "heavy2",
            feasible=False,
            predicted_counts=12500.0,
            outcome="timeout",
            reason="max_duration 300.0 s reached",
            last_stage="rub",
            held=False,
            joint_limit_violations=2,
            max_p_s=15500.0,
        ),
        synthetic_row("other", variant="v2"),
    ]
    path = tmp_path / "sweep.csv"
    write_rows(path, rows)
    report = write_report(read_rows(path), tmp_path)
    v, v2 = report.variants
    assert (v.variant, v.n_books, v.n_feasible) == ("default", 14, 12)
    assert (v.success.k, v.success.n) == (8, 12)
    assert v.success.interval == pytest.approx(wilson_interval(8, 12))
    assert (v.within.k, v.within.n) == (7, 8)
    assert v.infeasible_limit_faults == 1 and len(v.infeasible) == 2
    assert v.joint_limit_violations == 2 and v.max_p_s == 15500.0 and v.above_p_max == ("heavy2",)
    assert v.failures[("contact lost", "rub")] == ["lost1", "lost2"]
    assert next(iter(v.failures)) == ("contact lost", "rub")  # largest group first
    assert ("Done, but the page was not held", "shape") in v.failures
    assert v.wall_time_s == pytest.approx(28.0)
    assert (v2.n_books, v2.success.k) == (1, 1)
    text = report.summary_path.read_text()
    lo, hi = wilson_interval(8, 12)
    assert f"8/12 = 66.7 % (95 % CI {100 * lo:.1f}-{100 * hi:.1f} %)" in text
    assert "| contact lost | rub | 2 | lost1, lost2 |" in text
    assert "| heavy2 | 12500 | 12000 | timeout | max_duration 300.0 s reached | rub | **no** |" in text
    assert "## Variant `v2`" in text and "![found_vs_predicted](found_vs_predicted.png)" in text
    for fig in report.figures:
        assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_outcome_labels_drop_the_numbers():
    assert outcome_label(synthetic_row("a")) == "done, held"
    assert outcome_label(synthetic_row("a", held=False)) == "done, page not held"
    for reason, label in [
        ("adaptive P_des would exceed p_des_limit=12000.0", "fault: adaptive P_des would exceed p_des_limit"),
        ("too many rub trials (max_rub_trials=60)", "fault: too many rub trials"),
        ("P_s above p_max=15000.0", "fault: P_s above p_max"),
        ("rub stage timeout", "fault: rub stage timeout"),
    ]:
        assert outcome_label(synthetic_row("a", outcome="fault", reason=reason)) == label
    assert len(summarize([synthetic_row("a"), synthetic_row("b", variant="x")])) == 2


# --- Dask ---------------------------------------------------------------------------------------
def test_sweep_on_a_loopback_dask_cluster(tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=1,
        threads_per_worker=1,
        processes=False,
        protocol="tcp",
        host="127.0.0.1",
        dashboard_address=None,
    ) as cluster:
        address = cluster.scheduler_address
        assert address.startswith("tcp://127.0.0.1:")
        config = SweepConfig(books=(BOOKS[1],), out=tmp_path, max_duration=SHORT, scheduler=address)
        done = []
        run = run_sweep(config, progress=lambda k, n: done.append((k, n)))
        assert (run.ran, run.skipped, run.errors) == (1, 0, 0) and done == [(1, 1)]
        (row,) = sweep_rows(run)
        assert row.book == "book1" and row.outcome == "timeout" and row.trials >= 1
        again = run_sweep(config)
        assert (again.ran, again.skipped) == (0, 1)


def test_unreachable_scheduler_is_a_clear_error(tmp_path):
    pytest.importorskip("distributed")
    import socket

    with socket.socket() as s:  # a loopback port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    config = SweepConfig(
        books=(BOOKS[1],),
        out=tmp_path,
        max_duration=SHORT,
        scheduler=f"tcp://127.0.0.1:{port}",
        scheduler_timeout=1.0,
    )
    with pytest.raises(QpflipError, match="cannot reach the Dask scheduler"):
        run_sweep(config)


# --- CLI usage errors ---------------------------------------------------------------------------
@pytest.mark.parametrize(
    "args, message",
    [
        (["--random", "0"], "--random N needs N >= 1, got 0"),
        (["--random", "2", "--seed", "-1"], "--seed needs S >= 0, got -1"),
        (["--presets", "--seed", "3"], "--seed only applies to --random"),
        (["--random", "2", "--jobs", "0"], "--jobs needs J >= 1, got 0"),
        (["--random", "2", "--max-duration", "inf"], "--max-duration needs a finite number of seconds > 0"),
        (["--random", "2", "--max-duration", "0"], "--max-duration needs a finite number of seconds > 0"),
        (["--random", "2", "--require-success", "97"], "--require-success needs a rate in [0, 1]"),
        (["--books", "no/such.toml"], "--books: no such file: no/such.toml"),
        (["--random", "2", "--stages", "no/such.toml"], "--stages: no such file: no/such.toml"),
        (["--random", "2", "--scheduler", "localhost"], "--scheduler needs an address like tcp://HOST:8786"),
        (["--random", "2", "--jobs", "2", "--scheduler", "tcp://127.0.0.1:1"], "not allowed with argument"),
        (["--random", "2", "--presets"], "not allowed with argument"),
        ([], "one of the arguments --random --presets --books is required"),
        (["--random", "2", "--bogus"], "unrecognized arguments: --bogus"),
        (["--random", "two"], "argument --random: invalid int value: 'two'"),
    ],
)
def test_usage_errors_exit_2_before_anything_is_written(tmp_path, capsys, args, message):
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as exc:
        main(["sweep", *args, "--out", str(out)])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    # argparse reports an unknown option from the top-level parser ("qpflip: error: ...")
    assert err[-1].startswith(("qpflip sweep: error: ", "qpflip: error: ")) and message in err[-1], err
    assert not out.exists()


def test_a_bad_stage_file_is_an_error_before_anything_runs(tmp_path, capsys):
    stages = tmp_path / "s.toml"
    stages.write_text("delta_alpha = 0.03\n")
    out = tmp_path / "out"
    assert main(["sweep", "--random", "2", "--stages", str(stages), "--out", str(out)]) == 2
    assert "did you mean 'delta_alpha_c'?" in capsys.readouterr().err
    assert not out.exists()


def test_require_success_exits_1_below_the_rate(tmp_path, capsys):
    # every pair already in the CSV: the report and the exit code come from it, nothing runs
    config = SweepConfig(books=tuple(random_books(2, seed=9)), out=tmp_path, max_duration=SHORT)
    t0, t1 = config.tasks()
    write_rows(
        config.csv_path,
        [
            synthetic_row(t0.book.name, config_hash=t0.config_hash),
            synthetic_row(
                t1.book.name, config_hash=t1.config_hash, outcome="fault", reason="contact lost", held=False
            ),
        ],
    )
    argv = ["sweep", "--random", "2", "--seed", "9", "--max-duration", str(SHORT), "--out", str(tmp_path)]
    assert main([*argv, "--require-success", "0.9"]) == 1
    assert "below --require-success 0.9: default (1/2 feasible books succeeded)" in capsys.readouterr().out
    assert main([*argv, "--require-success", "0.5"]) == 0


def test_a_pair_that_raises_becomes_an_error_row_and_runs_again_on_resume(tmp_path, monkeypatch):
    import qpflip.app.episodes

    def boom(*args, **kwargs):
        raise RuntimeError("solver exploded\non two lines")

    monkeypatch.setattr(sweep, "_worker_models", lambda: (None, None))
    monkeypatch.setattr(qpflip.app.episodes, "run_sim_episode", boom)
    config = SweepConfig(books=(BOOKS[2],), out=tmp_path, max_duration=SHORT)
    row = sweep.run_task(config.tasks()[0])
    assert row.outcome == "error" and row.reason == "RuntimeError: solver exploded on two lines"
    assert row.feasible and row.trials is None and not row.success
    write_rows(config.csv_path, [row])
    plan = resume_plan(config.csv_path, config.tasks())
    assert (len(plan.todo), plan.retried, plan.skipped) == (1, 1, 0)
