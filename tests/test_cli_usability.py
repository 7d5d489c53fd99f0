"""What a user meets at the command line (issue 14): usage errors at parse time (exit 2, one line
naming the flag, nothing written), the robot and stage files, exit codes, output folders, honest
output files, progress, the replot / summary / config commands."""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

import pytest

from qpflip.app import sim_commands
from qpflip.app.cli import main
from qpflip.app.config_command import STAGES_MARKER, robot_document
from qpflip.app.progress import ProgressBar
from qpflip.app.stage_file import load_stage_config
from qpflip.app.stress import StressReport
from qpflip.config import ROBOTS_DIR, load_robot_config
from qpflip.control.log import write_json
from qpflip.control.stage_config import StageConfig


def run_cli(argv, capsys):
    """(exit code, stdout, stderr) of ``qpflip argv``; a parser error exits through SystemExit."""
    try:
        rc = main(argv)
    except SystemExit as exc:
        rc = exc.code
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.mark.parametrize(
    ("argv", "first_line"),
    [
        (
            ["sim", "--book", "1", "--duration", "nan"],
            "qpflip sim: error: argument --duration: must be a finite number > 0, got 'nan'",
        ),
        (
            ["sim", "--book", "1", "--duration", "inf"],
            "qpflip sim: error: argument --duration: must be a finite number > 0, got 'inf'",
        ),
        (
            ["demo", "--duration", "-1"],
            "qpflip demo: error: argument --duration: must be a finite number > 0, got '-1'",
        ),
        (
            ["table1", "--seed", "-1"],
            "qpflip table1: error: argument --seed: must be an integer >= 0, got '-1'",
        ),
        (
            ["table2", "--seed", "1.5"],
            "qpflip table2: error: argument --seed: must be an integer >= 0, got '1.5'",
        ),
        (
            ["safety", "--period", "0"],
            "qpflip safety: error: argument --period: must be a finite number > 0, got '0'",
        ),
        (
            ["safety", "--scale", "nan"],
            "qpflip safety: error: argument --scale: must be a finite number > 0, got 'nan'",
        ),
        (
            ["safety", "--scale", "-5"],
            "qpflip safety: error: argument --scale: must be a finite number > 0, got '-5'",
        ),
        (
            ["safety", "--episodes", "0"],
            "qpflip safety: error: argument --episodes: must be an integer >= 1, got '0'",
        ),
        (
            ["bench", "--steps", "0"],
            "qpflip bench: error: argument --steps: must be an integer >= 100, got '0'",
        ),
        (
            ["bench", "--steps", "10"],
            "qpflip bench: error: argument --steps: must be an integer >= 100, got '10'",
        ),
        (
            ["sim", "--book", "1", "--p-des-0", "nan"],
            "qpflip sim: error: argument --p-des-0: must be a finite number > 0, got 'nan'",
        ),
        (
            ["run", "--robot", "h", "--duration", "nan"],
            "qpflip run: error: argument --duration: must be a finite number > 0, got 'nan'",
        ),
        (
            ["run", "--robot", "h", "--latency-cycles", "-1"],
            "qpflip run: error: argument --latency-cycles: must be an integer >= 0, got '-1'",
        ),
    ],
)
def test_bad_numbers_are_usage_errors_at_parse_time(argv, first_line, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc, out, err = run_cli(argv, capsys)
    assert rc == 2
    assert err.splitlines() == [first_line + f" (see qpflip {argv[0]} --help)"]  # one line, no usage text
    assert out == "" and list(tmp_path.iterdir()) == []  # nothing printed, nothing written


def test_help_lists_the_exit_codes(capsys):
    rc, out, _ = run_cli(["--help"], capsys)
    assert rc == 0
    assert "exit codes:\n  0    success" in out and "  130  interrupted (Ctrl-C)" in out
    assert "  2    usage or configuration error" in out and "runs/<command>/" in out


def test_config_and_stage_file_errors_leave_no_output_folder(tmp_path, capsys):
    bad = tmp_path / "r.toml"
    bad.write_text((ROBOTS_DIR / "ur5.toml").read_text().replace("velocity_max", "veloctiy_max"))
    out = tmp_path / "new"
    rc, _, err = run_cli(["sim", "--book", "1", "--config", str(bad), "--out", str(out)], capsys)
    assert rc == 2 and not out.exists()
    assert err.splitlines()[0] == (
        f"qpflip sim: error: robot file {bad.resolve()}: [limits] unknown key 'veloctiy_max'; "
        "did you mean 'velocity_max'?"
    )
    stages = tmp_path / "s.toml"
    stages.write_text("rub_timout = 3.0\n")
    rc, _, err = run_cli(["demo", "--stages", str(stages), "--out", str(out)], capsys)
    assert rc == 2 and not out.exists()
    assert err.splitlines()[0] == (
        f"qpflip demo: error: {stages}: unknown key 'rub_timout'; did you mean 'rub_timeout'?"
    )
    rc, _, err = run_cli(["sim", "--book", "1", "--p-des-0", "13000", "--out", str(out)], capsys)
    assert rc == 2 and not out.exists()
    assert err.splitlines()[0] == (
        "qpflip sim: error: --p-des-0 13000 must be below p_des_limit (12000 counts) and p_max (15000)"
    )


def test_a_non_empty_output_folder_needs_force(tmp_path, capsys):
    (tmp_path / "old.csv").write_text("x")
    rc, _, err = run_cli(["sim", "--book", "1", "--out", str(tmp_path), "--duration", "0.5"], capsys)
    assert rc == 2
    assert err.splitlines()[0] == (
        f"qpflip sim: error: output folder '{tmp_path}' is not empty: pass --force to overwrite its "
        "files, or choose another --out"
    )
    rc, _, _ = run_cli(
        ["sim", "--book", "1", "--out", str(tmp_path), "--duration", "0.5", "--force", "--quiet"], capsys
    )
    assert rc == 1 and (tmp_path / "book1_summary.json").is_file()  # a timeout: exit 1


def test_bench_checks_out_and_solvers_before_running(tmp_path, capsys):
    rc, out, err = run_cli(["bench", "--steps", "100", "--out", str(tmp_path)], capsys)
    assert rc == 2 and out == ""
    assert err.splitlines()[0] == (
        f"qpflip bench: error: --out '{tmp_path}' is a folder: give a file name, "
        f"e.g. '{tmp_path / 'bench.md'}'"
    )
    rc, _, err = run_cli(["bench", "--steps", "100", "--solvers", "daqp,nope"], capsys)
    assert rc == 2
    assert (
        err.splitlines()[0]
        == "qpflip bench: error: --solvers: unknown solver(s) nope; choose from daqp, osqp, proxqp"
    )


def test_a_short_demo_run_writes_honest_files_and_exits_1(tmp_path, capsys):
    stages = tmp_path / "stages.toml"
    stages.write_text("p_des_0 = 1200.0\n")
    out = tmp_path / "demo"
    rc, stdout, _ = run_cli(
        ["demo", "--duration", "3", "--stages", str(stages), "--out", str(out), "--quiet"], capsys
    )
    assert rc == 1  # the run timed out before Done
    assert stdout.splitlines()[0] == f"robot file: {ROBOTS_DIR / 'ur5.toml'}"
    assert "the run did not reach Done: timeout" in stdout
    text = (out / "demo_summary.json").read_text()
    summary = json.loads(text, parse_constant=lambda c: pytest.fail(f"{c} in the summary JSON"))
    assert summary["robot_file"] == str(ROBOTS_DIR / "ur5.toml")
    assert summary["stage_file"] == str(stages.resolve())
    assert summary["p_des_0"] == 1200.0  # the value the run started with
    assert summary["p_des_1"] is None  # NaN in memory, null in the file
    with (out / "demo.csv").open() as fh:
        rows = sum(1 for _ in csv.reader(fh)) - 1
    assert summary["log_rows"] == rows == summary["cycles"] + summary["settle_rows"]
    assert not (out / "demo_shape.png").exists()  # Shape Control never ran: no empty figure
    assert summary["shape"]["frames"] == 0

    rc, stdout, _ = run_cli(["summary", str(out)], capsys)
    assert rc == 0
    assert stdout.splitlines()[:2] == [
        f"{out / 'demo'}:",
        "  book1 (low): timeout - max_duration 3.0 s reached",
    ]
    assert "Shape Control: did not run" in stdout
    (out / "demo.png").unlink()
    rc, stdout, _ = run_cli(["plot", str(out)], capsys)
    assert rc == 0 and (out / "demo.png").stat().st_size > 0
    assert stdout.strip() == f"demo: {out / 'demo.png'}"


def test_ctrl_c_exits_130_and_keeps_the_files(tmp_path, capsys, monkeypatch):
    calls = [0]

    def progress(label, quiet):
        def update(done, total):
            calls[0] += 1
            if calls[0] == 50:
                raise KeyboardInterrupt

        return update, lambda: None

    monkeypatch.setattr(sim_commands, "_progress", progress)
    rc, stdout, _ = run_cli(["demo", "--out", str(tmp_path)], capsys)
    assert rc == 130
    assert "book1 (low): interrupted - Ctrl-C" in stdout
    assert json.loads((tmp_path / "demo_summary.json").read_text())["outcome"] == "interrupted"


def test_summary_and_plot_refuse_a_folder_that_is_not_a_run(tmp_path, capsys):
    for command in ("summary", "plot"):
        rc, _, err = run_cli([command, str(tmp_path)], capsys)
        assert rc == 2
        assert err.splitlines()[0] == (
            f"qpflip {command}: error: '{tmp_path}' holds no recorded run (no <name>_summary.json): give "
            "the --out folder of qpflip sim, demo, table1, table2 or run"
        )
    rc, _, err = run_cli(["summary", str(tmp_path / "nope")], capsys)
    assert rc == 2 and f"run folder '{tmp_path / 'nope'}' is not a folder" in err


def test_config_dump_loads_back_identically(tmp_path, capsys):
    stages = tmp_path / "s.toml"
    stages.write_text("v_t_rub = 0.003\nreturn_to_start = false\n[press_gains]\nkp = 2e-5\n")
    rc, out, _ = run_cli(["config", "--dump", "robot"], capsys)
    assert rc == 0
    dumped = tmp_path / "robot.toml"
    dumped.write_text(out)
    assert robot_document(load_robot_config(dumped)) == robot_document(load_robot_config())
    rc, out, _ = run_cli(["config", "--dump", "stages", "--stages", str(stages)], capsys)
    (tmp_path / "again.toml").write_text(out)
    assert load_stage_config(tmp_path / "again.toml") == load_stage_config(stages) != StageConfig()
    rc, out, _ = run_cli(["config", "--dump"], capsys)
    robot_text, stage_text = out.split(STAGES_MARKER)
    (tmp_path / "r2.toml").write_text(robot_text)
    (tmp_path / "s2.toml").write_text(stage_text)
    assert robot_document(load_robot_config(tmp_path / "r2.toml")) == robot_document(load_robot_config())
    assert load_stage_config(tmp_path / "s2.toml") == StageConfig()  # inf gains' limits included


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def _drive(bar: ProgressBar, clock: FakeClock, seconds: int, per_call: int = 3) -> None:
    for k in range(1, seconds * 10 + 1):  # 10 calls a second
        clock.t = k / 10
        bar(k * per_call, 1000)


def test_progress_writes_plain_lines_to_a_log_and_a_sane_eta():
    stream, clock = io.StringIO(), FakeClock()
    bar = ProgressBar("sim", stream, clock=clock)  # a StringIO is not a terminal
    _drive(bar, clock, 30)  # 3 % a second
    bar(1000, 1000)
    assert "\r" not in stream.getvalue()
    assert stream.getvalue().splitlines() == [  # a line every 5 s, the ETA counting down
        "sim:  15 % (150/1000), 5 s, eta 28 s",
        "sim:  30 % (300/1000), 10 s, eta 23 s",
        "sim:  45 % (450/1000), 15 s, eta 18 s",
        "sim:  60 % (600/1000), 20 s, eta 13 s",
        "sim:  75 % (750/1000), 25 s, eta 8 s",
        "sim:  90 % (900/1000), 30 s, eta 3 s",
        "sim: finished in 30 s",
    ]
    slow, clock = io.StringIO(), FakeClock()
    bar = ProgressBar("sim", slow, clock=clock, upper_bound=True)
    _drive(bar, clock, 5, per_call=0)  # no progress yet: no ETA (never "nan")
    assert slow.getvalue() == "sim:   0 % (0/1000), 5 s, eta --\n"


def test_progress_is_a_live_bar_on_a_terminal_and_silent_when_quiet():
    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    tty, clock = Tty(), FakeClock()
    bar = ProgressBar("sim", tty, clock=clock)
    _drive(bar, clock, 3)
    bar.close()
    text = tty.getvalue()
    assert text.count("\r") > 5 and text.endswith("\n") and "sim [" in text
    quiet = io.StringIO()
    bar = ProgressBar("sim", quiet, quiet=True, clock=clock)
    _drive(bar, clock, 3)
    bar.close()
    assert quiet.getvalue() == ""


def test_json_files_hold_null_for_nan_and_inf(tmp_path):
    import numpy as np

    path = write_json(
        tmp_path / "s.json", {"a": math.nan, "b": [np.float64(np.inf), 1], "c": {"d": -math.inf}}
    )
    assert json.loads(path.read_text()) == {"a": None, "b": [None, 1], "c": {"d": None}}


def test_safety_says_when_no_margin_was_measured(capsys):
    assert "not measured (no episode started at rest inside the range)" in StressReport().summary()
    assert "inf rad" not in StressReport().summary()
    rc, out, _ = run_cli(
        ["safety", "--episodes", "1", "--steps", "5", "--period", "0.002", "--quiet"], capsys
    )
    assert rc == 0 and out.splitlines()[0] == f"robot file: {ROBOTS_DIR / 'ur5.toml'}"


def test_log_format_doc_lists_every_column():
    from qpflip.control.log import COLUMNS

    doc = (Path(__file__).parents[1] / "docs" / "log_format.md").read_text()
    for column in COLUMNS:
        assert f"| `{column}` |" in doc or f"`{column}`" in doc, column
