"""Test doubles for qpflip's hardware: a loopback fake UR controller (``fake_ur``)."""

from qpflip.testing.fake_ur import LOOPBACK, FakeUR, FakeURConfig, FakeURError, PortsInUseError

__all__ = ["LOOPBACK", "FakeUR", "FakeURConfig", "FakeURError", "PortsInUseError"]
