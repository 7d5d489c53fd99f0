"""The finger pad: geometry of the 4x4 taxel array and its planar pose (docs/design.md sec. 2).

Frames. World W: spine along x_W at y_W = 0, page along +y_W, z_W up. Finger frame F at the
pad centre: z_F out of the pad into the object, y_F the rubbing direction, x_F along the spine.
The page model is planar in (y_W, z_W); the pad's in-plane pose is (y, z, theta):

- (y, z): world position of the pad centre on the undeformed rubber surface [m];
- theta: rotation about x_F (= +x_W) from the rest pose, in the sense of omega_x
  (``qpflip.servo.tasks``): at theta = 0, z_F = -z_W (pressing down) and y_F = -y_W (rubbing toward
  the spine), so x_F = y_F x z_F = +x_W. In world (y, z) components,
  z_F = (sin theta, -cos theta), y_F = (-cos theta, -sin theta).
  A positive theta lifts the pad's left columns (at -y_F) off the object.

A page surface whose tangent (pointing to the free edge) makes the angle psi with +y_W is met
perpendicularly by the pad when theta = psi; ``relative tilt = theta - psi``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from qpflip.errors import ConfigError, NonFiniteInputError, ShapeError


@dataclass(frozen=True, slots=True)
class PadGeometry:
    """The XELA uSkin 4x4 pad with its rubber layer, as a Winkler foundation.

    Attributes:
        pitch: Taxel pitch [m] (uSkin XR1944: 4.7 mm).
        n: Taxels per side (4).
        stiffness: Normal stiffness of the whole rubber layer, F / uniform compression [N/m].
            Soft silicone skin (E ~ 0.1 MPa, 3 mm thick, over 18.8 mm x 18.8 mm) gives ~ 1-3 kN/m.
        thickness: Rubber thickness [m] (documentation only; the model uses ``stiffness``).
        shear_stiffness: Tangential stiffness of the layer before it slides [N/m]
            (G A / h with G = E / 3 for rubber: about stiffness / 3).
    """

    pitch: float = 0.0047
    n: int = 4
    stiffness: float = 2000.0
    thickness: float = 0.003
    shear_stiffness: float = 670.0

    def __post_init__(self) -> None:
        if not (
            self.pitch > 0
            and self.stiffness > 0
            and self.thickness > 0
            and self.n >= 2
            and self.shear_stiffness > 0
        ):
            raise ConfigError(f"pad geometry needs pitch, stiffness, thickness > 0, n >= 2: {self}")

    @property
    def side(self) -> float:
        """Pad side a = n * pitch [m] (both directions: the pad is square)."""
        return self.n * self.pitch

    @property
    def kb(self) -> float:
        """Winkler stiffness per unit length along y_F, stiffness / a [N/m^2]."""
        return self.stiffness / self.side

    @property
    def rotational_stiffness(self) -> float:
        """Moment per radian of relative tilt in full contact, stiffness * a^2 / 12 [N m/rad]."""
        return self.stiffness * self.side**2 / 12.0

    def column_edges(self) -> np.ndarray:
        """(n + 1,) column boundaries along y_F [m]; column 0 (left) is at -y_F."""
        return (np.arange(self.n + 1) - 0.5 * self.n) * self.pitch


@dataclass(frozen=True, slots=True)
class PadPose:
    """In-plane pose of the pad centre: world (y, z) [m] and rotation theta about x_F [rad]."""

    y: float
    z: float
    theta: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.y) and math.isfinite(self.z) and math.isfinite(self.theta)):
            raise NonFiniteInputError(f"pad pose must be finite, got {self}")

    @classmethod
    def trusted(cls, y: float, z: float, theta: float) -> PadPose:
        """A pose from three floats the caller has already checked finite, without checking them
        again (the simulated rig's per-cycle pose; the frozen dataclass's own constructor costs
        about twice as much). Anything else goes through the checked constructor."""
        pose = _new_object(cls)
        _set_y(pose, y)
        _set_z(pose, z)
        _set_theta(pose, theta)
        return pose

    @property
    def z_axis(self) -> tuple[float, float]:
        """z_F in world (y, z): (sin theta, -cos theta)."""
        return math.sin(self.theta), -math.cos(self.theta)

    @property
    def y_axis(self) -> tuple[float, float]:
        """y_F in world (y, z): (-cos theta, -sin theta)."""
        return -math.cos(self.theta), -math.sin(self.theta)

    @classmethod
    def from_frame(cls, position: np.ndarray, rotation: np.ndarray) -> PadPose:
        """From the 3-D world pose of F (position (3,), rotation (3, 3), columns = F axes).

        Only the cross-section part is kept: theta = atan2(R[1, 2], -R[2, 2]).
        """
        p = np.asarray(position, dtype=float)
        r = np.asarray(rotation, dtype=float)
        if p.shape != (3,) or r.shape != (3, 3):
            raise ShapeError(f"need position (3,) and rotation (3, 3), got {p.shape}, {r.shape}")
        return cls(float(p[1]), float(p[2]), math.atan2(float(r[1, 2]), float(-r[2, 2])))


_new_object = object.__new__
_set_y, _set_z, _set_theta = (getattr(PadPose, name).__set__ for name in ("y", "z", "theta"))
