"""The ``qpflip`` command. ``qpflip <command> --help`` describes each command; the commands live in
:mod:`qpflip.app.sim_commands`, :mod:`qpflip.app.rig_command` and :mod:`qpflip.app.tool_commands`."""

from __future__ import annotations

import argparse
import sys

from qpflip.app import markers_command, rig_command, rig_rehearsal, sim_commands, sweep_cli, tool_commands
from qpflip.errors import QpflipError


def build_parser() -> argparse.ArgumentParser:
    """The ``qpflip`` argument parser with every subcommand."""
    parser = argparse.ArgumentParser(
        prog="qpflip",
        description=(
            "Tactile/visual page flipping with a UR5: a per-cycle QP servo for the paper's three objectives."
        ),
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    tool_commands.add_parsers(sub)
    sim_commands.add_parsers(sub)
    rig_command.add_parsers(sub)
    sweep_cli.add_parser(sub)
    markers_command.add_parsers(sub)
    rig_rehearsal.add_parsers(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``qpflip`` command."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except QpflipError as exc:
        print(f"qpflip {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"qpflip {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
