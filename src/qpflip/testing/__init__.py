"""Test doubles for qpflip's hardware, on loopback only: a fake UR controller (``fake_ur``), a fake
XELA server (``fake_xela``), and the planar page loop that drives the page model without the arm
(``page_loop``).
"""

from qpflip.testing.fake_ur import LOOPBACK, FakeUR, FakeURConfig, FakeURError, PortsInUseError

__all__ = ["LOOPBACK", "FakeUR", "FakeURConfig", "FakeURError", "PortsInUseError"]
