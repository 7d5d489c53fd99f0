"""Pinocchio model of the arm with the finger frame F added (docs/design.md sec. 2).

F's origin is the centre of the tactile pad at the tip of a stick on ``tool0``; z_F points out of
the pad into the object. :meth:`FingerRobot.kinematics` returns F's world pose and its 6x6
Jacobian in F's own axes (Pinocchio ``LOCAL``), the only kinematics the servo needs per cycle.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin

from qpflip.config import NQ, RobotConfig
from qpflip.errors import ConfigError, RobotModelError, ShapeError

ERD_PREFIX = "example-robot-data:"


def _load_model(config: RobotConfig) -> pin.Model:
    """Build the Pinocchio model named by ``config.urdf``."""
    if config.urdf.startswith(ERD_PREFIX):
        name = config.urdf[len(ERD_PREFIX) :]
        try:
            import example_robot_data
        except ImportError as exc:  # pragma: no cover - a dependency of the package
            raise RobotModelError(
                "example_robot_data is not importable; install 'example-robot-data-loaders'"
            ) from exc
        model = _erd_kinematic_model(name)
        if model is not None:
            return model
        try:
            return example_robot_data.load(name).model
        except Exception as exc:
            raise RobotModelError(f"example-robot-data has no robot {name!r}: {exc}") from None
    path = Path(config.urdf)
    if not path.is_absolute() and config.source is not None:
        path = config.source.parent / path
    if not path.is_file():
        raise RobotModelError(f"URDF file {str(path)!r} not found (robot.urdf in {config.source})")
    try:
        return pin.buildModelFromUrdf(str(path))
    except Exception as exc:
        raise RobotModelError(f"cannot parse URDF {str(path)!r}: {exc}") from None


def _erd_kinematic_model(name: str) -> pin.Model | None:
    """The model that ``example_robot_data.load(name).model`` returns, without the collision and
    visual geometry (meshes) that ``load`` also builds (~0.6 s for the UR5, ~1 ms without).

    The same steps as the loader for a fixed-base URDF robot: ``pin.buildModelFromUrdf`` of the
    loader's file, then its SRDF's reference postures and rotor parameters
    (``readParamsFromSrdf``); the result compares equal (``==``) to ``load(name).model``
    (``tests/test_config.py``). None when the loader is not of that form (a free-flyer, an SDF
    file, another package layout): then the caller uses ``load`` itself.
    """
    try:
        from os.path import join

        from example_robot_data.robots_loader import ROBOTS
        from example_robot_data.utils import getModelPath, readParamsFromSrdf

        loader = ROBOTS[name]
        if loader.free_flyer or not loader.urdf_filename or getattr(loader, "sdf_filename", ""):
            return None
        urdf = join(loader.path, loader.urdf_subpath, loader.urdf_filename)
        root = loader.model_path if loader.model_path is not None else getModelPath(urdf)
        model = pin.buildModelFromUrdf(join(root, urdf))
        if loader.srdf_filename:
            srdf = join(root, loader.path, loader.srdf_subpath, loader.srdf_filename)
            readParamsFromSrdf(model, srdf, False, loader.has_rotor_parameters, loader.ref_posture)
        return model
    except Exception:  # any other layout of the loaders package: its own load()
        return None


def finger_placement(config: RobotConfig) -> pin.SE3:
    """Placement of F in ``tool0``: the stick along z_tool0, then the pad offset, then ``rpy``."""
    f = config.finger
    translation = np.array([0.0, 0.0, f.stick_length]) + np.asarray(f.pad_offset, dtype=float)
    return pin.SE3(pin.rpy.rpyToMatrix(*f.rpy), translation)


class FingerRobot:
    """The arm's kinematics, with the finger frame F added to the model.

    Attributes:
        config: The validated robot description.
        model: Pinocchio model (6 joints).
        data: Pinocchio workspace owned by this object (not thread-safe: one per servo).
        finger_id: Frame index of F.
        tool_id: Frame index of ``config.tool_frame``.
    """

    def __init__(self, config: RobotConfig) -> None:
        self.config = config
        self.model = _load_model(config)
        if self.model.nq != NQ or self.model.nv != NQ:
            raise RobotModelError(f"expected a {NQ}-joint arm, the model has nq={self.model.nq}")
        if not self.model.existFrame(config.tool_frame):
            names = [fr.name for fr in self.model.frames]
            raise RobotModelError(f"unknown tool frame {config.tool_frame!r}; the model has {names}")
        self.tool_id = self.model.getFrameId(config.tool_frame)
        lo, hi = self.model.lowerPositionLimit, self.model.upperPositionLimit
        limits = config.limits
        outside = np.flatnonzero((limits.q_min < lo - 1e-9) | (limits.q_max > hi + 1e-9))
        if outside.size:
            raise RobotModelError(
                f"[limits] q_min/q_max exceed the URDF's range for joint(s) {outside.tolist()}: "
                f"URDF lower {lo.tolist()}, upper {hi.tolist()}"
            )
        tool = self.model.frames[self.tool_id]
        frame = pin.Frame(
            config.finger.frame,
            tool.parentJoint,
            self.tool_id,
            tool.placement * finger_placement(config),
            pin.FrameType.OP_FRAME,
        )
        self.finger_id = self.model.addFrame(frame)
        self.constraint_frames = self._add_constraint_frames(config)
        self.data = self.model.createData()
        self._q = np.zeros(NQ)

    def _add_constraint_frames(self, config: RobotConfig) -> dict[str, int]:
        """Frame index of each ``[[constraints]]`` point: the named frame itself, or a new frame at
        ``point`` in it (named after the constraint), fixed to the same joint.

        Raises:
            ConfigError: a constraint names a frame the model does not have.
        """
        out: dict[str, int] = {}
        for c in config.constraints:
            if not self.model.existFrame(c.frame):
                names = [fr.name for fr in self.model.frames]
                raise ConfigError(
                    f"[[constraints]] {c.name!r}: unknown frame {c.frame!r}; the model has {names}"
                )
            fid = self.model.getFrameId(c.frame)
            if any(c.point):
                parent = self.model.frames[fid]
                offset = pin.SE3(np.eye(3), np.asarray(c.point, dtype=float))
                fid = self.model.addFrame(
                    pin.Frame(
                        f"constraint:{c.name}",
                        parent.parentJoint,
                        fid,
                        parent.placement * offset,
                        pin.FrameType.OP_FRAME,
                    )
                )
            out[c.name] = fid
        return out

    def clone(self) -> FingerRobot:
        """Another FingerRobot on the same (read-only) model with its own workspace (no URDF re-parse)."""
        other = object.__new__(FingerRobot)
        other.config, other.model = self.config, self.model
        other.tool_id, other.finger_id = self.tool_id, self.finger_id
        other.constraint_frames = dict(self.constraint_frames)
        other.data = self.model.createData()
        other._q = np.zeros(NQ)
        return other

    def _check_q(self, q: np.ndarray) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape != (NQ,):
            raise ShapeError(f"q must have shape ({NQ},), got {q.shape}")
        return q

    def kinematics(self, q: np.ndarray) -> tuple[pin.SE3, np.ndarray]:
        """World pose of F and its 6x6 LOCAL Jacobian (rows [v; w] in F's axes) at ``q``.

        One forward pass (``computeJointJacobians`` also places every joint), then F's placement
        (one SE3 product) and its Jacobian. The returned Jacobian is a fresh array; the pose is
        Pinocchio's own object, overwritten by the next call (copy it to keep it).
        """
        model, data, fid = self.model, self.data, self.finger_id
        pin.computeJointJacobians(model, data, self._check_q(q))
        pose = pin.updateFramePlacement(model, data, fid)
        return pose, pin.getFrameJacobian(model, data, fid, pin.LOCAL)

    def jacobian_unchecked(self, q: np.ndarray) -> np.ndarray:
        """F's 6x6 LOCAL Jacobian for a ``q`` already known to be a finite float (6,) array (hot path).

        Also updates ``data.oMf[finger_id]`` like :meth:`kinematics`.
        """
        model, data, fid = self.model, self.data, self.finger_id
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacement(model, data, fid)
        return pin.getFrameJacobian(model, data, fid, pin.LOCAL)

    def finger_pose(self, q: np.ndarray) -> pin.SE3:
        """World pose of F at ``q`` (a copy); joint placements plus one frame, no Jacobian."""
        pin.forwardKinematics(self.model, self.data, self._check_q(q))
        return pin.SE3(pin.updateFramePlacement(self.model, self.data, self.finger_id))

    def finger_frame(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World position (3,) and rotation (3, 3) of F at ``q``: the values of
        :meth:`finger_pose` as views of one fresh (4, 4) array (no SE3 copy, no property calls)."""
        pin.forwardKinematics(self.model, self.data, self._check_q(q))
        placement = pin.updateFramePlacement(self.model, self.data, self.finger_id).homogeneous
        return placement[:3, 3], placement[:3, :3]

    def frame_positions(self, q: np.ndarray, frame_ids: list[int]) -> np.ndarray:
        """(k, 3) world positions of the frames ``frame_ids`` at ``q`` (one forward pass, exact)."""
        model, data = self.model, self.data
        pin.forwardKinematics(model, data, self._check_q(q))
        return np.array([pin.updateFramePlacement(model, data, fid).translation for fid in frame_ids])

    def tool_pose(self, q: np.ndarray) -> pin.SE3:
        """World pose of the tool flange frame at ``q`` (a copy)."""
        pin.framesForwardKinematics(self.model, self.data, self._check_q(q))
        return pin.SE3(self.data.oMf[self.tool_id])

    def taxel_positions(self) -> np.ndarray:
        """(rows*cols, 3) taxel centres in F, row-major from the top-left taxel (XELA order).

        Columns run along y_F (left columns at -y_F), rows along x_F; the pad plane is z_F = 0.
        """
        pad = self.config.pad
        rows, cols = np.mgrid[0 : pad.rows, 0 : pad.cols]
        y = (cols.ravel() - (pad.cols - 1) / 2) * pad.pitch
        x = ((pad.rows - 1) / 2 - rows.ravel()) * pad.pitch
        return np.column_stack([x, y, np.zeros_like(x)])
