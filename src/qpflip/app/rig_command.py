"""``qpflip run``: the paper's method on the rig (UR5 over ur_rtde, XELA pad over websocket;
docs/hardware.md)."""

from __future__ import annotations

import argparse
from pathlib import Path

from qpflip.app.rig_camera import add_rig_camera_arguments
from qpflip.config import load_robot_config


def _cmd_run(args: argparse.Namespace) -> int:
    """The paper's method on the real rig: UR5 over ur_rtde, XELA pad over its websocket server."""
    from qpflip.app.plots import plot_first_three_stages
    from qpflip.app.rig_camera import RigCamera
    from qpflip.backends.ur.backend import URBackend
    from qpflip.backends.ur.from_robot import ur_config_from_robot
    from qpflip.backends.xela.client import XelaClient
    from qpflip.backends.xela.config import OffsetClock
    from qpflip.control.controller import Controller, ControllerConfig
    from qpflip.control.log import check_output_dir
    from qpflip.servo.qp import QPServo
    from qpflip.servo.robot import FingerRobot

    robot = load_robot_config(args.config)
    out = check_output_dir(args.out)
    clock = OffsetClock()
    kinematics = FingerRobot(robot)  # ~0.9 s: before connecting, or the RTDE watchdog (10 Hz) fires
    cam = RigCamera(args, clock)  # --camera, --shape-target, status line (app/rig_camera.py)
    xela_url = args.xela  # the XELA server runs on this PC, not on the robot
    with XelaClient(xela_url, clock=clock) as xela, cam:
        ur_config = ur_config_from_robot(robot, args.robot, dry_run=args.dry_run, mode=args.mode)
        with URBackend(ur_config, tactile=xela.latest, camera=cam.camera) as backend:
            cam.sync(backend, clock)  # tactile and camera timestamps on the controller's clock
            servo = QPServo(robot.with_period(backend.period), robot=kinematics)
            config = ControllerConfig(max_duration=args.duration, latency_cycles=args.latency_cycles)
            shape_sensor = cam.shape_sensor
            controller = Controller(
                backend, servo, cam.stage_machine(), config=config, shape_sensor=shape_sensor
            )
            result = controller.run(progress=cam.status(controller))
        # after the backend's stop and close: writing the log can take longer than the watchdog allows
        cam.finish(result)
        paths = result.log.save(out, "run")
    if args.dry_run:
        print(f"dry run: {len(backend.dry_commands)} commands logged in {paths['log']}, none sent")
    plot_first_three_stages(result.log, out / "run.png", title=f"qpflip run on {args.robot}")
    print(
        f"{result.outcome}: {result.reason} ({result.cycles} cycles, {result.duration:.1f} s); log in {out}"
    )
    if args.dry_run:  # nothing moves, so the run ends on its duration: that is a success
        return 0 if result.outcome in ("done", "timeout") else 1
    if result.outcome == "interrupted":
        return 130  # Ctrl-C (docs/hardware.md sec. 7)
    return 0 if result.ok else 1


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``run``."""
    run = sub.add_parser(
        "run",
        help="run on the real UR5 + XELA pad (with --dry-run: read only, send nothing)",
        description="The paper's method on the rig: ur_rtde to the UR5, the XELA server's "
        "websocket for the pad. See docs/hardware.md first.",
    )
    run.add_argument("--config", default=None, help="robot file (default: robots/ur5.toml)")
    run.add_argument("--robot", required=True, metavar="HOST", help="UR controller address")
    run.add_argument(
        "--xela",
        default="ws://127.0.0.1:5000",
        metavar="URL",
        help="XELA server on this PC (default ws://127.0.0.1:5000; pass its LAN address if it "
        "listens only there)",
    )
    run.add_argument(
        "--dry-run", action="store_true", help="read the robot and sensors, log the commands, send none"
    )
    run.add_argument(
        "--mode", choices=("speedj", "servoj"), default="speedj", help="UR command (default speedj)"
    )
    run.add_argument("--duration", type=float, default=120.0, help="longest run [s] (default 120)")
    run.add_argument(
        "--latency-cycles",
        type=int,
        default=2,
        help="commands not yet visible in the measured joints (default 2; see docs/hardware.md)",
    )
    run.add_argument("--out", type=Path, default=Path("runs/rig"), help="output folder (default runs/rig)")
    add_rig_camera_arguments(run)
    run.set_defaults(func=_cmd_run)
