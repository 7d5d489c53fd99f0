"""What ``qpflip run`` adds for the camera: ``--camera SPEC``, ``--shape-target THETA,XC``,
``--shape-duration``, the vision options (:mod:`qpflip.app.vision_options`), the live status line
and ``-v`` (docs/hardware.md, "Cameras" and "Shape Control on the rig").

``rig_command`` uses it as::

    with RigCamera(args, clock) as cam:                       # opens the camera, if any
        backend = URBackend(..., camera=cam.latest)
        controller = Controller(backend, servo, cam.stage_machine(), shape_sensor=cam.shape_sensor)
        result = controller.run(progress=cam.status(controller))
        cam.finish(result)                                    # final status line, stats in the summary
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from qpflip.app.vision_options import (
    RoiShapeSensor,
    VisionSettings,
    add_vision_arguments,
    parse_pair,
    vision_settings,
)
from qpflip.backends.camera.base import CameraSource, Clock
from qpflip.control.controller import Controller, EpisodeResult
from qpflip.control.log import COLUMNS
from qpflip.control.shape import ShapeControlConfig, ShapeController
from qpflip.control.stage_config import StageConfig
from qpflip.control.stages import StageMachine
from qpflip.errors import ConfigError

log = logging.getLogger(__name__)

_I = {name: COLUMNS.index(name) for name in ("p_s", "mu", "theta", "x_c")}


def add_rig_camera_arguments(run: argparse.ArgumentParser) -> None:
    """Add ``--camera``, ``--shape-target``, ``--shape-duration``, ``-v`` and the vision options."""
    run.add_argument(
        "--camera",
        default=None,
        metavar="SPEC",
        help="camera for Shape Control: realsense[:WxH@FPS], a device index, a URL "
        "(http://127.0.0.1:PORT/stream.mjpg), folder:DIR@FPS, a video file (default: none, hold the page)",
    )
    run.add_argument(
        "--shape-target",
        default=None,
        metavar="THETA,XC",
        help="Shape Control target (eq. 8-9), e.g. 183.198,780 (Table II); needs --camera",
    )
    run.add_argument(
        "--shape-duration",
        type=float,
        default=None,
        metavar="S",
        help="time in Shape Control before Done [s]",
    )
    run.add_argument(
        "-v", "--verbose", action="count", default=0, help="log lines (-v: INFO, -vv: DEBUG) on stderr"
    )
    run.add_argument("--no-status", action="store_true", help="no live status line")
    run.add_argument(
        "--frame-log",
        action="store_true",
        help="write run_frames.csv: every camera frame's arrival and when the controller took it, "
        "with the frame stamp of the rig rehearsal's camera when there is one (image age)",
    )
    add_vision_arguments(run)


class StatusLine:
    """The live status: stage, P_s, P_des, mu, alpha, Theta / X_c, and late cycles.

    On a terminal one line is redrawn ~5 times a second; otherwise (a pipe, a log file) a line
    starting with ``status:`` is written once a second.
    """

    def __init__(
        self,
        controller: Controller,
        stream: TextIO | None = None,
        camera: CameraSource | None = None,
        enabled: bool = True,
    ) -> None:
        self.controller = controller
        self.stream = stream if stream is not None else sys.stderr
        self.camera = camera
        self.enabled = enabled
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.interval = 0.2 if self.tty else 1.0
        self.period = controller.backend.period
        self._last_print = -math.inf
        self._last_call: float | None = None
        self.cycles = 0
        self.late = 0  # cycles that came more than 1.5 periods after the previous one
        self.worst = 0.0
        self._theta = self._x_c = math.nan

    def __call__(self, elapsed: float, total: float) -> None:
        now = time.monotonic()
        if self._last_call is not None:
            gap = now - self._last_call
            self.worst = max(self.worst, gap)
            if gap > 1.5 * self.period:
                self.late += 1
        self._last_call = now
        self.cycles += 1
        rows = self.controller.log.rows
        if rows:
            row = rows[-1]
            if row[_I["theta"]] is not None:
                self._theta, self._x_c = float(row[_I["theta"]]), float(row[_I["x_c"]])
        if self.enabled and now - self._last_print >= self.interval:
            self._last_print = now
            self._write(self.line(elapsed), final=False)

    def line(self, elapsed: float) -> str:
        """The status text now."""
        out = self.controller.last_output
        rows = self.controller.log.rows
        row = rows[-1] if rows else None

        def num(i: str, fmt: str) -> str:
            v = None if row is None else row[_I[i]]
            return "-" if v is None else format(float(v), fmt)

        stage = out.stage.value if out is not None else "tare"
        p_des = f"{out.p_des:.0f}" if out is not None and math.isfinite(out.p_des) else "-"
        alpha = f"{math.degrees(out.alpha):+.1f}" if out is not None and math.isfinite(out.alpha) else "-"
        text = (
            f"t={elapsed:6.1f}s stage={stage:<6} P_s={num('p_s', '.0f'):>5} P_des={p_des:>5} "
            f"mu={num('mu', '+.2f'):>5} alpha={alpha:>5}deg"
        )
        if math.isfinite(self._theta):
            text += f" Theta={self._theta:.1f} X_c={self._x_c:.0f}"
        if self.camera is not None:
            text += f" cam={self.camera.rate():.0f}fps"
        if self.late:
            text += f" late={self.late}"
        return text

    def _write(self, text: str, final: bool) -> None:
        if self.tty:
            self.stream.write("\r" + text.ljust(120)[:160] + ("\n" if final else ""))
        else:
            self.stream.write(f"status: {text}\n")
        self.stream.flush()

    def finish(self, elapsed: float) -> None:
        """The last status line (always written, ends the redrawn line)."""
        if self.enabled:
            self._write(self.line(elapsed), final=True)


class FrameLog:
    """``--frame-log``: every camera frame as it arrived and as the controller took it.

    The reader thread calls :meth:`on_arrival` (the source's ``tagger``) with each frame: the
    rehearsal's stamp is read from its pixels (:func:`~qpflip.backends.camera.stamp.read_stamp`,
    None on a real camera) and the arrival noted. ``URBackend.read`` takes the newest frame once
    a cycle through :meth:`RigCamera.latest`; the first time a frame is taken, :meth:`on_take`
    notes when. :meth:`write` writes one row per arrival: ``seq``, ``stamp``, ``arrival_mono``
    (``time.monotonic``, comparable with the stand-in's times on the same host), ``t`` (the
    frame's time on the controller's clock), ``taken`` (controller clock, empty if never taken:
    a newer frame replaced it first) and ``taken_mono``.
    """

    def __init__(self, clock: Clock) -> None:
        self.clock = clock
        self._arrivals: list[tuple[int | None, float]] = []
        self._taken: dict[int, tuple[float, float, float]] = {}
        self._last_seq = 0

    def on_arrival(self, image: np.ndarray) -> int | None:
        """The reader thread's hook: the frame's stamp (or None); notes the arrival."""
        from qpflip.backends.camera.stamp import read_stamp

        mono = time.monotonic()
        stamp = read_stamp(image)
        self._arrivals.append((stamp, mono))
        return stamp

    def on_take(self, frame: Any) -> None:
        """Note the first time the controller's cycle took ``frame`` (a CameraFrame)."""
        if frame.seq != self._last_seq:
            self._last_seq = frame.seq
            self._taken[frame.seq] = (frame.t, self.clock(), time.monotonic())

    def write(self, path: Path) -> Path:
        """Write the CSV (see the class doc)."""
        import csv

        with path.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["seq", "stamp", "arrival_mono", "t", "taken", "taken_mono"])
            for seq, (stamp, mono) in enumerate(list(self._arrivals), start=1):
                t, taken, taken_mono = self._taken.get(seq, (None, None, None))
                w.writerow(
                    [seq, "" if stamp is None else stamp, repr(mono)]
                    + ["" if v is None else repr(v) for v in (t, taken, taken_mono)]
                )
        return path


class RigCamera:
    """The camera, the shape sensor and controller, and the status line of one ``qpflip run``."""

    def __init__(self, args: argparse.Namespace, clock: Clock) -> None:
        """Resolve the options (nothing is opened yet).

        Raises:
            ConfigError: --shape-target without --camera, a bad target, duration or vision option.
        """
        if getattr(args, "verbose", 0):
            logging.basicConfig(
                level=logging.DEBUG if args.verbose > 1 else logging.INFO,
                stream=sys.stderr,
                format="%(asctime)s %(levelname)s %(name)s: %(message)s",
            )
        self.args = args
        self.clock = clock
        self.settings: VisionSettings = vision_settings(args)
        self.spec: str | None = args.camera or self.settings.camera
        self.target = None if args.shape_target is None else parse_pair(args.shape_target, "--shape-target")
        if self.target is not None and self.spec is None:
            raise ConfigError(
                "--shape-target needs a camera: give --camera SPEC (or [camera] spec in the file)"
            )
        if args.shape_duration is not None and not args.shape_duration > 0:
            raise ConfigError(f"--shape-duration must be > 0 s, got {args.shape_duration}")
        self.source: CameraSource | None = None
        self.frame_log: FrameLog | None = FrameLog(clock) if getattr(args, "frame_log", False) else None
        self.shape_sensor: RoiShapeSensor | None = None
        self.status_line: StatusLine | None = None
        if self.spec is not None:
            from qpflip.backends.camera.spec import parse_camera_spec

            parse_camera_spec(self.spec)  # a bad spec fails here, before anything connects

    def __enter__(self) -> RigCamera:
        if self.spec is not None:
            from qpflip.backends.camera.spec import camera_from_spec

            source = camera_from_spec(self.spec, clock=self.clock)
            if self.frame_log is not None:
                source.tagger = self.frame_log.on_arrival
            self.source = source.start()
            self.shape_sensor = RoiShapeSensor(self.settings)
            log.info("camera %s: first frame %s", self.spec, self.source.stats().size)
        return self

    def __exit__(self, *exc: object) -> None:
        if self.source is not None:
            self.source.close()

    def latest(self) -> tuple[np.ndarray, float] | None:
        """The camera's newest frame for ``URBackend(camera=...)`` (None without a camera)."""
        if self.source is None:
            return None
        if self.frame_log is None:
            return self.source.latest()
        frame = self.source.latest_frame()
        if frame is None:
            return None
        self.frame_log.on_take(frame)
        return frame.image, frame.t

    def write_frame_log(self, folder: str | Path) -> Path | None:
        """Write ``run_frames.csv`` (with ``--frame-log``; see :class:`FrameLog`)."""
        if self.frame_log is None:
            return None
        return self.frame_log.write(Path(folder) / "run_frames.csv")

    @property
    def camera(self) -> Callable[[], tuple[np.ndarray, float] | None] | None:
        """``URBackend``'s ``camera=`` argument: :meth:`latest`, or None without a camera."""
        return None if self.source is None else self.latest

    def sync(self, backend: Any, clock: Any, timeout: float = 1.0) -> None:
        """Put the sensors' clock on the controller's (``clock.sync``), then keep the arm still
        (zero commands, so the RTDE watchdog is fed) until a tactile frame, and a camera frame
        if there is a camera, stamped after the sync has arrived: frames stamped before it are on
        the host's clock, and the tare would compare the two time bases.

        Raises:
            SensorError: no such frame within ``timeout`` s.
        """
        from qpflip.errors import SensorError

        clock.sync(backend.read().t)
        deadline = time.monotonic() + timeout
        while True:
            obs = backend.read()
            backend.command(np.zeros(6))
            tactile_ok = obs.tactile is not None and abs(obs.tactile.t - obs.t) < 0.1
            camera_ok = self.source is None or (obs.image_t is not None and abs(obs.image_t - obs.t) < 0.25)
            if tactile_ok and camera_ok:
                return
            if time.monotonic() > deadline:
                missing = "tactile" if not tactile_ok else "camera"
                raise SensorError(
                    f"no {missing} frame within {timeout:g} s of syncing the clocks: is the "
                    f"{'XELA server' if missing == 'tactile' else 'camera'} streaming?"
                )

    def stage_machine(self, config: StageConfig | None = None) -> StageMachine:
        """The stage machine, with Shape Control to the target when one is given."""
        config = config or StageConfig()
        if self.args.shape_duration is not None:
            config = replace(config, shape_duration=self.args.shape_duration)
        shape = None if self.target is None else ShapeController(ShapeControlConfig(*self.target))
        return StageMachine(config, shape_controller=shape)

    def status(self, controller: Controller) -> StatusLine:
        """The progress callback of ``Controller.run``: the live status line."""
        self.status_line = StatusLine(
            controller,
            camera=self.source,
            enabled=not (self.args.no_status or getattr(self.args, "quiet", False)),
        )
        return self.status_line

    def finish(self, result: EpisodeResult) -> None:
        """End the status line; add the camera's and the cycle timing's counters to the summary."""
        s: dict[str, Any] = result.log.summary
        if self.status_line is not None:
            self.status_line.finish(result.duration)
            s["cycles_late"] = self.status_line.late
            s["cycle_gap_max_s"] = self.status_line.worst
        if self.source is not None:
            st = self.source.stats()
            s["camera"] = {
                "spec": self.spec,
                "frames": st.frames,
                "dropped": st.dropped,
                "overwritten": st.overwritten,
                "errors": st.errors,
                "reopens": st.reopens,
                "size": st.size,
                "last_error": st.last_error,
            }
        if self.target is not None:
            s["shape_target"] = list(self.target)
