"""Run ``qpflip run`` against a fresh :class:`~qpflip.testing.rig.RigStandIn` in a child process,
watch its status line and inject one fault at a stage: the rehearsal's test and benchmark harness.

``qpflip run`` is started exactly as a user would (``python -m qpflip.app.cli run ...``), so the
whole chain is the real one: ur_rtde to the fake controller, websocket-client to the XELA stand-in,
OpenCV to the MJPEG stream.
"""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from qpflip.testing.image_age import write_rows
from qpflip.testing.rig import FAULTS, RigConfig, RigStandIn

CTRL_C = "ctrl_c"


def _default_sigint() -> None:
    """In the child before exec: SIGINT back to its default action."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@dataclass
class Rehearsal:
    """One ``qpflip run`` against the stand-in, and what came of it.

    Attributes:
        config: The stand-in.
        fault: The fault injected (a :data:`~qpflip.testing.rig.FAULTS` kind or ``ctrl_c``), or None.
        fault_stage: The stage it was injected in, or None.
        fault_t: Run time [s, status line] when it was injected, or None (not reached).
        rc: Exit code of ``qpflip run``.
        stdout, stderr: What it printed.
        summary: ``run_summary.json`` (empty if not written).
        rows: ``run.csv`` rows (empty if not written).
        out: The output folder.
        events: The fake controller's events.
        final: The fake controller's final state (q, qd, modes).
        wall: Wall time of the run [s].
    """

    config: RigConfig
    fault: str | None
    fault_stage: str | None
    fault_t: float | None
    rc: int
    stdout: str
    stderr: str
    summary: dict[str, Any]
    rows: list[dict[str, str]]
    out: Path
    events: list[dict[str, object]]
    final: dict[str, object]
    wall: float
    files: list[str] = field(default_factory=list)

    def column(self, name: str) -> np.ndarray:
        """A ``run.csv`` column as floats (NaN for blanks)."""
        return np.array([float(r[name]) if r.get(name) not in (None, "") else math.nan for r in self.rows])

    @property
    def stages(self) -> list[str]:
        """The stages the run went through, in order."""
        return list(dict.fromkeys(r["stage"] for r in self.rows if r.get("stage")))


def rehearse(
    config: RigConfig,
    out: str | Path,
    *,
    fault: str | None = None,
    at_stage: str = "rub",
    after: float = 1.0,
    duration: float = 120.0,
    latency_cycles: int = 2,
    extra_args: tuple[str, ...] = (),
    timeout: float = 240.0,
) -> Rehearsal:
    """Start a stand-in, run ``qpflip run`` against it, inject ``fault`` ``after`` s into ``at_stage``.

    Args:
        config: The stand-in (book, period, ...).
        out: ``--out`` of the run.
        fault: A kind of :meth:`RigStandIn.inject`, ``ctrl_c`` (SIGINT to the run), or None.
        at_stage: Stage of the status line in which to inject (``press``, ``rub``, ``up``, ``shape``).
        after: Seconds of run time (status line) after the stage was first seen.
        duration: ``--duration`` of the run [s].
        latency_cycles: ``--latency-cycles`` of the run.
        extra_args: More ``qpflip run`` arguments.
        timeout: Longest wall time of the run [s]; it is killed after that.
    """
    if fault is not None and fault not in (*FAULTS, CTRL_C):
        raise ValueError(f"unknown fault {fault!r}; known: {', '.join((*FAULTS, CTRL_C))}")
    out = Path(out)
    with RigStandIn(config) as rig:
        args = [*rig.run_args(out, latency_cycles), "--duration", str(duration), *extra_args]
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        t0 = time.monotonic()
        proc = subprocess.Popen(
            [sys.executable, "-m", "qpflip.app.cli", *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
            # A background launcher (nohup, `cmd &` in a script) starts its children with SIGINT
            # ignored, and Python then never raises KeyboardInterrupt: restore the default so the
            # injected Ctrl-C reaches the run as on a terminal.
            preexec_fn=_default_sigint,
        )
        err_lines: list[str] = []
        injected: dict[str, Any] = {}
        stage_seen: dict[str, float] = {}

        def watch() -> None:
            assert proc.stderr is not None
            for line in proc.stderr:
                err_lines.append(line)
                if not line.startswith("status:") or fault is None or injected:
                    continue
                try:
                    t = float(line.split("t=")[1].split("s")[0])
                    stage = line.split("stage=")[1].split()[0]
                except (IndexError, ValueError):
                    continue
                stage_seen.setdefault(stage, t)
                if stage == at_stage and t - stage_seen[stage] >= after:
                    injected.update(t=t, stage=stage)
                    if fault == CTRL_C:
                        proc.send_signal(signal.SIGINT)
                    else:
                        rig.inject(fault)

        out_chunks: list[str] = []

        def read_stdout() -> None:
            assert proc.stdout is not None
            out_chunks.append(proc.stdout.read())

        watcher = threading.Thread(target=watch, daemon=True)
        reader = threading.Thread(target=read_stdout, daemon=True)
        watcher.start()
        reader.start()  # (not communicate(): it would also read stderr, which the watcher reads)
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(10.0)
        watcher.join(5.0)
        reader.join(5.0)
        stdout = "".join(out_chunks)
        wall = time.monotonic() - t0
        events = rig.ur.events() if rig.ur.alive else []
        final = rig.state() if rig.ur.alive else {}
        rendered = rig.frame_timing()
    out.mkdir(parents=True, exist_ok=True)
    write_rows(out / "stand_in_frames.csv", rendered)
    (out / "rehearsal_stdout.txt").write_text(stdout or "")
    (out / "rehearsal_stderr.txt").write_text("".join(err_lines))
    summary: dict[str, Any] = {}
    rows: list[dict[str, str]] = []
    if (out / "run_summary.json").exists():
        summary = json.loads((out / "run_summary.json").read_text())
    if (out / "run.csv").exists():
        with (out / "run.csv").open() as fh:
            rows = list(csv.DictReader(fh))
    files = sorted(p.name for p in out.glob("run*")) if out.exists() else []
    return Rehearsal(
        config,
        fault,
        injected.get("stage"),
        injected.get("t"),
        proc.returncode,
        stdout,
        "".join(err_lines),
        summary,
        rows,
        out,
        events,
        final,
        wall,
        files,
    )


def joint_limit_violations(rehearsal: Rehearsal, q_min: np.ndarray, q_max: np.ndarray) -> int:
    """Cycles x joints of ``run.csv`` whose measured q left ``[q_min, q_max]``, plus joints of the
    fake controller's final state outside it."""
    q = np.column_stack([rehearsal.column(f"q{i}") for i in range(6)]) if rehearsal.rows else np.zeros((0, 6))
    n = int(np.sum((q < q_min - 1e-9) | (q > q_max + 1e-9)))
    final_q = rehearsal.final.get("q")
    if final_q is not None:
        fq = np.asarray(final_q, dtype=float)
        n += int(np.sum((fq < q_min - 1e-9) | (fq > q_max + 1e-9)))
    return n
