"""The XELA uSkin server over websocket: the client, its configuration and clock mapping, and the
message protocol (docs/hardware.md, "XELA uSkin server"). Needs ``websocket-client`` at run time.
"""

from qpflip.backends.xela.client import XelaClient
from qpflip.backends.xela.config import DEFAULT_URL, OffsetClock, XelaConfig

__all__ = ["DEFAULT_URL", "OffsetClock", "XelaClient", "XelaConfig"]
