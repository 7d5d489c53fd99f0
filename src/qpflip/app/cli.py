"""The ``qpflip`` command. ``qpflip <command> --help`` describes each command; the commands live in
:mod:`qpflip.app.sim_commands`, :mod:`qpflip.app.rig_command`, :mod:`qpflip.app.tool_commands`,
:mod:`qpflip.app.run_files`, :mod:`qpflip.app.config_command` and :mod:`qpflip.app.sweep_cli`;
what they share (option types, exit codes) is :mod:`qpflip.app.cli_args`."""

from __future__ import annotations

import argparse
import sys

from qpflip.app import (
    config_command,
    markers_command,
    rig_command,
    rig_rehearsal,
    run_files,
    sim_commands,
    sweep_cli,
    tool_commands,
)
from qpflip.app.cli_args import EXIT_CODES, EXIT_INTERRUPTED, EXIT_USAGE, Parser
from qpflip.errors import QpflipError

EPILOG = (
    EXIT_CODES
    + """

files: the robot file is --config PATH, else the packaged robots/ur5.toml (never a file of the
working folder unless named); every command prints the one it uses. Outputs go to runs/<command>/
under the working folder (--out DIR to choose; --force to write into a folder that holds files)."""
)


def build_parser() -> argparse.ArgumentParser:
    """The ``qpflip`` argument parser with every subcommand."""
    parser = Parser(
        prog="qpflip",
        description=(
            "Tactile/visual page flipping with a UR5: a per-cycle QP servo for the paper's three objectives."
        ),
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    tool_commands.add_parsers(sub)
    sim_commands.add_parsers(sub)
    rig_command.add_parsers(sub)
    sweep_cli.add_parser(sub)
    run_files.add_parsers(sub)
    config_command.add_parsers(sub)
    markers_command.add_parsers(sub)
    rig_rehearsal.add_parsers(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``qpflip`` command (exit codes: :data:`~qpflip.app.cli_args.EXIT_CODES`)."""
    try:
        args = build_parser().parse_args(argv)
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED
    try:
        return int(args.func(args))
    except QpflipError as exc:
        print(f"qpflip {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"qpflip {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
