"""RTDE wire format as a UR controller speaks it (protocol version 2), for the fake controller.

Every message is ``>HB`` (size including the 3-byte header, type) followed by a payload:

- ``V`` request protocol version: client sends uint16 version; controller answers uint8 accepted.
- ``v`` get URControl version: controller answers 4 x uint32 (major, minor, bugfix, build).
- ``O`` set up outputs: client sends float64 frequency + comma-separated names; controller answers
  uint8 recipe id + comma-separated types (``NOT_FOUND`` for unknown names).
- ``I`` set up inputs: client sends comma-separated names; controller answers uint8 recipe id +
  types (``NOT_FOUND``, or ``IN_USE`` when another client owns the register); id 0 = refused.
- ``S`` start / ``P`` pause: controller answers uint8 success.
- ``U`` data package: uint8 recipe id + the recipe's values, big-endian, in recipe order.
"""

from __future__ import annotations

import re
import struct
from dataclasses import dataclass, field

HEADER = struct.Struct(">HB")

REQUEST_PROTOCOL_VERSION = ord("V")
GET_URCONTROL_VERSION = ord("v")
TEXT_MESSAGE = ord("M")
DATA_PACKAGE = ord("U")
SETUP_OUTPUTS = ord("O")
SETUP_INPUTS = ord("I")
START = ord("S")
PAUSE = ord("P")

#: struct format (without byte order) of each RTDE type.
TYPE_FORMATS: dict[str, str] = {
    "BOOL": "?",
    "UINT8": "B",
    "INT32": "i",
    "UINT32": "I",
    "UINT64": "Q",
    "DOUBLE": "d",
    "VECTOR3D": "3d",
    "VECTOR6D": "6d",
    "VECTOR6INT32": "6i",
    "VECTOR6UINT32": "6I",
}

_V6 = "VECTOR6D"
# Controller -> client variables (UR "Real-Time Data Exchange (RTDE) Guide"), registers excluded.
_OUTPUTS: dict[str, str] = {
    "timestamp": "DOUBLE",
    "target_q": _V6,
    "target_qd": _V6,
    "target_qdd": _V6,
    "target_current": _V6,
    "target_moment": _V6,
    "actual_q": _V6,
    "actual_qd": _V6,
    "actual_qdd": _V6,
    "actual_current": _V6,
    "actual_current_window": _V6,
    "actual_moment": _V6,
    "joint_control_output": _V6,
    "actual_current_as_torque": _V6,
    "actual_TCP_pose": _V6,
    "actual_TCP_speed": _V6,
    "actual_TCP_force": _V6,
    "target_TCP_pose": _V6,
    "target_TCP_speed": _V6,
    "actual_digital_input_bits": "UINT64",
    "joint_temperatures": _V6,
    "actual_execution_time": "DOUBLE",
    "robot_mode": "INT32",
    "joint_mode": "VECTOR6INT32",
    "safety_mode": "INT32",
    "safety_status": "INT32",
    "actual_tool_accelerometer": "VECTOR3D",
    "speed_scaling": "DOUBLE",
    "target_speed_fraction": "DOUBLE",
    "actual_momentum": "DOUBLE",
    "actual_main_voltage": "DOUBLE",
    "actual_robot_voltage": "DOUBLE",
    "actual_robot_current": "DOUBLE",
    "actual_joint_voltage": _V6,
    "actual_digital_output_bits": "UINT64",
    "runtime_state": "UINT32",
    "elbow_position": "VECTOR3D",
    "elbow_velocity": "VECTOR3D",
    "robot_status_bits": "UINT32",
    "safety_status_bits": "UINT32",
    "analog_io_types": "UINT32",
    "standard_analog_input0": "DOUBLE",
    "standard_analog_input1": "DOUBLE",
    "standard_analog_output0": "DOUBLE",
    "standard_analog_output1": "DOUBLE",
    "io_current": "DOUBLE",
    "euromap67_input_bits": "UINT32",
    "euromap67_output_bits": "UINT32",
    "euromap67_24V_voltage": "DOUBLE",
    "euromap67_24V_current": "DOUBLE",
    "tool_mode": "UINT32",
    "tool_analog_input_types": "UINT32",
    "tool_analog_input0": "DOUBLE",
    "tool_analog_input1": "DOUBLE",
    "tool_output_voltage": "INT32",
    "tool_output_current": "DOUBLE",
    "tool_temperature": "DOUBLE",
    "tcp_force_scalar": "DOUBLE",
    "output_bit_registers0_to_31": "UINT32",
    "output_bit_registers32_to_63": "UINT32",
    "input_bit_registers0_to_31": "UINT32",
    "input_bit_registers32_to_63": "UINT32",
    "tool_output_mode": "UINT8",
    "tool_digital_output0_mode": "UINT8",
    "tool_digital_output1_mode": "UINT8",
    "payload": "DOUBLE",
    "payload_cog": "VECTOR3D",
    "payload_inertia": _V6,
    "script_control_line": "UINT32",
    "ft_raw_wrench": _V6,
    "joint_position_deviation_ratio": "DOUBLE",
    "collision_detection_ratio": "DOUBLE",
    "time_scale_source": "UINT32",
}

# Client -> controller variables, registers excluded.
_INPUTS: dict[str, str] = {
    "speed_slider_mask": "UINT32",
    "speed_slider_fraction": "DOUBLE",
    "standard_digital_output_mask": "UINT8",
    "standard_digital_output": "UINT8",
    "configurable_digital_output_mask": "UINT8",
    "configurable_digital_output": "UINT8",
    "tool_digital_output_mask": "UINT8",
    "tool_digital_output": "UINT8",
    "standard_analog_output_mask": "UINT8",
    "standard_analog_output_type": "UINT8",
    "standard_analog_output_0": "DOUBLE",
    "standard_analog_output_1": "DOUBLE",
    "input_bit_registers0_to_31": "UINT32",
    "input_bit_registers32_to_63": "UINT32",
    "external_force_torque": _V6,
}

# (name, minimum (major, minor) per major) for variables newer than the first 3.x / 5.x releases.
_MIN_VERSION: dict[str, dict[int, tuple[int, int]]] = {
    "ft_raw_wrench": {5: (5, 9)},
    "payload": {3: (3, 11), 5: (5, 5)},
    "payload_cog": {3: (3, 11), 5: (5, 5)},
    "payload_inertia": {3: (3, 15), 5: (5, 11)},
    "joint_position_deviation_ratio": {5: (5, 8)},
    "collision_detection_ratio": {5: (5, 8)},
    "time_scale_source": {5: (5, 8)},
}

_REGISTER = re.compile(r"^(input|output)_(int|double|bit)_register_(\d+)$")


def _register_type(name: str) -> tuple[str, str] | None:
    """(direction, type) of a register variable such as ``input_int_register_3``, else None."""
    m = _REGISTER.match(name)
    if m is None:
        return None
    direction, kind, index = m.group(1), m.group(2), int(m.group(3))
    if kind == "bit":
        return (direction, "BOOL") if 64 <= index <= 127 else None
    if index > 47:
        return None
    return direction, ("INT32" if kind == "int" else "DOUBLE")


def _available(name: str, version: tuple[int, int]) -> bool:
    need = _MIN_VERSION.get(name)
    if need is None:
        return True
    minimum = need.get(version[0])
    return minimum is not None and version >= minimum


def output_type(name: str, version: tuple[int, int]) -> str:
    """RTDE type the controller streams for ``name`` (any register is readable), or NOT_FOUND."""
    reg = _register_type(name)
    if reg is not None:
        return reg[1]
    if name in _OUTPUTS and _available(name, version):
        return _OUTPUTS[name]
    if name in _INPUTS:  # the controller also reports the input variables' current values
        return _INPUTS[name]
    return "NOT_FOUND"


def input_type(name: str) -> str:
    """RTDE type the controller accepts for input ``name``, or NOT_FOUND."""
    reg = _register_type(name)
    if reg is not None:
        return reg[1] if reg[0] == "input" else "NOT_FOUND"
    return _INPUTS.get(name, "NOT_FOUND")


def default_value(rtde_type: str) -> object:
    """Zero value of an RTDE type (tuple for vectors)."""
    fmt = TYPE_FORMATS[rtde_type]
    zero: object = False if fmt == "?" else (0.0 if fmt[-1] == "d" else 0)
    return tuple([zero] * int(fmt[:-1])) if len(fmt) > 1 else zero


@dataclass(frozen=True)
class Recipe:
    """An RTDE recipe: the ordered variables of a data package."""

    recipe_id: int
    names: tuple[str, ...]
    types: tuple[str, ...]
    layout: struct.Struct = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        fmt = ">B" + "".join(TYPE_FORMATS[t] for t in self.types)
        object.__setattr__(self, "layout", struct.Struct(fmt))

    def pack(self, values: list[object]) -> bytes:
        """Data package payload (recipe id first) for ``values`` in recipe order."""
        flat: list[object] = [self.recipe_id]
        for v in values:
            flat.extend(v if isinstance(v, (tuple, list)) else (v,))
        return self.layout.pack(*flat)

    def unpack(self, payload: bytes) -> dict[str, object]:
        """name -> value of a data package payload (recipe id byte included)."""
        flat = self.layout.unpack(payload)[1:]
        out: dict[str, object] = {}
        i = 0
        for name, t in zip(self.names, self.types):
            n = len(default_value(t)) if len(TYPE_FORMATS[t]) > 1 else 1  # type: ignore[arg-type]
            out[name] = flat[i] if n == 1 else tuple(flat[i : i + n])
            i += n
        return out


def split_names(text: bytes) -> list[str]:
    """Variable names of a setup payload (ur_rtde sends a trailing comma)."""
    return [n.strip() for n in text.decode("ascii", "replace").split(",") if n.strip()]


def frame(msg_type: int, payload: bytes = b"") -> bytes:
    """One RTDE message."""
    return HEADER.pack(HEADER.size + len(payload), msg_type) + payload


class FrameReader:
    """Splits a byte stream into (type, payload) messages."""

    def __init__(self) -> None:
        self._buf = bytearray()

    def feed(self, data: bytes) -> list[tuple[int, bytes]]:
        """Append ``data``; return the complete messages now available."""
        self._buf += data
        out: list[tuple[int, bytes]] = []
        while len(self._buf) >= HEADER.size:
            size, msg_type = HEADER.unpack_from(self._buf)
            if size < HEADER.size:
                raise ValueError(f"RTDE message with impossible size {size}")
            if len(self._buf) < size:
                break
            out.append((msg_type, bytes(self._buf[HEADER.size : size])))
            del self._buf[:size]
        return out
