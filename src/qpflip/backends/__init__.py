"""Backends: one interface (:class:`Backend`) for the simulator and the real rig (docs/design.md sec. 3).

This package exports only the protocol types; the implementations are imported from their
modules so that using one never loads the others: ``qpflip.backends.sim.SimBackend``,
``qpflip.backends.ur.URBackend`` (ur_rtde), ``qpflip.backends.xela.XelaClient`` (websocket).
"""

from qpflip.backends.base import Backend, Observation
from qpflip.tactile_frame import N_TAXELS, REST_COUNT, TactileFrame

__all__ = ["N_TAXELS", "REST_COUNT", "Backend", "Observation", "TactileFrame"]
