"""``qpflip run``: the paper's method on the rig (UR5 over ur_rtde, XELA pad over websocket;
docs/hardware.md)."""

from __future__ import annotations

import argparse
from contextlib import ExitStack
from pathlib import Path

from qpflip.app.rig_camera import add_rig_camera_arguments


def _cmd_run(args: argparse.Namespace) -> int:
    """The paper's method on the real rig: UR5 over ur_rtde, XELA pad over its websocket server."""
    from qpflip.app.cli_args import EXIT_FAILED, EXIT_INTERRUPTED, load_robot, load_stages, output_folder
    from qpflip.app.rig_camera import RigCamera
    from qpflip.control.controller import Controller, ControllerConfig
    from qpflip.servo.robot import FingerRobot

    # Every file and value is checked before anything connects (numbers at parse time).
    robot, stages = load_robot(args), load_stages(args)
    config = ControllerConfig(
        max_duration=args.duration, latency_cycles=args.latency_cycles, tactile_latency=args.tactile_latency
    )
    with output_folder(args) as out:
        from qpflip.app.plots import plot_first_three_stages
        from qpflip.backends.realtime import realtime_priority
        from qpflip.backends.ur.backend import URBackend
        from qpflip.backends.ur.from_robot import ur_config_from_robot
        from qpflip.backends.xela.client import XelaClient
        from qpflip.backends.xela.config import OffsetClock
        from qpflip.servo.qp import QPServo

        clock = OffsetClock()
        kinematics = FingerRobot(robot)  # ~0.9 s: before connecting, or the RTDE watchdog (10 Hz) fires
        cam = RigCamera(args, clock)  # --camera, --shape-target, status line (app/rig_camera.py)
        xela_url = args.xela  # the XELA server runs on this PC, not on the robot
        realtime = ExitStack()
        if args.rt_priority:  # before the clients start their reader threads, which inherit it
            realtime.enter_context(realtime_priority(args.rt_priority))
        with realtime, XelaClient(xela_url, clock=clock) as xela, cam:
            ur_config = ur_config_from_robot(
                robot, args.robot, dry_run=args.dry_run, mode=args.mode, rt_priority=args.rt_priority
            )
            with URBackend(ur_config, tactile=xela.latest, camera=cam.camera) as backend:
                cam.sync(backend, clock)  # tactile and camera timestamps on the controller's clock
                servo = QPServo(robot.with_period(backend.period), robot=kinematics)
                controller = Controller(
                    backend, servo, cam.stage_machine(stages), config=config, shape_sensor=cam.shape_sensor
                )
                result = controller.run(progress=cam.status(controller))
            # after the backend's stop and close: writing the log can take longer than the watchdog allows
            cam.finish(result)
            result.log.summary.update(
                {
                    "robot_file": str(robot.source),
                    "stage_file": str(Path(args.stages).resolve()) if args.stages else None,
                    "robot_host": args.robot,
                    "dry_run": bool(args.dry_run),
                    "rt_priority": args.rt_priority,
                }
            )
            paths = result.log.save(out, "run")
            cam.write_frame_log(out)
        if args.dry_run:
            print(f"dry run: {len(backend.dry_commands)} commands logged in {paths['log']}, none sent")
        plot_first_three_stages(
            result.log, out / "run.png", title=f"qpflip run on {args.robot}: {result.outcome}"
        )
    print(
        f"{result.outcome}: {result.reason} ({result.cycles} cycles, {result.duration:.1f} s); log in {out}"
    )
    if result.outcome == "interrupted":
        return EXIT_INTERRUPTED
    if args.dry_run:  # nothing moves, so the run ends on its duration: that is a success
        return 0 if result.outcome in ("done", "timeout") else EXIT_FAILED
    return 0 if result.ok else EXIT_FAILED


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``run``."""
    from qpflip.app.cli_args import (
        EXIT_CODES,
        POSITIVE,
        add_config_option,
        add_output_options,
        add_quiet_option,
        add_stages_option,
        number,
    )

    run = sub.add_parser(
        "run",
        help="run on the real UR5 + XELA pad (with --dry-run: read only, send nothing)",
        description="The paper's method on the rig: ur_rtde to the UR5, the XELA server's "
        "websocket for the pad. See docs/hardware.md first. Every option and file is checked "
        "before anything connects.",
        epilog=EXIT_CODES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_config_option(run)
    add_stages_option(run)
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
    run.add_argument(
        "--rt-priority",
        type=number(minimum=0, maximum=99, integer=True),
        default=0,
        metavar="N",
        help="run the control loop and the UR, XELA and camera readers at SCHED_FIFO priority N "
        "(1-99; needs root, CAP_SYS_NICE or ulimit -r >= N; default 0: the normal scheduler; see "
        "docs/hardware.md, Cycle timing)",
    )
    run.add_argument(
        "--duration", type=POSITIVE, default=120.0, metavar="S", help="longest run [s] (default 120)"
    )
    run.add_argument(
        "--latency-cycles",
        type=number(minimum=0, integer=True),
        default=2,
        metavar="N",
        help="commands not yet visible in the measured joints, >= 0 (default 2; see docs/hardware.md)",
    )
    run.add_argument(
        "--tactile-latency",
        type=number(minimum=0.0, maximum=0.2),
        default=0.0,
        metavar="S",
        help="how much later than in the simulator the tactile frames show the pad [s]: the link's "
        "extra command cycles + XELA transport + re-broadcast; > 0 predicts P_s over it (default 0: off; "
        "see docs/hardware.md sec. 9)",
    )
    run.add_argument(
        "--p-des-0",
        type=POSITIVE,
        default=None,
        metavar="COUNTS",
        help="initial press force 0P_des [counts] (default: the stage file's, else 1000)",
    )
    add_output_options(run, "runs/rig")
    add_quiet_option(run)
    add_rig_camera_arguments(run)
    run.set_defaults(func=_cmd_run)
