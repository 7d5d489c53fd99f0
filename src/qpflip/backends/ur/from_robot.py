"""Build the UR backend's :class:`~qpflip.backends.ur.config.URConfig` from a robot file.

The backend's last-line limits are derived from the same file as the servo's: ``q_min``/``q_max``
= ``[limits] q_min + position_margin`` / ``q_max - position_margin``; ``qd_limit`` =
``velocity_max``; ``acceleration`` = ``max(acceleration_max)``; ``stop_deceleration`` =
``min(acceleration_max)``. Why each, and the caveat on speedStop, are in docs/hardware.md sec. 6.
The control period is not part of ``URConfig``: build the servo with
``robot.with_period(backend.period)``.
"""

from __future__ import annotations

from dataclasses import fields
from typing import Any

import numpy as np

from qpflip.backends.ur.config import URConfig
from qpflip.config import RobotConfig
from qpflip.errors import ConfigError

#: The URConfig fields this module derives from the robot file.
DERIVED_FIELDS = ("q_min", "q_max", "qd_limit", "acceleration", "stop_deceleration")


def ur_config_from_robot(robot: RobotConfig, host: str, **options: Any) -> URConfig:
    """A :class:`URConfig` whose joint box, speed guard and accelerations come from ``robot``.

    Args:
        robot: The validated robot description (``qpflip.config.load_robot_config()``).
        host: Controller IP address.
        **options: Any other ``URConfig`` field (``dry_run``, ``mode``, timeouts, ...). A
            derived field given here overrides the robot file's value (e.g. a lower
            ``qd_limit`` for a first motion; the backend then refuses faster commands).

    Raises:
        ConfigError: an unknown option, or robot limits the UR backend cannot take (a
            ``velocity_max`` above 3.14 rad/s, an ``acceleration_max`` above 40 rad/s^2), with
            the robot file's key named.
    """
    known = {f.name for f in fields(URConfig)} - {"host"}
    unknown = sorted(set(options) - known)
    if unknown:
        raise ConfigError(
            f"ur_config_from_robot: unknown URConfig option(s) {unknown}; known: {sorted(known)}"
        )
    lim = robot.limits
    derived: dict[str, Any] = {
        "q_min": tuple(float(v) for v in lim.q_min + lim.position_margin),
        "q_max": tuple(float(v) for v in lim.q_max - lim.position_margin),
        "qd_limit": tuple(float(v) for v in lim.velocity_max),
        "acceleration": float(np.max(lim.acceleration_max)),
        "stop_deceleration": float(np.min(lim.acceleration_max)),
    }
    source = robot.source or f"robot {robot.name!r}"
    for key, robot_key in (("qd_limit", "velocity_max"), ("acceleration", "acceleration_max")):
        if key in options:
            continue
        value = np.max(derived[key])
        cap = 3.14 if key == "qd_limit" else 40.0
        if value > cap:
            raise ConfigError(
                f"{source}: [limits] {robot_key} reaches {value:g}, above what the UR "
                f"backend accepts ({cap:g}); lower it in the robot file"
            )
    return URConfig(host=host, **{**derived, **options})
