"""Robot + finger descriptions (``robots/*.toml``) as validated, frozen dataclasses.

Every value is checked when the file is read, so that a bad file fails at start-up with a
:class:`~qpflip.errors.ConfigError` naming the section and key, never mid-motion. The file is
strict (:data:`ROBOT_FILE_SCHEMA`): an unknown section or key is an error with a "did you mean"
suggestion, a missing required section or key is an error, and every value is type-checked
(numbers, integers, strings, arrays of a fixed length) before any is used.

Which file: :func:`resolve_robot_file` -- the path given (``qpflip ... --config PATH``), else the
packaged ``robots/ur5.toml``; nothing is picked up from the working folder unless named.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from qpflip.errors import ConfigError
from qpflip.tables import check_value, did_you_mean

NQ = 6
"""Number of arm joints (UR5)."""

ROBOTS_DIR = Path(__file__).resolve().parent / "robots"
"""Bundled robot files (also reachable as ``robots/`` at the repository root)."""
DEFAULT_ROBOT_FILE = "ur5.toml"

_Vec3 = tuple[float, float, float]
_Vec6 = tuple[float, float, float, float, float, float]
ROBOT_FILE_SCHEMA: dict[str, dict[str, Any]] = {
    "robot": {"name": str, "urdf": str, "tool_frame": str},
    "finger": {"frame": str, "stick_length": float, "pad_offset": _Vec3, "rpy": _Vec3},
    "pad": {"rows": int, "cols": int, "pitch": float},
    "limits": {
        "q_min": _Vec6,
        "q_max": _Vec6,
        "position_margin": float,
        "velocity_max": _Vec6,
        "acceleration_max": _Vec6,
    },
    "control": {"period": float},
    "posture": {"q_nominal": _Vec6},
    "servo": {
        "solver": str,
        "task_weights": _Vec6,
        "damping": float,
        "posture_weight": float,
        "posture_gain": float,
    },
}
"""Section -> key -> type of every value a robot file may hold (docs/hardware.md, "Robot file")."""
REQUIRED_KEYS: dict[str, tuple[str, ...]] = {
    "robot": ("name", "urdf", "tool_frame"),
    "finger": ("stick_length",),
    "limits": ("q_min", "q_max", "position_margin", "velocity_max", "acceleration_max"),
    "control": ("period",),
    "posture": ("q_nominal",),
    "servo": ("solver",),
}
"""The required sections and their required keys; ``[pad]`` is optional (default: the XELA uSkin
4x4 at 4.7 mm), and so are the keys not listed (defaults of :class:`FingerConfig`, :class:`ServoConfig`)."""
FREE_SECTIONS = ("constraints",)
"""Top-level arrays of tables with their own parser (``[[constraints]]``: Cartesian constraints)."""


@dataclass(frozen=True)
class FingerConfig:
    """The finger: a stick on the tool flange with the tactile pad at its tip (docs/design.md sec. 2)."""

    frame: str = "finger"
    stick_length: float = 0.15
    pad_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class PadConfig:
    """Tactile pad geometry: a rows x cols grid of taxels at a fixed pitch [m]."""

    rows: int = 4
    cols: int = 4
    pitch: float = 0.0047


@dataclass(frozen=True)
class LimitsConfig:
    """Joint working range [rad], margin [rad], velocity [rad/s] and acceleration [rad/s^2] caps."""

    q_min: np.ndarray
    q_max: np.ndarray
    position_margin: float
    velocity_max: np.ndarray
    acceleration_max: np.ndarray


@dataclass(frozen=True)
class ServoConfig:
    """Weights of the QP of docs/design.md sec. 4 and the solver name."""

    solver: str = "daqp"
    task_weights: np.ndarray = field(default_factory=lambda: np.array([100.0] * 3 + [1.0] * 3))
    damping: float = 1e-4
    posture_weight: float = 1e-5
    posture_gain: float = 1.0


CONSTRAINT_KINDS = ("halfspace", "tilt_cone")
"""Kinds of ``[[constraints]]`` tables (docs/servo.md, "Cartesian constraints")."""

PAD_CORNERS = "pad_corners"
"""Pseudo-frame of ``[[constraints]]``: expands to the pad's four corners (points in the finger frame)."""


@dataclass(frozen=True)
class ConstraintConfig:
    """One Cartesian constraint of the servo's QP, from a ``[[constraints]]`` table.

    ``halfspace``: the point ``point`` of frame ``frame`` (world position ``p(q)``) stays in
    ``normal . p(q) >= offset + margin`` (the plane itself is ``normal . p = offset``).
    ``tilt_cone``: the finger axis z_F stays within ``offset`` rad (less ``margin``) of the
    direction ``normal``. Both are enforced with a braking bound of deceleration ``deceleration``
    and approach speed ``speed`` along the normal (docs/servo.md).

    Attributes:
        kind: ``"halfspace"`` or ``"tilt_cone"``.
        name: Name in diagnostics (``binding``, conflict reports).
        frame: A frame of the robot model (``"finger"``, ``"tool0"``, ``"wrist_1_joint"``, ...).
        point: Offset of the constrained point in ``frame`` [m].
        normal: Unit normal of the plane (pointing to the allowed side), or the cone's axis.
        offset: Plane offset [m] along ``normal`` (world frame), or the cone's half-angle [rad].
        margin: Kept clear of the plane [m] (or of the cone's edge [rad]).
        deceleration: Braking deceleration along the normal [m/s^2] (cone: of cos, [1/s^2]).
        speed: Largest approach speed toward the plane [m/s] (cone: of cos, [1/s]); ``inf`` (the
            default): none beyond what the braking bound allows.
    """

    kind: str
    name: str
    frame: str
    point: tuple[float, float, float]
    normal: tuple[float, float, float]
    offset: float
    margin: float
    deceleration: float
    speed: float


@dataclass(frozen=True)
class RobotConfig:
    """A complete, validated robot description."""

    name: str
    urdf: str
    tool_frame: str
    finger: FingerConfig
    pad: PadConfig
    limits: LimitsConfig
    period: float
    q_nominal: np.ndarray
    servo: ServoConfig
    source: Path | None = None
    constraints: tuple[ConstraintConfig, ...] = ()

    def with_period(self, period: float) -> RobotConfig:
        """A copy with another control period (e.g. 0.002 s for an e-Series controller)."""
        _check_positive("control.period", period)
        return _replace(self, period=float(period))

    def with_solver(self, solver: str) -> RobotConfig:
        """A copy whose servo uses another QP solver."""
        return _replace(self, servo=_replace(self.servo, solver=solver))

    def with_constraints(
        self, constraints: tuple[ConstraintConfig, ...] | list[ConstraintConfig]
    ) -> RobotConfig:
        """A copy with another set of Cartesian constraints (``()``: joint limits only)."""
        return _replace(self, constraints=tuple(constraints))


def _replace(obj: Any, **changes: Any) -> Any:
    from dataclasses import replace

    return replace(obj, **changes)


def _check_positive(key: str, value: float) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ConfigError(f"{key} must be a positive finite number, got {value!r}")


def check_robot_document(doc: dict[str, Any]) -> None:
    """Check a parsed robot file against :data:`ROBOT_FILE_SCHEMA`: section and key names (with a
    "did you mean" suggestion), required sections and keys, and the type of every value.

    Raises:
        ConfigError: The first problem; the message starts with the section (and key).
    """
    known = [*ROBOT_FILE_SCHEMA, *FREE_SECTIONS]
    for name, value in doc.items():
        if name in FREE_SECTIONS:
            continue
        if name not in ROBOT_FILE_SCHEMA:
            hint = did_you_mean(name, known) or f" (sections: {', '.join(f'[{k}]' for k in known)})"
            what = "section" if isinstance(value, dict) else "top-level key"
            shown = f"[{name}]" if isinstance(value, dict) else repr(name)
            raise ConfigError(f"unknown {what} {shown}{hint}")
        if not isinstance(value, dict):
            raise ConfigError(
                f"[{name}] must be a table (a [{name}] section), got {type(value).__name__} {value!r}"
            )
        schema = ROBOT_FILE_SCHEMA[name]
        for key, item in value.items():
            if key not in schema:
                hint = did_you_mean(key, schema) or f" (keys of [{name}]: {', '.join(schema)})"
                raise ConfigError(f"[{name}] unknown key {key!r}{hint}")
            check_value(item, schema[key], f"[{name}] {key}")
    for name, keys in REQUIRED_KEYS.items():
        if name not in doc:
            raise ConfigError(
                f"[{name}] section is missing (required: {', '.join(f'[{k}]' for k in REQUIRED_KEYS)})"
            )
        missing = [k for k in keys if k not in doc[name]]
        if missing:
            raise ConfigError(f"[{name}] is missing {', '.join(repr(k) for k in missing)}")


def _vector(table: dict[str, Any], key: str, section: str, n: int = NQ) -> np.ndarray:
    if key not in table:
        raise ConfigError(f"[{section}] is missing '{key}' (a list of {n} numbers)")
    items = table[key] if isinstance(table[key], list) else []
    bad = [v for v in items if isinstance(v, bool) or not isinstance(v, (int, float))]
    if bad:
        raise ConfigError(f"[{section}] {key} must hold numbers only, got {type(bad[0]).__name__} {bad[0]!r}")
    try:
        v = np.asarray(table[key], dtype=float)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"[{section}] {key} must be a list of {n} numbers: {exc}") from None
    if v.shape != (n,):
        raise ConfigError(f"[{section}] {key} must hold {n} numbers, got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ConfigError(f"[{section}] {key} must be finite, got {v.tolist()}")
    v.setflags(write=False)
    return v


def _number(table: dict[str, Any], key: str, section: str, default: float | None = None) -> float:
    if key not in table:
        if default is None:
            raise ConfigError(f"[{section}] is missing '{key}'")
        return default
    value = table[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"[{section}] {key} must be a finite number, got {value!r}")
    return float(value)


def _section(doc: dict[str, Any], name: str) -> dict[str, Any]:
    table = doc.get(name)
    if not isinstance(table, dict):
        raise ConfigError(f"the robot file has no [{name}] section")
    return table


def _limits(doc: dict[str, Any]) -> LimitsConfig:
    t = _section(doc, "limits")
    q_min, q_max = _vector(t, "q_min", "limits"), _vector(t, "q_max", "limits")
    margin = _number(t, "position_margin", "limits")
    v_max, a_max = _vector(t, "velocity_max", "limits"), _vector(t, "acceleration_max", "limits")
    bad = np.flatnonzero(q_min >= q_max)
    if bad.size:
        raise ConfigError(f"[limits] q_min must be below q_max; not so for joint(s) {bad.tolist()}")
    if margin < 0:
        raise ConfigError(f"[limits] position_margin must be >= 0, got {margin}")
    narrow = np.flatnonzero(q_max - q_min <= 2 * margin)
    if narrow.size:
        raise ConfigError(
            f"[limits] the range of joint(s) {narrow.tolist()} is not wider than twice the margin "
            f"{margin}: no position would be allowed; lower position_margin or widen the range"
        )
    for key, v in (("velocity_max", v_max), ("acceleration_max", a_max)):
        if np.any(v <= 0):
            raise ConfigError(f"[limits] {key} must be positive for every joint, got {v.tolist()}")
    return LimitsConfig(q_min, q_max, margin, v_max, a_max)


def _vec3(v: np.ndarray) -> tuple[float, float, float]:
    x, y, z = (float(c) for c in v)
    return (x, y, z)


_CONSTRAINT_KEYS = {"kind", "name", "frame", "point", "normal", "offset", "margin", "deceleration", "speed"}
DEFAULT_DECELERATION = {"halfspace": 0.5, "tilt_cone": 2.0}
"""Default braking deceleration along the normal: [m/s^2] for planes, [1/s^2] (of cos) for cones."""


def parse_constraints(
    doc: dict[str, Any], finger: FingerConfig, pad: PadConfig
) -> tuple[ConstraintConfig, ...]:
    """The ``[[constraints]]`` tables of a parsed robot file ``doc``, validated.

    ``frame`` may be a list, and ``"pad_corners"`` expands to the pad's four corners (points in
    the finger frame); one :class:`ConstraintConfig` per point, named ``<name>@<point>``.

    Raises:
        ConfigError: unknown kind or key, zero or non-finite normal, bad offset/margin/deceleration.
    """
    tables = doc.get("constraints", [])
    if not isinstance(tables, list) or not all(isinstance(t, dict) for t in tables):
        raise ConfigError("constraints must be an array of tables: write each one as [[constraints]]")
    out: list[ConstraintConfig] = []
    for k, t in enumerate(tables):
        where = f"constraints #{k + 1}"
        unknown = sorted(set(t) - _CONSTRAINT_KEYS)
        if unknown:
            raise ConfigError(
                f"[[{where}]] has unknown key(s) {unknown}; allowed: {sorted(_CONSTRAINT_KEYS)}"
            )
        kind = t.get("kind")
        if kind not in CONSTRAINT_KINDS:
            raise ConfigError(f"[[{where}]] kind must be one of {list(CONSTRAINT_KINDS)}, got {kind!r}")
        normal = _vector(t, "normal", where, 3)
        norm = float(np.linalg.norm(normal))
        if not norm > 1e-9:
            raise ConfigError(f"[[{where}]] normal must be a non-zero vector, got {normal.tolist()}")
        unit = _vec3(normal / norm)
        offset = _number(t, "offset", where)
        margin = _number(t, "margin", where, 0.0)
        if margin < 0:
            raise ConfigError(f"[[{where}]] margin must be >= 0, got {margin}")
        if kind == "tilt_cone" and not (offset - margin > 0.0 and offset < math.pi):
            raise ConfigError(
                f"[[{where}]] a tilt_cone's offset is its half-angle [rad]: need 0 < offset - margin "
                f"and offset < pi, got offset {offset}, margin {margin}"
            )
        decel = _number(t, "deceleration", where, DEFAULT_DECELERATION[kind])
        speed = _number(t, "speed", where, math.inf) if "speed" in t else math.inf
        _check_positive(f"[[{where}]] deceleration", decel)
        if "speed" in t:
            _check_positive(f"[[{where}]] speed", speed)
        frames = t.get("frame", finger.frame)
        frames = [frames] if isinstance(frames, str) else frames
        if not isinstance(frames, list) or not frames or not all(isinstance(f, str) and f for f in frames):
            raise ConfigError(f"[[{where}]] frame must be a frame name or a non-empty list of names")
        if kind == "tilt_cone" and frames != [finger.frame]:
            raise ConfigError(
                f"[[{where}]] a tilt_cone acts on the finger axis: frame must be {finger.frame!r}"
            )
        point = _vec3(_vector(t, "point", where, 3)) if "point" in t else (0.0, 0.0, 0.0)
        half = 0.5 * pad.pitch * max(pad.rows, pad.cols)
        for frame in frames:
            if frame == PAD_CORNERS:
                corners = [(sx * half, sy * half, 0.0) for sx in (1.0, -1.0) for sy in (1.0, -1.0)]
                targets = [(finger.frame, c, f"pad_corner_{i}") for i, c in enumerate(corners)]
            else:
                targets = [(frame, point, frame)]
            targets_typed: list[tuple[str, tuple[float, float, float], str]] = targets
            for fr, pt, label in targets_typed:
                name = str(t.get("name", kind))
                out.append(
                    ConstraintConfig(kind, f"{name}@{label}", fr, pt, unit, offset, margin, decel, speed)
                )
    names = [c.name for c in out]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ConfigError(f"[[constraints]] names must be unique per point; repeated: {dup} (set 'name')")
    return tuple(out)


def parse_robot_config(doc: dict[str, Any], source: Path | None = None) -> RobotConfig:
    """Validate a parsed TOML document into a :class:`RobotConfig`.

    Raises:
        ConfigError: naming the section and key of the first bad value (an unknown section or
            key, a missing required one, a value of the wrong type or out of range).
    """
    check_robot_document(doc)
    robot = _section(doc, "robot")
    for key in ("name", "urdf", "tool_frame"):
        if not isinstance(robot.get(key), str) or not robot[key]:
            raise ConfigError(f"[robot] {key} must be a non-empty string")
    f = doc.get("finger", {})
    finger = FingerConfig(
        frame=str(f.get("frame", "finger")),
        stick_length=_number(f, "stick_length", "finger", 0.15),
        pad_offset=tuple(_vector(f, "pad_offset", "finger", 3)) if "pad_offset" in f else (0.0,) * 3,
        rpy=tuple(_vector(f, "rpy", "finger", 3)) if "rpy" in f else (0.0,) * 3,
    )
    if finger.stick_length < 0:
        raise ConfigError(f"[finger] stick_length must be >= 0, got {finger.stick_length}")
    p = doc.get("pad", {})
    pad = PadConfig(p.get("rows", 4), p.get("cols", 4), _number(p, "pitch", "pad", 0.0047))
    if pad.rows <= 0 or pad.cols <= 0 or pad.pitch <= 0:
        raise ConfigError(f"[pad] rows, cols and pitch must be positive, got {pad}")
    control = _section(doc, "control")
    period = _number(control, "period", "control")
    _check_positive("[control] period", period)
    limits = _limits(doc)
    q_nominal = _vector(_section(doc, "posture"), "q_nominal", "posture")
    outside = np.flatnonzero((q_nominal < limits.q_min) | (q_nominal > limits.q_max))
    if outside.size:
        raise ConfigError(f"[posture] q_nominal is outside [q_min, q_max] for joint(s) {outside.tolist()}")
    s = doc.get("servo", {})
    servo = ServoConfig(
        solver=str(s.get("solver", "daqp")),
        task_weights=_vector(s, "task_weights", "servo")
        if "task_weights" in s
        else ServoConfig().task_weights,
        damping=_number(s, "damping", "servo", 1e-4),
        posture_weight=_number(s, "posture_weight", "servo", 1e-5),
        posture_gain=_number(s, "posture_gain", "servo", 1.0),
    )
    if np.any(servo.task_weights < 0) or servo.damping < 0 or servo.posture_weight < 0:
        raise ConfigError("[servo] task_weights, damping and posture_weight must be >= 0")
    if servo.damping + servo.posture_weight <= 0:
        raise ConfigError("[servo] damping + posture_weight must be > 0 so that the QP is strictly convex")
    return RobotConfig(
        name=robot["name"],
        urdf=robot["urdf"],
        tool_frame=robot["tool_frame"],
        finger=finger,
        pad=pad,
        limits=limits,
        period=period,
        q_nominal=q_nominal,
        servo=servo,
        source=source,
        constraints=parse_constraints(doc, finger, pad),
    )


def resolve_robot_file(path: str | Path | None = None) -> Path:
    """The robot file to use: ``path`` when given (relative to the working folder), else the
    packaged ``robots/ur5.toml``. Nothing is taken from the working folder unless named.

    Raises:
        ConfigError: ``path`` is not a file.
    """
    if path is None:
        return ROBOTS_DIR / DEFAULT_ROBOT_FILE
    p = Path(path)
    if not p.is_file():
        packaged = ", ".join(sorted(f.name for f in ROBOTS_DIR.glob("*.toml")))
        raise ConfigError(
            f"robot file {str(path)!r} not found (give a path; the packaged files, used without "
            f"--config, are in {ROBOTS_DIR}: {packaged})"
        )
    return p.resolve()


def load_robot_config(path: str | Path | None = None) -> RobotConfig:
    """Read and validate a robot description: ``path``, else the packaged ``robots/ur5.toml``.

    Raises:
        ConfigError: the file is missing, not TOML, or fails :func:`parse_robot_config`; the
            message starts with ``robot file PATH:`` and then the section and key.
    """
    p = resolve_robot_file(path)
    try:
        doc = tomllib.loads(p.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"robot file {str(p)!r} is not valid TOML: {exc}") from None
    except OSError as exc:
        raise ConfigError(f"cannot read robot file {str(p)!r}: {exc.strerror or exc}") from None
    try:
        return parse_robot_config(doc, source=p)
    except ConfigError as exc:
        raise ConfigError(f"robot file {p}: {exc}") from None
