"""The simulated rig: a UR5 that integrates joint velocities, the page model, the XELA pad model
and the synthetic camera, behind the same :class:`~qpflip.backends.base.Backend` interface as the
real UR5 (docs/design.md sec. 3 and 5).

Timing per cycle, as on the rig: :meth:`SimBackend.read` returns the state at ``t_k``;
:meth:`SimBackend.command` holds ``qd`` over ``[t_k, t_k + dt]`` (optionally through a first-order
velocity lag, time constant ``velocity_lag``), advances the page by ``dt`` with the finger's new
pose, and samples the sensors: the pad at ~100 Hz (held between samples), the camera at 30 fps.

Like the real controller, the sim enforces the joint limits of the robot file: a joint beyond
``[q_min, q_max]`` is a protective stop (``ProtectiveStopError`` from the next ``read`` or
``command``, the arm halted where it is), never a silent clip.

Only this module imports :mod:`qpflip.sim`. The controller sees nothing but the Observation;
:attr:`SimBackend.contact` (the page's ground truth) is for tests and figures.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from qpflip.backends.base import Observation
from qpflip.config import NQ, RobotConfig
from qpflip.errors import BackendError, ProtectiveStopError, ShapeError
from qpflip.servo.robot import FingerRobot
from qpflip.sim.books import NOMINAL_PRESS_Y, Book
from qpflip.sim.camera import SyntheticCamera
from qpflip.sim.camera_config import CameraConfig, shape_camera_config
from qpflip.sim.pad import PadPose
from qpflip.sim.page import ContactState, PageConfig, PageModel
from qpflip.sim.taxels import TaxelConfig, TaxelModel


@dataclass(frozen=True)
class SimConfig:
    """The simulated rig.

    Attributes:
        press_y: Distance of the finger from the spine at the start [m] (the book is placed so
            that the finger at the robot file's nominal posture is above this point).
        clearance: Height of the pad above the page at the start [m].
        velocity_lag: Time constant of the joints' response to a velocity command [s] (0: none).
        camera: Render camera frames (30 fps); off, ``Observation.image`` stays None.
        camera_config: Camera intrinsics, pose and markers (default: the Shape Control camera,
            :func:`~qpflip.sim.camera.shape_camera_config`).
        camera_only_lifted: Render frames only while the page is off the block (the rest of the
            episode has no use for them; rendering costs ~20 ms per frame).
        seed: Seed of every random source (taxel offsets and noise, camera noise).
        page: Page scene (pad geometry, block height).
        taxels: Pad sensor model (gain, noise, rate).
    """

    press_y: float = NOMINAL_PRESS_Y
    clearance: float = 0.004
    velocity_lag: float = 0.0
    camera: bool = False
    camera_config: CameraConfig = field(default_factory=shape_camera_config)
    camera_only_lifted: bool = True
    seed: int = 0
    page: PageConfig = field(default_factory=PageConfig)
    taxels: TaxelConfig = field(default_factory=TaxelConfig)


def book_frame(
    robot: FingerRobot, q: np.ndarray, press_y: float, height: float
) -> tuple[np.ndarray, np.ndarray]:
    """Pose ``(origin, R_base_W)`` of the book frame W in the robot base frame.

    W is placed so that at joint angles ``q`` the finger is at ``(0, press_y, height)`` in W with
    x_W along x_F, z_W = -z_F (finger pointing down) and y_W = -y_F, so that rubbing along +y_F
    moves toward the spine (``qpflip.sim.pad``).
    """
    pose = robot.finger_pose(q)
    R_bf = pose.rotation
    R_bw = np.column_stack([R_bf[:, 0], -R_bf[:, 1], -R_bf[:, 2]])
    origin = pose.translation - R_bw @ np.array([0.0, press_y, height])
    return origin, R_bw


class SimBackend:
    """The simulated UR5 + pad + camera; implements :class:`~qpflip.backends.base.Backend`."""

    def __init__(
        self,
        robot: RobotConfig,
        book: Book,
        config: SimConfig = SimConfig(),
        kinematics: FingerRobot | None = None,
    ) -> None:
        self.robot_config = robot
        self.book = book
        self.config = config
        # The sim's own kinematics (ground truth of the finger), on its own workspace.
        self._kin = kinematics.clone() if kinematics is not None else FingerRobot(robot)
        self._rng = np.random.default_rng(config.seed)
        self.page = PageModel(book, config.page)
        self.taxels = TaxelModel(config.page.pad, config.taxels, np.random.default_rng(config.seed + 1))
        self.camera = SyntheticCamera(config.camera_config) if config.camera else None
        self._q_min, self._q_max = robot.limits.q_min, robot.limits.q_max
        self._q_min_l, self._q_max_l = self._q_min.tolist(), self._q_max.tolist()  # per-cycle check on floats
        self.origin, self.R_bw = book_frame(
            self._kin, robot.q_nominal, config.press_y, config.page.z_top + config.clearance
        )
        # Rows y_W, z_W of R_W_base (= columns 1, 2 of R_bw) and the origin, as floats for pad_pose.
        self._w_rows = tuple(tuple(row) for row in self.R_bw.T.tolist()[1:])
        self._origin_l = tuple(self.origin.tolist())
        self.reset()

    # --- Backend protocol -----------------------------------------------------------------
    @property
    def period(self) -> float:
        """Control period [s] (the robot file's)."""
        return self.robot_config.period

    def reset(self) -> None:
        """Arm at the nominal posture at rest, flat page, time 0."""
        self.t = 0.0
        self.q = self.robot_config.q_nominal.copy()
        self.qd = np.zeros(NQ)
        self.fault: ProtectiveStopError | None = None
        self.closed = False
        self.page.reset()
        self.taxels.reset()
        self.contact: ContactState = self.page.step(self.pad_pose(), 0.0)
        self._tactile = self.taxels.frame(self.t, self.contact)
        self._frame: _Frame | None = None  # the newest camera frame, rendered when first looked at
        self._image_t: float | None = None
        self._sample_camera()

    def read(self) -> Observation:
        """The state at the start of this cycle.

        Its ``image`` is the newest camera frame, rendered when it is first read (a frame that
        nothing reads is never drawn: the pixels are the same either way, see :class:`_Frame`).
        """
        if self.closed or self.fault is not None:
            self._check_usable()
        # Observation(t, q, qd, tactile, image, image_t) through its slots: the frozen
        # dataclass's __init__ (one object.__setattr__ per field) costs twice as much per cycle.
        frame = self._frame
        obs = _new_object(Observation if frame is None else _FrameObservation)
        _set_t(obs, self.t)
        _set_q(obs, self.q.copy())
        _set_qd(obs, self.qd.copy())
        _set_tactile(obs, self._tactile)
        if frame is None:
            _set_image(obs, None)
        else:
            _set_frame(obs, frame)
        _set_image_t(obs, self._image_t)
        return obs

    def command(self, qd: np.ndarray) -> None:
        """Hold ``qd`` [rad/s] over one period and advance the world."""
        if self.closed or self.fault is not None:
            self._check_usable()
        qd = np.asarray(qd, dtype=float)
        if qd.shape != (NQ,):
            raise ShapeError(f"qd must have shape ({NQ},), got {qd.shape}")
        # A finite sum means every entry is finite (NaN / inf propagate); only otherwise look closer.
        if not math.isfinite(sum(qd.tolist())) and not np.isfinite(qd).all():
            self._protective_stop(f"non-finite velocity command {qd.tolist()}")
        self._advance(qd)

    def stop(self) -> None:
        """Decelerate to rest (velocity ramped down at the robot file's acceleration caps)."""
        if self.closed or self.fault is not None:
            return
        a_dt = self.robot_config.limits.acceleration_max * self.period
        for _ in range(10_000):
            if not np.any(self.qd):
                break
            self._advance(np.sign(self.qd) * np.maximum(np.abs(self.qd) - a_dt, 0.0), lag=False)
            if self.fault is not None:
                break

    def close(self) -> None:
        """Stop and release (idempotent)."""
        if not self.closed:
            self.stop()
            self.closed = True

    def __enter__(self) -> SimBackend:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- the world ----------------------------------------------------------------------------
    def pad_pose(self) -> PadPose:
        """The pad's in-plane pose in the book frame W, from the sim's joint state.

        The sim's own forward kinematics of ``q`` (never the controller's; the Pinocchio calls
        of :meth:`FingerRobot.finger_frame`, with one ``tolist`` of the placement), then the
        change to W on plain floats: only the (y, z) rows of ``R_W_base @ (p - origin)`` and the
        two entries of ``R_W_base @ R`` that :meth:`PadPose.from_frame` reads
        (theta = atan2(R[1, 2], -R[2, 2])). Same formula as
        ``PadPose.from_frame(R_wb @ (p - origin), R_wb @ R)``; the 3-term sums are not fused as
        in BLAS, so a value may differ from that form in the last bit.
        """
        q, kin = self.q, self._kin
        if type(q) is np.ndarray and q.dtype == np.float64 and q.shape == (NQ,):  # the sim's own q
            pin.forwardKinematics(kin.model, kin.data, q)
            (_, _, r0, x), (_, _, r1, y), (_, _, r2, z), _ = pin.updateFramePlacement(
                kin.model, kin.data, kin.finger_id
            ).homogeneous.tolist()  # z_F (column 2) and the position (column 3) in the base frame
        else:  # anything else (set from outside): through the checked call
            position, rotation = kin.finger_frame(q)
            x, y, z = position.tolist()
            (_, _, r0), (_, _, r1), (_, _, r2) = rotation.tolist()
        ox, oy, oz = self._origin_l
        dx, dy, dz = x - ox, y - oy, z - oz
        (a0, a1, a2), (b0, b1, b2) = self._w_rows
        py = a0 * dx + a1 * dy + a2 * dz
        pz = b0 * dx + b1 * dy + b2 * dz
        theta = math.atan2(a0 * r0 + a1 * r1 + a2 * r2, -(b0 * r0 + b1 * r1 + b2 * r2))
        if math.isfinite(py) and math.isfinite(pz) and math.isfinite(theta):
            return PadPose.trusted(py, pz, theta)
        return PadPose(py, pz, theta)  # raises NonFiniteInputError

    def finger_silhouette(self, width: float = 0.02) -> np.ndarray:
        """(4, 2) polygon (y, z) in W of the stick seen from the camera (occludes markers)."""
        pose = self.pad_pose()
        zy, zz = pose.z_axis
        base = np.array([pose.y, pose.z])
        back = base - self.robot_config.finger.stick_length * np.array([zy, zz])
        side = 0.5 * width * np.array([-zz, zy])
        return np.array([base + side, back + side, back - side, base - side])

    def _advance(self, qd_cmd: np.ndarray, lag: bool = True) -> None:
        dt = self.period
        tau = self.config.velocity_lag
        if lag and tau > 0.0:
            self.qd = self.qd + (1.0 - math.exp(-dt / tau)) * (qd_cmd - self.qd)
        else:
            self.qd = qd_cmd.copy()
        q_next = self.q + self.qd * dt
        self.t += dt
        # Plain floats for the usual, inside case; numpy only to name the joints (NaN is not beyond).
        beyond: np.ndarray | tuple[()] = ()
        for lo, x, hi in zip(self._q_min_l, q_next.tolist(), self._q_max_l):
            if not lo <= x <= hi:
                beyond = np.flatnonzero((q_next < self._q_min) | (q_next > self._q_max))
                break
        if isinstance(beyond, np.ndarray):
            self._protective_stop(
                f"joint(s) {beyond.tolist()} would pass their limits: q={q_next[beyond].tolist()}, "
                f"limits [{self._q_min[beyond].tolist()}, {self._q_max[beyond].tolist()}]"
            )
        self.q = q_next
        self.contact = self.page.step(self.pad_pose(), dt)
        self._tactile = self.taxels.frame(self.t, self.contact)
        if self.camera is not None:
            self._sample_camera()

    def _sample_camera(self) -> None:
        # Frames are taken only while the page is off the block: the controller uses images in
        # Shape Control only, and a frame of a flat page carries nothing for it. Taking a frame
        # draws its noise now (the generator's stream is the same whether it is rendered or not)
        # and keeps the page's shape record and the finger's outline; the pixels come on first use.
        camera = self.camera
        if (
            camera is not None
            and camera.frame_due(self.t)
            and (self.contact.separated or not self.config.camera_only_lifted)
        ):
            self._frame = _Frame(
                camera, self.contact, self.t, camera.noise_starts(self._rng), self.finger_silhouette()
            )
            self._image_t = self.t

    def _protective_stop(self, reason: str) -> None:
        self.qd = np.zeros(NQ)
        self.fault = ProtectiveStopError(f"simulated protective stop: {reason}")
        raise self.fault

    def _check_usable(self) -> None:
        if self.closed:
            raise BackendError("the simulated backend is closed")
        if self.fault is not None:
            raise self.fault


class _Frame:
    """One camera frame of the simulator, taken at ``t``: what its pixels depend on is kept when
    it is taken (the page's contact state, whose shape record is immutable, the noise offsets
    already drawn from the sim's generator, the finger's outline), and the pixels are rendered
    on the first call of :meth:`image` and kept (``SyntheticCamera.render`` of the same inputs:
    the same array values). The inputs are one attribute, replaced by None in one assignment once
    the pixels are kept, so a second thread reading the frame meanwhile either renders the same
    pixels again or returns those kept."""

    __slots__ = ("_image", "_inputs", "_starts", "_t")

    def __init__(
        self,
        camera: SyntheticCamera,
        contact: ContactState,
        t: float,
        starts: np.ndarray | None,
        finger: np.ndarray,
    ) -> None:
        self._inputs: tuple[SyntheticCamera, ContactState, np.ndarray] | None = (camera, contact, finger)
        self._t = t
        self._starts = starts
        self._image: np.ndarray | None = None

    @classmethod
    def developed(cls, image: np.ndarray | None) -> _Frame:
        """A frame whose pixels are ``image`` already."""
        frame = cls.__new__(cls)
        frame._inputs, frame._starts, frame._t, frame._image = None, None, math.nan, image
        return frame

    @property
    def rendered(self) -> bool:
        """Whether the pixels have been made (by :meth:`image`)."""
        return self._inputs is None

    def image(self) -> np.ndarray | None:
        """The frame's (H, W, 3) BGR uint8 pixels (rendered on the first call)."""
        inputs = self._inputs
        if inputs is None:
            return self._image
        camera, contact, finger = inputs
        image = self._image = camera.develop(contact.curve(), self._t, self._starts, finger)
        self._inputs = None  # what the pixels no longer need
        return image


class _FrameObservation(Observation):
    """An :class:`Observation` whose ``image`` is a simulated :class:`_Frame`, rendered when the
    attribute is first read (equality, ``repr`` and ``dataclasses.replace`` read it too)."""

    __slots__ = ("_frame",)
    _frame: _Frame

    @property
    def image(self) -> np.ndarray | None:
        """The frame's pixels (rendered on first read)."""
        return self._frame.image()

    @image.setter
    def image(self, value: np.ndarray | None) -> None:  # the dataclass __init__ (replace, copies)
        _set_frame(self, _Frame.developed(value))


_new_object = object.__new__
if Observation.__slots__ != ("t", "q", "qd", "tactile", "image", "image_t"):  # read() sets each one
    raise TypeError(
        f"SimBackend.read builds Observation field by field: update it for {Observation.__slots__}"
    )
_set_t, _set_q, _set_qd, _set_tactile, _set_image, _set_image_t = (
    getattr(Observation, name).__set__ for name in ("t", "q", "qd", "tactile", "image", "image_t")
)
_set_frame = vars(_FrameObservation)["_frame"].__set__  # the slot's own descriptor
