"""The control logic: tactile features, PIDs, the stage machine with the adaptive press force,
shape control, the safety guard, the episode log and the cycle that wires them (docs/design.md
sec. 3 and 6, docs/control_logic.md).

It reads only what real sensors give (``qpflip.backends.base.Observation``) and imports no backend
implementation and nothing from the simulator.
"""

from qpflip.control.adaptive import AdaptivePressForce, FingerPose
from qpflip.control.controller import Controller, ControllerConfig, EpisodeResult
from qpflip.control.log import EpisodeLog
from qpflip.control.pid import PID, PIDGains
from qpflip.control.safety_guard import SafetyConfig, SafetyGuard, Trip
from qpflip.control.shape import ShapeControlConfig, ShapeController
from qpflip.control.stage_config import EventKind, Stage, StageConfig, StageEvent, StageOutput
from qpflip.control.stages import StageMachine
from qpflip.control.tactile import TactileConfig, TactileFeatures, TactileProcessor, tare

__all__ = [
    "PID",
    "AdaptivePressForce",
    "Controller",
    "ControllerConfig",
    "EpisodeLog",
    "EpisodeResult",
    "EventKind",
    "FingerPose",
    "PIDGains",
    "SafetyConfig",
    "SafetyGuard",
    "ShapeControlConfig",
    "ShapeController",
    "Stage",
    "StageConfig",
    "StageEvent",
    "StageMachine",
    "StageOutput",
    "TactileConfig",
    "TactileFeatures",
    "TactileProcessor",
    "Trip",
    "tare",
]
