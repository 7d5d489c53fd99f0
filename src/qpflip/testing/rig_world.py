"""The simulated page and pad, driven by a joint trajectory that something else integrates (the fake
UR controller's joints, in the rig rehearsal): the same page model, pad model and camera scene as
``qpflip sim`` (:class:`~qpflip.backends.sim.SimBackend`), without the simulated arm."""

from __future__ import annotations

import math

import numpy as np

from qpflip.backends.sim import SimConfig, book_frame
from qpflip.config import RobotConfig
from qpflip.servo.robot import FingerRobot
from qpflip.sim.books import Book
from qpflip.sim.pad import PadPose
from qpflip.sim.page import ContactState, PageModel
from qpflip.sim.taxels import TaxelModel
from qpflip.tactile_frame import TactileFrame


class RigWorld:
    """Page + pad of one book, stepped with the measured joint positions.

    The book is placed as in :class:`~qpflip.backends.sim.SimBackend`: the finger at the robot
    file's nominal posture is ``clearance`` above the page at ``press_y`` from the spine, so the
    arm must start at ``robot.q_nominal``.
    """

    def __init__(self, robot: RobotConfig, book: Book, config: SimConfig | None = None) -> None:
        config = config or SimConfig()
        self.robot = robot
        self.book = book
        self.config = config
        self.kin = FingerRobot(robot)
        self.page = PageModel(book, config.page)
        self.taxels = TaxelModel(config.page.pad, config.taxels, np.random.default_rng(config.seed + 1))
        self.origin, self.R_bw = book_frame(
            self.kin, robot.q_nominal, config.press_y, config.page.z_top + config.clearance
        )
        self._R_wb = self.R_bw.T
        self.steps = 0
        self.t = 0.0
        self.q = robot.q_nominal.copy()
        self.contact: ContactState = self.page.step(self.pad_pose(self.q), 0.0)
        self.tactile: TactileFrame = self.taxels.frame(0.0, self.contact)

    def pad_pose(self, q: np.ndarray) -> PadPose:
        """The pad's in-plane pose in the book frame W at joint angles ``q``."""
        position, rotation = self.kin.finger_frame(np.asarray(q, dtype=float))
        return PadPose.from_frame(self._R_wb @ (position - self.origin), self._R_wb @ rotation)

    def step(self, t: float, q: list[float] | np.ndarray, dt: float) -> None:
        """Advance the page by ``dt`` to time ``t`` with the finger at ``q``; sample the pad."""
        self.t = t
        self.q = np.asarray(q, dtype=float)
        self.contact = self.page.step(self.pad_pose(self.q), dt)
        self.tactile = self.taxels.frame(t, self.contact)
        self.steps += 1

    def finger_silhouette(self, width: float = 0.02) -> np.ndarray:
        """(4, 2) polygon (y, z) in W of the stick (occludes markers in the camera)."""
        pose = self.pad_pose(self.q)
        zy, zz = pose.z_axis
        base = np.array([pose.y, pose.z])
        back = base - self.robot.finger.stick_length * np.array([zy, zz])
        side = 0.5 * width * np.array([-zz, zy])
        return np.array([base + side, back + side, back - side, base - side])

    def scene(self, max_points: int = 160) -> dict[str, object]:
        """What the camera needs (JSON-ready): time, page edge (y, z) [m], finger, separated."""
        curve = np.asarray(self.contact.curve(), dtype=float)
        if len(curve) > max_points:
            idx = np.unique(np.linspace(0, len(curve) - 1, max_points).round().astype(int))
            curve = curve[idx]
        return {
            "t": self.t,
            "curve": curve.tolist(),
            "finger": self.finger_silhouette().tolist(),
            "separated": bool(self.contact.separated),
        }

    def pad(self) -> dict[str, object]:
        """The pad's latest sample (JSON-ready): its time and the (16, 3) raw counts, flat."""
        raw = np.asarray(self.tactile.raw, dtype=float)
        return {"t": self.t, "sample_t": float(self.tactile.t), "raw": raw.reshape(-1).tolist()}

    def state(self) -> dict[str, object]:
        """A summary for reports: time, steps, contact, pad pose, P_s ground truth if any."""
        pose = self.pad_pose(self.q)
        return {
            "t": self.t,
            "steps": self.steps,
            "separated": bool(self.contact.separated),
            "pad_y": pose.y,
            "pad_z": pose.z,
            "pad_theta_deg": math.degrees(pose.theta),
        }
