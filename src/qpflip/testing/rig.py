"""The rig rehearsal: one loopback stand-in for the whole rig, driven by the simulator.

- **UR5**: the fake UR controller (:mod:`qpflip.testing.fake_ur`) on 127.0.0.1:29999/30003/30004,
  in its own process (:mod:`qpflip.testing.rig_server`). Its joints integrate the speedJ/servoJ
  commands ur_rtde sends, and after every controller tick the simulated page and pad
  (:class:`~qpflip.testing.rig_world.RigWorld`: the same page and pad models as ``qpflip sim``)
  are stepped with those joints.
- **XELA server**: :class:`~qpflip.testing.fake_xela.FakeXela` on an OS-chosen loopback port,
  broadcasting the simulated pad's latest raw sample at 100 Hz.
- **Camera**: :class:`~qpflip.testing.mjpeg_server.MjpegServer`, an MJPEG-over-HTTP stream at
  30 fps rendered by the simulator's Shape Control camera
  (:func:`~qpflip.sim.camera_config.shape_camera_config`) from the simulated page edge.

The parent process (this module) asks the controller process for the pad sample and the scene
over the fake's control pipe. ``qpflip run --robot 127.0.0.1 --xela URL --camera URL`` then runs
the paper's method through ur_rtde, websocket-client and OpenCV, unchanged (:meth:`run_args`).
Everything binds 127.0.0.1 only and stops on :meth:`RigStandIn.close` or after ``lifetime``.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from qpflip.backends.camera.stamp import MODULUS as STAMP_MODULUS
from qpflip.backends.camera.stamp import write_stamp
from qpflip.config import load_robot_config
from qpflip.errors import ConfigError
from qpflip.sim.books import get_book
from qpflip.sim.camera import SyntheticCamera
from qpflip.sim.camera_config import shape_camera_config
from qpflip.tactile_frame import N_TAXELS, REST_COUNT
from qpflip.testing.fake_ur import FakeUR, FakeURConfig
from qpflip.testing.fake_xela import FakeXela, FakeXelaConfig
from qpflip.testing.mjpeg_server import MjpegConfig, MjpegServer

log = logging.getLogger(__name__)

#: Paper Table II targets (Theta [deg], X_c [px]) by simulator book (docs/results.md).
SHAPE_TARGETS: dict[int, tuple[float, float]] = {1: (183.198, 780.0), 3: (215.0, 979.0)}
_VERSIONS = {0.008: (3, 15, 7, 106331), 0.002: (5, 11, 1, 108318)}


@dataclass(frozen=True, slots=True)
class RigConfig:
    """The stand-in.

    Attributes:
        book: Simulator book 1..7 (paper Table I).
        period: Controller period [s]: 0.008 (CB3 3.x, 125 Hz) or 0.002 (e-Series 5.x, 500 Hz).
        robot: Robot file (None: robots/ur5.toml); the arm starts at its nominal posture.
        seed: Seed of the pad and camera noise.
        fps: Camera frame rate.
        jpeg_quality: JPEG quality of the stream.
        xela_rate: XELA broadcast rate [Hz].
        lifetime: Every part stops by itself after this long [s].
    """

    book: int = 1
    period: float = 0.008
    robot: str | None = None
    seed: int = 0
    fps: float = 30.0
    jpeg_quality: int = 90
    xela_rate: float = 100.0
    lifetime: float = 600.0

    def __post_init__(self) -> None:
        if self.period not in _VERSIONS:
            raise ConfigError(
                f"--period must be 0.008 (CB3, 125 Hz) or 0.002 (e-Series, 500 Hz), got {self.period}"
            )
        if not 0 < self.lifetime <= 7200:
            raise ConfigError(f"lifetime must be in (0, 7200] s, got {self.lifetime}")
        get_book(self.book)  # ConfigError for an unknown book


@dataclass(frozen=True, slots=True)
class RenderedFrame:
    """One camera frame the stand-in rendered (times ``time.monotonic`` of this process).

    Attributes:
        stamp: The number written into its pixels.
        scene_t: The fake controller's time of the scene it shows [s].
        asked: When the scene was asked for [s].
        scene_wall: When the scene arrived [s].
        encoded: When the JPEG was ready [s].
        separated: The page was lifted.
    """

    stamp: int
    scene_t: float
    asked: float
    scene_wall: float
    encoded: float
    separated: bool


class _RigProcess(FakeUR):
    """The fake controller process running :mod:`qpflip.testing.rig_server`; requests are locked
    (the XELA thread, the camera thread and the caller share the pipe)."""

    server_module = "qpflip.testing.rig_server"

    def __init__(self, config: FakeURConfig, world: dict[str, object]) -> None:
        super().__init__(config, answer_timeout=5.0)
        self.world_spec = world
        self.lock = threading.Lock()

    def _server_args(self) -> list[str]:
        return [json.dumps(self.config.to_dict()), json.dumps(self.world_spec)]

    def _request(self, req: dict[str, object]) -> dict[str, object]:
        with self.lock:
            return super()._request(req)


class RigStandIn:
    """A running stand-in for the rig (a context manager; :meth:`close` ends every part)."""

    def __init__(self, config: RigConfig = RigConfig()) -> None:
        """Start the controller process, the XELA server and the camera stream.

        Raises:
            PortsInUseError: 29999, 30003 or 30004 is taken (another fake, a URSim).
        """
        self.config = config
        robot = load_robot_config(config.robot)
        lim = robot.limits
        self.robot = robot
        self.ur = _RigProcess(
            FakeURConfig(
                version=_VERSIONS[config.period],
                q0=tuple(robot.q_nominal.tolist()),
                q_min=tuple(lim.q_min.tolist()),
                q_max=tuple(lim.q_max.tolist()),
                max_lifetime=config.lifetime,
            ),
            {"book": config.book, "seed": config.seed, "robot": config.robot},
        )
        self.camera = SyntheticCamera(shape_camera_config())
        self._rng = np.random.default_rng(config.seed + 7)
        self._jpeg: bytes | None = None
        self._last_render = -1.0
        self.renders = 0
        self.rendered: deque[RenderedFrame] = deque(maxlen=int(config.fps * config.lifetime) + 1)
        """One :class:`RenderedFrame` per rendering (its stamp is the rendering's number)."""
        self.pad_requests = 0
        self.request_errors = 0
        self._closed = False
        self.xela: FakeXela | None = None
        self.mjpeg: MjpegServer | None = None
        self.ur.start()
        try:
            self.xela = FakeXela(
                FakeXelaConfig(rate=config.xela_rate, max_lifetime=config.lifetime), values=self._pad_values
            )
            self.mjpeg = MjpegServer(
                self._frame,
                MjpegConfig(fps=config.fps, quality=config.jpeg_quality, max_lifetime=config.lifetime),
            )
        except BaseException:
            self.close()
            raise

    # -- the sensors' sources --------------------------------------------------------------
    def _pad_values(self, t: float) -> np.ndarray:
        self.pad_requests += 1
        try:
            pad = self.ur._request({"op": "pad"})
        except Exception as exc:  # the process ended or hung: serve a rest frame, say it once
            self.request_errors += 1
            if self.request_errors == 1:
                log.warning("rig stand-in: pad request failed: %s", exc)
            return np.full((N_TAXELS, 3), REST_COUNT)
        raw = np.asarray(pad["raw"], dtype=float).reshape(N_TAXELS, 3)
        return np.clip(np.round(raw), 0, 65535)

    def _frame(self) -> tuple[bytes, int] | None:
        """The newest JPEG and its stamp: rendered from the page while it is lifted (the only
        time Shape Control looks), else the last rendering again (re-rendered once a second).
        Each rendering carries its number in the pixels (:mod:`qpflip.backends.camera.stamp`)."""
        import cv2

        asked = time.monotonic()
        try:
            scene = self.ur._request({"op": "scene"})
        except Exception:
            self.request_errors += 1
            return None if self._jpeg is None else (self._jpeg, self.renders)
        now = time.monotonic()
        if self._jpeg is None or scene["separated"] or now - self._last_render > 1.0:
            image = self.camera.render(
                np.asarray(scene["curve"], dtype=float),
                float(scene["t"]),  # type: ignore[arg-type]
                self._rng,
                np.asarray(scene["finger"], dtype=float),
            )
            write_stamp(image, self.renders + 1)
            ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, self.config.jpeg_quality])
            if ok:
                self._jpeg, self._last_render = buf.tobytes(), now
                self.renders += 1
                self.rendered.append(
                    RenderedFrame(
                        self.renders % STAMP_MODULUS,
                        float(scene["t"]),  # type: ignore[arg-type]
                        asked,
                        now,
                        time.monotonic(),
                        bool(scene["separated"]),
                    )
                )
        return None if self._jpeg is None else (self._jpeg, self.renders % STAMP_MODULUS)

    def frame_timing(self) -> list[dict[str, object]]:
        """Every rendering with when it was sent (:attr:`rendered` joined with the MJPEG server's
        :attr:`~qpflip.testing.mjpeg_server.MjpegServer.timing` by stamp; times ``time.monotonic``)."""
        sent: dict[int, float] = {}
        if self.mjpeg is not None:
            for rec in list(self.mjpeg.timing):
                if rec.tag is not None and rec.sent is not None and rec.tag not in sent:
                    sent[rec.tag] = rec.sent
        return [
            {
                "stamp": r.stamp,
                "scene_t": r.scene_t,
                "asked": r.asked,
                "scene_wall": r.scene_wall,
                "encoded": r.encoded,
                "sent": sent.get(r.stamp),
                "separated": r.separated,
            }
            for r in list(self.rendered)
        ]

    # -- what to run against it ------------------------------------------------------------
    @property
    def xela_url(self) -> str:
        """``ws://127.0.0.1:PORT`` of the XELA stand-in."""
        assert self.xela is not None
        return self.xela.url

    @property
    def camera_url(self) -> str:
        """``http://127.0.0.1:PORT/stream.mjpg`` of the camera stand-in."""
        assert self.mjpeg is not None
        return self.mjpeg.url

    def spine_pixel(self) -> tuple[float, float]:
        """The spine's pixel in the stand-in's camera (``--spine-end X,Y``)."""
        x, y = self.camera.spine_pixel()
        return round(x, 1), round(y, 1)

    def run_args(
        self, out: str | Path | None = None, latency_cycles: int = 2, tactile_latency: float | None = None
    ) -> list[str]:
        """``qpflip run`` arguments against this stand-in (Shape Control to the book's Table II
        target when it has one, else holding the page).

        ``tactile_latency`` (None: this stand-in's, one period of the link + 10 ms of XELA
        transport + 5 ms of its unsynchronised 100 Hz re-broadcast, docs/hardware.md sec. 9)."""
        if tactile_latency is None:
            tactile_latency = self.config.period + 0.015
        x, y = self.spine_pixel()
        args = [
            "run",
            "--robot",
            "127.0.0.1",
            "--xela",
            self.xela_url,
            "--camera",
            self.camera_url,
            "--spine-end",
            f"{x},{y}",
            "--latency-cycles",
            str(latency_cycles),
            "--tactile-latency",
            f"{tactile_latency:g}",
            "--frame-log",
        ]
        target = SHAPE_TARGETS.get(self.config.book)
        if target is not None:
            args += ["--shape-target", f"{target[0]:g},{target[1]:g}", "--shape-duration", "20"]
        if self.config.robot:
            args += ["--config", self.config.robot]
        return args + ["--out", str(out or f"runs/rig-book{self.config.book}")]

    # -- faults ----------------------------------------------------------------------------
    def inject(self, kind: str) -> None:
        """Inject a fault: ``xela_frozen``, ``camera_frozen``, ``camera_dropped``,
        ``protective_stop`` or ``link_dropped``.

        Raises:
            ConfigError: an unknown kind.
        """
        assert self.xela is not None and self.mjpeg is not None
        if kind == "xela_frozen":
            self.xela.freeze()
        elif kind == "camera_frozen":
            self.mjpeg.freeze()
        elif kind == "camera_dropped":
            self.mjpeg.drop_connections(refuse_for=None)
        elif kind == "protective_stop":
            self.ur.protective_stop("injected by the rehearsal")
        elif kind == "link_dropped":
            self.ur.drop_connection(refuse_for=None)
        else:
            raise ConfigError(f"unknown fault {kind!r}; known: {', '.join(FAULTS)}")

    # -- state -------------------------------------------------------------------------------
    def state(self) -> dict[str, object]:
        """The fake controller's state (q, qd, modes) and the world's summary."""
        s = dict(self.ur.state())
        s.update(self.ur._request({"op": "world"}))
        s.pop("ok", None)
        return s

    def close(self) -> None:
        """Stop the camera, the XELA server and the controller process (idempotent)."""
        if self._closed:
            return
        self._closed = True
        for part in (self.mjpeg, self.xela):
            if part is not None:
                part.close()
        self.ur.close()

    def __enter__(self) -> RigStandIn:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


FAULTS = ("xela_frozen", "camera_frozen", "camera_dropped", "protective_stop", "link_dropped")
"""The faults :meth:`RigStandIn.inject` knows (Ctrl-C is the caller's: SIGINT to ``qpflip run``)."""
