"""Build the UR backend's :class:`~.ur_config.URConfig` from a robot file (``robots/ur5.toml``).

The QP servo keeps its commands inside the robot file's limits; the backend has its own,
last-line limits (a command above ``qd_limit`` is a fault, servoJ targets are clamped to the
joint box). Both must describe the same robot, so the backend's are derived from the file:

=====================  =========================================================================
URConfig field         from the robot file
=====================  =========================================================================
``q_min``, ``q_max``   ``[limits] q_min + position_margin``, ``q_max - position_margin``: the box
                       the servo's commands never leave
``qd_limit``           ``[limits] velocity_max``, per joint: the servo never commands more, so
                       anything above it is a bug upstream and stops the robot
``acceleration``       ``max([limits] acceleration_max)``: speedJ's acceleration applies to the
                       leading axis, so this lets every joint reach each new command within one
                       period (the servo already keeps each joint's change within its own cap)
``stop_deceleration``  ``min([limits] acceleration_max)``: speedStop / servoStop scale every joint
                       to the leading one, so no joint brakes harder than its own cap
=====================  =========================================================================

Caveat on the stop: speedStop brakes all joints to rest in the same time, so a slow joint
close to its limit brakes more gently than the servo's braking bound assumes (it travels
``|v_i| max|v| / (2 stop_deceleration)``). The controller therefore brings the arm to rest
through the QP with zero references before it calls ``stop()`` (only a robot fault skips that;
then ``position_margin`` absorbs it). The 2-3 periods of latency between a command and the
streamed state are compensated in the controller (``ControllerConfig.latency_cycles``: the
servo is given the predicted joint state).

The control period is not part of ``URConfig``: the backend reads it from the controller
version (``URBackend.period``); build the servo with ``robot.with_period(backend.period)``.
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
