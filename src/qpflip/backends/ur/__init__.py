"""The UR5 over ur_rtde: the backend, its configuration from the robot file, the controller probe
and the status codes (docs/hardware.md). Needs the ``hardware`` extra (``ur-rtde``) at run time.

The exports are imported on first use (``qpflip._exports``): ``qpflip.backends.ur.status`` or
``.config`` alone load neither ur_rtde nor numpy through this file.
"""

from typing import TYPE_CHECKING

from qpflip._exports import lazy_exports

if TYPE_CHECKING:
    from qpflip.backends.ur.backend import URBackend
    from qpflip.backends.ur.config import URConfig
    from qpflip.backends.ur.from_robot import ur_config_from_robot

__getattr__, __dir__ = lazy_exports(
    __name__,
    {
        "URBackend": "qpflip.backends.ur.backend",
        "URConfig": "qpflip.backends.ur.config",
        "ur_config_from_robot": "qpflip.backends.ur.from_robot",
    },
)

__all__ = ["URBackend", "URConfig", "ur_config_from_robot"]
