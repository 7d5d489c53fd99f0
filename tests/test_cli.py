"""The qpflip command: help on every command, safety exit codes, clear errors."""

from __future__ import annotations

import subprocess
import sys

import pytest

from qpflip.app.cli import build_parser, main


def test_every_command_has_help(capsys):
    parser = build_parser()
    commands = [a for a in parser._actions if a.dest == "command"][0].choices
    assert {"bench", "safety"} <= set(commands)
    for name in commands:
        with pytest.raises(SystemExit) as exc:
            main([name, "--help"])
        assert exc.value.code == 0
        assert "usage: qpflip " + name in capsys.readouterr().out


def test_safety_passes_and_prints_the_counts(capsys):
    assert main(["safety", "--episodes", "3", "--steps", "50"]) == 0
    out = capsys.readouterr().out
    assert "cycles: 150" in out and "velocity 0, acceleration 0, position 0, recovery 0" in out
    assert "PASS" in out


def test_safety_reports_unknown_solver_as_an_error(capsys):
    assert main(["safety", "--episodes", "1", "--steps", "5", "--solver", "nope"]) == 2
    assert "unknown QP solver 'nope'" in capsys.readouterr().err


def test_bench_runs_as_a_command(tmp_path):
    out = tmp_path / "bench.md"
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "qpflip.app.cli",
            "bench",
            "--steps",
            "200",
            "--solvers",
            "daqp",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr
    text = out.read_text()
    assert "daqp: whole step" in text and "floor: bare daqp.solve" in text


def test_sim_refuses_an_unknown_book_and_an_unwritable_folder(tmp_path, capsys):
    assert main(["sim", "--book", "9", "--out", str(tmp_path)]) == 2
    assert "unknown book '9'" in capsys.readouterr().err
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert main(["sim", "--book", "1", "--out", str(blocker / "x")]) == 2
    assert "not writable" in capsys.readouterr().err


def test_sim_writes_log_summary_events_and_figure(tmp_path, capsys):
    import json

    main(["sim", "--book", "1", "--out", str(tmp_path), "--duration", "6"])
    out = capsys.readouterr().out
    assert "joint-limit violations: 0" in out
    for name in ("book1.csv", "book1_events.json", "book1_summary.json", "book1.png"):
        assert (tmp_path / name).stat().st_size > 0, name
    summary = json.loads((tmp_path / "book1_summary.json").read_text())
    assert summary["book"] == "book1" and summary["joint_limit_violations"] == 0
    header = (tmp_path / "book1.csv").read_text().splitlines()[0].split(",")
    for column in (
        "t",
        "q0",
        "qd_cmd5",
        "stage",
        "p_s",
        "p_dif",
        "t_s",
        "mu",
        "p_des",
        "alpha",
        "delta_alpha",
        "v_t",
        "solve_us",
        "binding",
        "events",
    ):
        assert column in header


def test_table2_and_demo_refuse_an_unwritable_folder_and_an_unknown_book(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert main(["table2", "--out", str(blocker / "x")]) == 2
    assert "not writable" in capsys.readouterr().err
    assert main(["demo", "--book", "0", "--out", str(tmp_path)]) == 2
    assert "unknown book '0'" in capsys.readouterr().err


def test_safety_replays_one_plane_stress_episode(capsys):
    """``--episode K`` runs episode K alone, drawn as in the whole run: its counts are the whole
    run's less those of the episodes before it."""
    counts = []
    for argv in (["--episodes", "3"], ["--episodes", "2"], ["--episode", "2"]):
        assert main(["safety", "--planes", "3", "--steps", "60", "--scale", "300", "--quiet", *argv]) == 0
        out = capsys.readouterr().out
        counts.append(
            [int(line.rsplit(" ", 1)[1]) for line in out.splitlines() if line.startswith("cycles ")]
        )
    whole, first_two, one = counts
    assert one == [a - b for a, b in zip(whole, first_two, strict=True)]
    assert sum(one) > 0  # the episode does something to compare


def test_safety_episode_needs_planes(capsys):
    assert main(["safety", "--episode", "1", "--steps", "5"]) == 2
    assert "--episode replays one episode of the plane stress: add --planes N" in capsys.readouterr().err
