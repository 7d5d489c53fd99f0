"""``qpflip config``: which robot and stage files a command would use, and ``--dump``, the effective
settings as TOML that loads back to the same values (robot file: ``--config``; stage file:
``--stages``)."""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import fields, is_dataclass
from pathlib import Path
from typing import Any

from qpflip.config import RobotConfig

ERD_PREFIX = "example-robot-data:"
STAGES_MARKER = "# ---- stage settings (a --stages file) ----"
"""The line between the two documents of ``qpflip config --dump`` (``all``)."""


def robot_document(config: RobotConfig) -> dict[str, dict[str, Any]]:
    """The sections of a robot file holding ``config``'s values (a URDF path made absolute, so that
    the dump loads from anywhere)."""
    urdf = config.urdf
    if not urdf.startswith(ERD_PREFIX) and config.source is not None and not Path(urdf).is_absolute():
        urdf = str((Path(config.source).parent / urdf).resolve())
    lim, srv, fin, pad = config.limits, config.servo, config.finger, config.pad
    return {
        "robot": {"name": config.name, "urdf": urdf, "tool_frame": config.tool_frame},
        "finger": {
            "frame": fin.frame,
            "stick_length": fin.stick_length,
            "pad_offset": list(fin.pad_offset),
            "rpy": list(fin.rpy),
        },
        "pad": {"rows": pad.rows, "cols": pad.cols, "pitch": pad.pitch},
        "limits": {
            "q_min": lim.q_min.tolist(),
            "q_max": lim.q_max.tolist(),
            "position_margin": lim.position_margin,
            "velocity_max": lim.velocity_max.tolist(),
            "acceleration_max": lim.acceleration_max.tolist(),
        },
        "control": {"period": config.period},
        "posture": {"q_nominal": config.q_nominal.tolist()},
        "servo": {
            "solver": srv.solver,
            "task_weights": srv.task_weights.tolist(),
            "damping": srv.damping,
            "posture_weight": srv.posture_weight,
            "posture_gain": srv.posture_gain,
        },
    }


def dataclass_document(obj: Any) -> dict[str, Any]:
    """A dataclass's fields as a TOML document (nested dataclasses as tables)."""
    return {
        f.name: dataclass_document(getattr(obj, f.name))
        if is_dataclass(getattr(obj, f.name))
        else getattr(obj, f.name)
        for f in fields(obj)
    }


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(int(v))
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(float(v))  # numpy scalars print as np.float64(...)
    if isinstance(v, str):
        return json.dumps(v)  # a TOML basic string
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    raise TypeError(f"no TOML form for {type(v).__name__} {v!r}")


def to_toml(doc: dict[str, Any], prefix: str = "") -> str:
    """``doc`` as TOML text: its plain keys first, then a ``[table]`` per nested dict."""
    lines = [f"{k} = {_value(v)}" for k, v in doc.items() if not isinstance(v, dict)]
    for k, v in doc.items():
        if isinstance(v, dict):
            lines += ["", f"[{prefix}{k}]", to_toml(v, f"{prefix}{k}.").strip("\n")]
    return "\n".join(lines).strip("\n") + "\n"


def _cmd_config(args: argparse.Namespace) -> int:
    from qpflip.app.stage_file import load_stage_config
    from qpflip.config import load_robot_config
    from qpflip.control.stage_config import StageConfig

    robot = load_robot_config(args.config)
    stages = load_stage_config(args.stages) if args.stages else StageConfig()
    if args.dump is None:
        print(f"robot file: {robot.source}" + ("" if args.config else " (the packaged default)"))
        print(f"stage file: {Path(args.stages).resolve() if args.stages else 'none (StageConfig defaults)'}")
        print("both are valid; `qpflip config --dump` prints their effective values as TOML")
        return 0
    parts = []
    if args.dump in ("robot", "all"):
        parts.append(f"# robot file (a --config file), effective values of {robot.source}\n")
        parts.append(to_toml(robot_document(robot)))
    if args.dump in ("stages", "all"):
        if parts:
            parts.append("\n" + STAGES_MARKER + "\n")
        source = Path(args.stages).resolve() if args.stages else "StageConfig defaults"
        parts.append(f"# stage settings (a --stages file), effective values of {source}\n")
        parts.append(to_toml(dataclass_document(stages)))
    print("".join(parts), end="")
    return 0


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``config``."""
    from qpflip.app.cli_args import add_config_option, add_stages_option

    p = sub.add_parser(
        "config",
        help="show the robot and stage files in use; --dump prints their effective settings as TOML",
        description="Check the robot file (--config, else the packaged robots/ur5.toml) and the stage "
        "file (--stages, else the defaults) and say which they are. --dump robot|stages prints "
        "one of them as TOML that loads back to the same values (save it and pass it as --config "
        "or --stages); --dump (all) prints both, the stage settings after the line "
        f"'{STAGES_MARKER}'.",
    )
    add_config_option(p)
    add_stages_option(p)
    p.add_argument(
        "--dump",
        nargs="?",
        const="all",
        choices=("all", "robot", "stages"),
        default=None,
        help="print the effective settings as TOML (default: all)",
    )
    p.set_defaults(func=_cmd_config)
