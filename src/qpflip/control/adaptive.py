"""Adaptive determination of the press forces 1P_des and 3P_des (paper sec. III-D).

- Effective rubbing: the page deforms, which tilts the finger: |delta_alpha| > delta_alpha_c
  (2 deg), delta_alpha being the finger's rotation about x_F since the rub trial started.
  It is latched for the rest of the trial (the tilt loop may later turn the finger back).
- Each ``ineffective_interval`` of rubbing that ends without effective rubbing raises
  ``P_des += dP`` (the paper's "servo cycle"; a fixed time here, so the rate of increase does
  not depend on the 125 or 500 Hz servo).
- Ineffective-rubbing counter: the sliding distance of the pad centre from its position at the
  start of the rub trial. When it reaches ``slide_threshold`` while rubbing is still ineffective,
  the trial is abandoned and restarts at Press with 0P_des := latest P_des.
- At the end of Rub, 1P_des := P_des; then 3P_des := k 1P_des (k = 0.5).

Order inside one cycle: effectiveness first, then the interval raise, then the counter. So an
interval that ends in the cycle rubbing turns effective does not raise, and a raise due in the
cycle the counter trips still happens (the restart then carries it into 0P_des).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from qpflip.control.stage_config import StageConfig
from qpflip.errors import NonFiniteInputError, ShapeError


@dataclass(frozen=True, slots=True)
class FingerPose:
    """Pose of the finger frame F in the world, from forward kinematics of the joint angles.

    Attributes:
        position: (3,) world position of the pad centre [m].
        rotation: (3, 3) world rotation of F (columns: x_F, y_F, z_F in world axes).
    """

    position: np.ndarray
    rotation: np.ndarray

    def __post_init__(self) -> None:
        p = np.asarray(self.position, dtype=float)
        r = np.asarray(self.rotation, dtype=float)
        if p.shape != (3,) or r.shape != (3, 3):
            raise ShapeError(
                f"FingerPose needs position (3,) and rotation (3, 3), got {p.shape} and {r.shape}"
            )
        if not (np.isfinite(p).all() and np.isfinite(r).all()):
            raise NonFiniteInputError("FingerPose has NaN/inf entries; check the joint state / FK")
        object.__setattr__(self, "position", p)
        object.__setattr__(self, "rotation", r)

    @classmethod
    def trusted(cls, position: np.ndarray, rotation: np.ndarray) -> FingerPose:
        """Wrap float arrays already known to be a finite (3,) and (3, 3) (e.g. from forward
        kinematics of a finite joint state) without re-checking them: the per-cycle path."""
        pose = object.__new__(cls)
        object.__setattr__(pose, "position", position)
        object.__setattr__(pose, "rotation", rotation)
        return pose

    @classmethod
    def from_matrix(cls, transform: np.ndarray) -> FingerPose:
        """Build from a (4, 4) homogeneous transform world <- F."""
        m = np.asarray(transform, dtype=float)
        if m.shape != (4, 4):
            raise ShapeError(f"expected a (4, 4) transform, got {m.shape}")
        return cls(m[:3, 3].copy(), m[:3, :3].copy())


def rotation_about_x(r_ref: np.ndarray, r: np.ndarray) -> float:
    """Angle [rad] about x_F of ``R_ref^T R``, the rotation from a reference orientation (eq. 4).

    ``alpha = atan2((R_ref^T R)[2, 1], (R_ref^T R)[1, 1])``: exact for a rotation about x_F, and the
    in-plane part of a rotation with small out-of-plane components. Positive follows the
    right-hand rule about x_F, the same sense as omega_x.
    """
    y = r[:, 1]
    s = float(r_ref[:, 2].dot(y))  # ndarray.dot: the BLAS dot of ``@``, less call overhead
    c = float(r_ref[:, 1].dot(y))
    return math.atan2(s, c)


def distance(a: np.ndarray, b: np.ndarray) -> float:
    """Euclidean distance of two (3,) points [m] (the sliding distance of sec. III-D)."""
    return math.dist(a.tolist(), b.tolist())


@dataclass(frozen=True, slots=True)
class RubStep:
    """What one cycle of rubbing decided.

    Attributes:
        became_effective: Rubbing turned effective in this cycle.
        raised: Number of dP raises applied in this cycle (usually 0 or 1).
        restart: The ineffective-rubbing counter reached its threshold: restart at Press.
        over_limit: A raise would exceed ``p_des_limit``; P_des was not raised.
    """

    became_effective: bool = False
    raised: int = 0
    restart: bool = False
    over_limit: bool = False


class AdaptivePressForce:
    """State of the adaptive force algorithm across the rub trials of one page (sec. III-D)."""

    def __init__(self, config: StageConfig) -> None:
        self.config = config
        self.reset()

    def reset(self) -> None:
        """Start a new page: P_des := 0P_des from the configuration, no trials yet."""
        self.p_des_0 = self.config.p_des_0
        self.p_des = self.p_des_0
        self.p_des_1 = math.nan
        self.p_des_3 = math.nan
        self.trials = 0
        self.effective = False
        self._next_raise = math.inf
        self._turn_since, self._turn_sign = math.nan, 0.0

    def begin_press(self) -> float:
        """Enter Press: P_des := 0P_des. Returns it."""
        self.p_des = self.p_des_0
        return self.p_des

    def begin_rub(self, t: float) -> None:
        """Enter a new rub trial at time t (counts the trial, rearms the interval clock)."""
        self.trials += 1
        self.effective = False
        self._next_raise = t + self.config.ineffective_interval
        self._turn_since, self._turn_sign = math.nan, 0.0

    def rub_step(self, t: float, delta_alpha: float, slide: float, sliding: bool = False) -> RubStep:
        """One cycle of rubbing: judge effectiveness, raise P_des, check the counter.

        Args:
            t: Time [s].
            delta_alpha: Finger rotation about x_F since the trial started [rad].
            slide: Sliding distance of the pad centre since the trial started [m].
            sliding: The pad is seen sliding over the page (the stage machine's slip veto):
                rubbing cannot turn effective in this cycle, and a "turning" hold restarts.
        """
        cfg = self.config
        became = False
        if sliding:
            self._turn_since, self._turn_sign = math.nan, 0.0
        elif not self.effective and self._judge(t, delta_alpha):
            self.effective = became = True
        if self.effective:
            return RubStep(became_effective=became)
        raised = 0
        while t >= self._next_raise:
            dp = min(cfg.dp, cfg.dp_fraction * self.p_des)  # a light book: smaller steps
            if self.p_des + dp > cfg.p_des_limit:
                return RubStep(raised=raised, over_limit=True)
            self.p_des += dp
            self._next_raise += cfg.ineffective_interval
            raised += 1
        return RubStep(raised=raised, restart=slide >= cfg.slide_threshold)

    def _judge(self, t: float, delta_alpha: float) -> bool:
        """Is the rubbing effective now (``StageConfig.effective_rubbing``)?

        "paper": |delta_alpha| > delta_alpha_c. "turning": |delta_alpha| > effective_alpha in one
        sense, held for effective_hold without a break (a change of sense restarts the hold).
        """
        cfg = self.config
        if cfg.effective_rubbing == "paper":
            return abs(delta_alpha) > cfg.delta_alpha_c
        if abs(delta_alpha) <= cfg.effective_alpha:
            self._turn_since, self._turn_sign = math.nan, 0.0
            return False
        sign = math.copysign(1.0, delta_alpha)
        if sign != self._turn_sign:
            self._turn_since, self._turn_sign = t, sign
        return t - self._turn_since >= cfg.effective_hold

    def revoke_effective(self) -> bool:
        """The trial's "effective" rubbing was the pad sliding (StageConfig.slip_revoke): undo
        the declaration and raise P_des by one interval's dP, as the ineffective-rubbing
        counter would have. Returns False, changing nothing, when the raise would pass
        p_des_limit."""
        cfg = self.config
        dp = min(cfg.dp, cfg.dp_fraction * self.p_des)
        if self.p_des + dp > cfg.p_des_limit:
            return False
        self.p_des += dp
        self.effective = False
        return True

    def restart(self) -> float:
        """Abandon the trial: 0P_des := latest P_des (sec. III-D). Returns the new 0P_des."""
        self.p_des_0 = self.p_des
        return self.p_des_0

    def finish_rub(self) -> float:
        """Rub ended (mu = 0): 1P_des := P_des, 3P_des := k 1P_des. Returns 3P_des."""
        self.p_des_1 = self.p_des
        self.p_des_3 = self.config.k_up * self.p_des_1
        return self.p_des_3
