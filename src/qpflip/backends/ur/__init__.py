"""The UR5 over ur_rtde: the backend, its configuration from the robot file, the controller probe
and the status codes (docs/hardware.md). Needs the ``hardware`` extra (``ur-rtde``) at run time.
"""

from qpflip.backends.ur.backend import URBackend
from qpflip.backends.ur.config import URConfig
from qpflip.backends.ur.from_robot import ur_config_from_robot

__all__ = ["URBackend", "URConfig", "ur_config_from_robot"]
