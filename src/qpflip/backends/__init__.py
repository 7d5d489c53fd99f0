"""Backends: one interface (:class:`Backend`) for the simulator and the real rig (docs/design.md sec. 3).

This package exports only the protocol types; the implementations are imported from their
modules so that using one never loads the others: ``qpflip.backends.sim.SimBackend``,
``qpflip.backends.ur.URBackend`` (ur_rtde), ``qpflip.backends.xela.XelaClient`` (websocket).
The exports are imported on first use (``qpflip._exports``): a module of a subpackage, such as
``qpflip.backends.ur.status``, loads no numpy through this file.
"""

from typing import TYPE_CHECKING

from qpflip._exports import lazy_exports

if TYPE_CHECKING:
    from qpflip.backends.base import Backend, Observation
    from qpflip.tactile_frame import N_TAXELS, REST_COUNT, TactileFrame

__getattr__, __dir__ = lazy_exports(
    __name__,
    {
        "Backend": "qpflip.backends.base",
        "Observation": "qpflip.backends.base",
        "N_TAXELS": "qpflip.tactile_frame",
        "REST_COUNT": "qpflip.tactile_frame",
        "TactileFrame": "qpflip.tactile_frame",
    },
)

__all__ = ["N_TAXELS", "REST_COUNT", "Backend", "Observation", "TactileFrame"]
