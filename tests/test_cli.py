"""The qpflip command: help on every command, safety exit codes, clear errors."""

from __future__ import annotations

import subprocess
import sys

import pytest

from qpflip.cli import build_parser, main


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
        [sys.executable, "-m", "qpflip.cli", "bench", "--steps", "200", "--solvers", "daqp", "--out", str(out)],
        capture_output=True, text=True, timeout=300,
    )
    assert result.returncode == 0, result.stderr
    text = out.read_text()
    assert "daqp: whole step" in text and "floor: bare daqp.solve" in text
