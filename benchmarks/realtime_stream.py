"""A 500 Hz UR loop on a loaded host: packages skipped at the default scheduler and at SCHED_FIFO.

Run: ``python benchmarks/realtime_stream.py [--runs 6] [--hogs 3] [--nice 19] [--priority 10]
[--json]``. Needs ur_rtde (``pip install qpflip[hardware]``), the fixed loopback ports
29999/30003/30004 free (no test suite running beside it), and permission for SCHED_FIFO (root,
CAP_SYS_NICE or ``ulimit -r``). Nothing is asserted.

Each run starts ``--hogs`` CPU hogs (processes multiplying 300x300 matrices, at niceness
``--nice``), then the loopback fake e-Series controller (:class:`qpflip.testing.FakeUR`) and
:class:`~qpflip.backends.ur.backend.URBackend`, and sends 1 s of zero ``speedJ`` commands
(:func:`~qpflip.backends.loop.run_loop`, as ``tests/test_ur_backend.py``'s package test). The
runs alternate ``normal`` (the default scheduler) and ``fifo`` (the fake and the backend started
inside :func:`~qpflip.backends.realtime.realtime_priority`: the fake's process, the loop and
ur_rtde's threads at SCHED_FIFO ``--priority``), so a slow phase of the machine hits both.

Per run: the packages skipped (controller timestamp steps above one period), the fake's late
ticks (packages it sent late, in a burst), the loop's wall time for its 500 cycles, the longest
step between two packages read, and whether the package test's bound held
(``skipped <= 0.2 * cycles + late``).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from contextlib import ExitStack

import numpy as np

from qpflip.backends.loop import run_loop
from qpflip.backends.realtime import realtime_priority
from qpflip.backends.ur.backend import URBackend, URConfig
from qpflip.testing import FakeUR, FakeURConfig

E_SERIES = (5, 11, 1, 108318)
PERIOD = 0.002
HOG = "import numpy as np\na = np.random.rand(300, 300)\nwhile True:\n    a @ a\n"


def one_run(mode: str, priority: int) -> dict[str, object]:
    """One second of 500 Hz cycles against the fake; ``mode`` is "normal" or "fifo"."""
    with ExitStack() as stack:
        if mode == "fifo":
            stack.enter_context(realtime_priority(priority))
        fake = FakeUR(FakeURConfig(version=E_SERIES, max_lifetime=30.0)).start()
        stack.callback(fake.close)
        with URBackend(URConfig(host="127.0.0.1", freeze_heap=True)) as backend:
            late_before = int(fake.state()["late_ticks"])
            result = run_loop(backend, lambda obs: np.zeros(6), duration=1.0)
            late = int(fake.state()["late_ticks"]) - late_before
    steps = np.diff(result.arrays()["t"])
    skipped = int(np.sum(np.round(steps / PERIOD) - 1)) if steps.size else 0
    return {
        "mode": mode,
        "ok": result.ok,
        "cycles": result.cycles,
        "skipped": skipped,
        "late": late,
        "wall_s": round(result.wall_time, 3),
        "max_step_ms": round(float(steps.max()) * 1e3, 1) if steps.size else None,
        "bound_held": result.ok and skipped <= 0.2 * result.cycles + late,
    }


def main(argv: list[str] | None = None) -> int:
    """Run the alternated runs, print one line each and a summary per mode."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=6, help="runs per mode (default 6)")
    parser.add_argument("--hogs", type=int, default=3, help="CPU hog processes (default 3)")
    parser.add_argument("--nice", type=int, default=19, help="the hogs' niceness (default 19)")
    parser.add_argument("--priority", type=int, default=10, help="SCHED_FIFO priority (default 10)")
    parser.add_argument("--json", action="store_true", help="print the runs as JSON")
    args = parser.parse_args(argv)
    hogs = [
        subprocess.Popen(["nice", "-n", str(args.nice), sys.executable, "-c", HOG]) for _ in range(args.hogs)
    ]
    rows: list[dict[str, object]] = []
    try:
        for k in range(2 * args.runs):
            mode = ("normal", "fifo")[k % 2]
            rows.append(one_run(mode, args.priority))
            r = rows[-1]
            print(
                f"run {k + 1:2d} {mode:6s}: {r['skipped']:4d} skipped, {r['late']:4d} late, "
                f"{r['cycles']} cycles in {r['wall_s']:.3f} s, longest step {r['max_step_ms']} ms, "
                f"bound {'held' if r['bound_held'] else 'BROKEN'}",
                flush=True,
            )
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    print(f"\n{args.hogs} hogs at nice {args.nice}, 2 x {args.runs} alternated runs of 1 s at 500 Hz")
    for mode in ("normal", "fifo"):
        mine = [r for r in rows if r["mode"] == mode]
        skipped = sorted(int(r["skipped"]) for r in mine)  # type: ignore[call-overload]
        held = sum(bool(r["bound_held"]) for r in mine)
        print(
            f"  {mode:6s}: skipped median {np.median(skipped):.0f} (min {skipped[0]}, max {skipped[-1]}); "
            f"bound held in {held} of {len(mine)}"
        )
    if args.json:
        print(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
