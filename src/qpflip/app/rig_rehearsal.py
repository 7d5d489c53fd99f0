"""``qpflip rig``: the rig rehearsal's stand-in (:mod:`qpflip.testing.rig`), on loopback only.

It starts the fake UR controller (driving the simulated page and pad), the XELA server and the
camera stream for one book, prints the ``qpflip run`` line to use against it, and serves until
Ctrl-C, ``--lifetime`` or, with ``--once``, until a run has connected and ended.
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from contextlib import ExitStack
from pathlib import Path


def _cmd_rig(args: argparse.Namespace) -> int:
    from qpflip.backends.realtime import realtime_priority
    from qpflip.testing.rig import RigConfig, RigStandIn

    config = RigConfig(
        book=args.book,
        period=args.period,
        robot=args.config,
        seed=args.seed,
        fps=args.fps,
        lifetime=args.lifetime,
    )
    realtime = ExitStack()
    if args.rt_priority:  # the stand-in's controller process and server threads inherit it
        realtime.enter_context(realtime_priority(args.rt_priority))
    with realtime, RigStandIn(config) as rig:
        hz = round(1.0 / config.period)
        fifo = f", SCHED_FIFO {args.rt_priority}" if args.rt_priority else ""
        print(
            f"rig stand-in for book {config.book} at {hz} Hz on 127.0.0.1 (ur_rtde ports 29999/30003/30004, "
            f"XELA {rig.xela_url}, camera {rig.camera_url}{fifo}); "
            f"stops after {config.lifetime:g} s or Ctrl-C"
        )
        run_args = rig.run_args(args.out, args.latency_cycles)
        if args.rt_priority:
            run_args += ["--rt-priority", str(args.rt_priority)]
        line = " ".join(shlex.quote(a) for a in ["qpflip", *run_args])
        print(f"run against it:\n  {line}", flush=True)
        deadline = time.monotonic() + config.lifetime
        seen_client = False
        try:
            while time.monotonic() < deadline and rig.ur.alive:
                time.sleep(0.5)
                if args.once:
                    clients = rig.ur._request({"op": "state"}).get("clients", [])
                    seen_client = seen_client or "rtde" in clients  # type: ignore[operator]
                    if seen_client and "rtde" not in clients:  # type: ignore[operator]
                        break
        except KeyboardInterrupt:
            print("qpflip rig: stopped (Ctrl-C)", file=sys.stderr)
        kinds = rig.ur.event_kinds()
        print(
            f"stand-in ended: {kinds.count('speedj_started')} speedJ starts, "
            f"{kinds.count('protective_stop')} protective stops, {rig.renders} camera renderings, "
            f"{rig.xela.sent if rig.xela else 0} XELA messages"
        )
    return 0


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``rig``."""
    from qpflip.app.cli_args import number

    p = sub.add_parser(
        "rig",
        help="rehearse the rig on loopback: fake UR + XELA server + camera stream, driven by the simulator",
        description="Start one loopback stand-in for the whole rig, driven by the simulator: the fake UR "
        "controller (its joints integrate ur_rtde's commands and move the simulated page and pad), a XELA "
        "websocket server with the simulated pad's frames and an MJPEG-over-HTTP camera stream of the "
        "simulated page. Prints the qpflip run line to use against it. 127.0.0.1 only; the UR ports are "
        "fixed (29999, 30003, 30004).",
    )
    p.add_argument("--book", type=int, required=True, help="simulator book 1..7 (paper Table I)")
    p.add_argument(
        "--period",
        type=float,
        choices=(0.008, 0.002),
        default=0.008,
        help="controller period: 0.008 (CB3, 125 Hz, default) or 0.002 (e-Series, 500 Hz)",
    )
    p.add_argument("--config", default=None, help="robot file (default: robots/ur5.toml)")
    p.add_argument("--seed", type=int, default=0, help="pad and camera noise seed (default 0)")
    p.add_argument("--fps", type=float, default=30.0, help="camera frame rate (default 30)")
    p.add_argument("--lifetime", type=float, default=600.0, help="stop after this long [s] (default 600)")
    p.add_argument("--latency-cycles", type=int, default=2, help="--latency-cycles of the printed run line")
    p.add_argument(
        "--out", type=Path, default=None, help="--out of the printed run line (default runs/rig-bookN)"
    )
    p.add_argument("--once", action="store_true", help="stop when a run has connected and disconnected")
    p.add_argument(
        "--rt-priority",
        type=number(minimum=0, maximum=99, integer=True),
        default=0,
        metavar="N",
        help="run the stand-in (its controller process and its servers) at SCHED_FIFO priority N, as a "
        "real controller is real time, and add --rt-priority N to the printed run line (default 0: off)",
    )
    p.set_defaults(func=_cmd_rig)
