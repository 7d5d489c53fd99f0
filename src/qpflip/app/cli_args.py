"""What every ``qpflip`` command shares: the parser class, option types checked at parse time, the
robot/stage/output options, and the exit codes.

Exit codes (:data:`EXIT_CODES`, printed by ``qpflip --help``): 0 the run reached its goal, 1 it did
not (any outcome but Done, or a failed check), 2 a usage or configuration error (nothing run,
nothing written), 130 interrupted (Ctrl-C; what was recorded is kept).
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, NoReturn

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130
EXIT_CODES = """\
exit codes:
  0    success: the run reached its goal (outcome Done, every check passed)
  1    the run did not reach its goal (timeout, fault, trip, a failed check or a FAIL row)
  2    usage or configuration error: bad option, robot or stage file; nothing is run or written
  130  interrupted (Ctrl-C); the files recorded so far are kept"""


class Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line, ``<prog>: error: <message>``, exit 2
    (the usage text is what ``--help`` is for)."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def number(
    *,
    minimum: float | None = None,
    maximum: float | None = None,
    above: float | None = None,
    integer: bool = False,
) -> Callable[[str], Any]:
    """An argparse ``type=``: a finite number (or an integer) in a range, else a clear error.

    Args:
        minimum, maximum: Inclusive bounds. above: An exclusive lower bound.
        integer: Accept integers only.
    """
    parts = []
    if above is not None:
        parts.append(f"> {above:g}")
    if minimum is not None:
        parts.append(f">= {minimum:g}")
    if maximum is not None:
        parts.append(f"<= {maximum:g}")
    what = ("an integer" if integer else "a finite number") + (" " + " and ".join(parts) if parts else "")

    def parse(text: str) -> Any:
        try:
            value: Any = int(text) if integer else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}") from None
        ok = math.isfinite(value)
        ok = ok and (above is None or value > above) and (minimum is None or value >= minimum)
        ok = ok and (maximum is None or value <= maximum)
        if not ok:
            raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}")
        return value

    parse.__name__ = "integer" if integer else "number"  # argparse names the type in some messages
    return parse


POSITIVE = number(above=0.0)
SEED = number(minimum=0, integer=True)
COUNT = number(minimum=1, integer=True)


def add_config_option(parser: argparse.ArgumentParser) -> None:
    """``--config PATH``: the robot file."""
    parser.add_argument(
        "--config",
        type=Path,
        default=None,
        metavar="PATH",
        help="robot file (default: the packaged robots/ur5.toml; a file in the working folder is "
        "used only when named here)",
    )


def add_stages_option(parser: argparse.ArgumentParser) -> None:
    """``--stages FILE.toml``: the stage-machine settings."""
    parser.add_argument(
        "--stages",
        type=Path,
        default=None,
        metavar="FILE.toml",
        help="stage-machine settings: top-level keys are StageConfig fields, [press_gains] / "
        "[tilt_gains] tables the PID gains (docs/control_logic.md; `qpflip config --dump stages` "
        "prints the defaults in this form)",
    )


def add_output_options(parser: argparse.ArgumentParser, default: str) -> None:
    """``--out DIR`` and ``--force``."""
    parser.add_argument(
        "--out",
        type=Path,
        default=Path(default),
        metavar="DIR",
        help=f"output folder, relative to the working folder (default {default})",
    )
    parser.add_argument(
        "--force",
        action="store_true",
        help="write into --out even if it holds files (same names are replaced)",
    )


def add_quiet_option(parser: argparse.ArgumentParser) -> None:
    """``--quiet``: no progress output."""
    parser.add_argument(
        "--quiet",
        action="store_true",
        help="no progress output (by default a live bar on a terminal, a line every few seconds otherwise)",
    )


def load_robot(args: argparse.Namespace):
    """The robot file of ``--config`` (or the packaged one), and print which file it is."""
    from qpflip.config import load_robot_config

    robot = load_robot_config(getattr(args, "config", None))
    print(f"robot file: {robot.source}", flush=True)
    return robot


def load_stages(args: argparse.Namespace):
    """The stage config of ``--stages`` (default ``StageConfig()``) with ``--p-des-0`` applied.

    Raises:
        ConfigError: a bad stage file, or a ``--p-des-0`` the config rejects (named as the flag).
    """
    from dataclasses import replace

    from qpflip.app.stage_file import load_stage_config
    from qpflip.control.stage_config import StageConfig
    from qpflip.errors import ConfigError

    stages = load_stage_config(args.stages) if getattr(args, "stages", None) else StageConfig()
    if getattr(args, "stages", None):
        print(f"stage file: {Path(args.stages).resolve()}", flush=True)
    p_des_0 = getattr(args, "p_des_0", None)
    if p_des_0 is not None:
        try:
            stages = replace(stages, p_des_0=p_des_0)
        except ConfigError:
            raise ConfigError(
                f"--p-des-0 {p_des_0:g} must be below p_des_limit ({stages.p_des_limit:g} counts) "
                f"and p_max ({stages.p_max:g})"
            ) from None
    return stages


def stage_file_text(args: argparse.Namespace) -> str | None:
    """The resolved ``--stages`` path as text, or None."""
    stages = getattr(args, "stages", None)
    return str(Path(stages).resolve()) if stages else None


def say(command: str, message: str) -> None:
    """One line on stderr, ``qpflip <command>: <message>``."""
    print(f"qpflip {command}: {message}", file=sys.stderr, flush=True)


@contextmanager
def output_folder(args: argparse.Namespace) -> Iterator[Path]:
    """``--out`` checked and created (refused when it holds files, unless ``--force``); a folder
    this created is removed again if the command fails before writing anything into it."""
    from qpflip.control.log import check_output_dir

    existed = Path(args.out).exists()
    out = check_output_dir(args.out, force=getattr(args, "force", True))
    try:
        yield out
    except BaseException:
        if not existed and out.is_dir() and not any(out.iterdir()):
            out.rmdir()
        raise
