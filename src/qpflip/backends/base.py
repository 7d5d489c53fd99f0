"""The backend protocol: what the controller may read from and send to a rig (docs/design.md sec. 3).

The controller only ever sees an :class:`Observation`: joint state, a tactile frame and a
camera image, each with its own timestamp, exactly what a real UR5 + XELA + camera provide.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from qpflip.tactile_frame import TactileFrame


@dataclass(frozen=True, slots=True)
class Observation:
    """Everything a backend reports in one control cycle.

    Attributes:
        t: Time of the joint-state sample [s].
        q: (6,) joint positions [rad].
        qd: (6,) joint velocities [rad/s].
        tactile: Latest tactile frame (its own timestamp inside), or None if none yet.
        image: Latest camera frame (H, W, 3) BGR uint8, or None if none yet.
        image_t: Timestamp of ``image`` [s], or None.
    """

    t: float
    q: np.ndarray
    qd: np.ndarray
    tactile: TactileFrame | None = None
    image: np.ndarray | None = None
    image_t: float | None = None


@runtime_checkable
class Backend(Protocol):
    """A rig the controller can drive: the simulator or the real UR5."""

    @property
    def period(self) -> float:
        """Control period [s] (8 ms on CB3, 2 ms on e-Series)."""
        ...

    def read(self) -> Observation:
        """Return the latest observation (blocks until the start of the next cycle)."""
        ...

    def command(self, qd: np.ndarray) -> None:
        """Send a (6,) joint velocity command [rad/s] for the current cycle."""
        ...

    def stop(self) -> None:
        """Decelerate to rest within the acceleration limits."""
        ...

    def close(self) -> None:
        """Release the rig (idempotent); always stops first."""
        ...

    def __enter__(self) -> Backend: ...

    def __exit__(self, *exc: object) -> None: ...
