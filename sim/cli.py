"""The ``deltaservo`` command line.

Each subcommand lives in its own module under :mod:`deltaservo.sim.commands` and provides
``HELP`` (one line), ``add_arguments(parser)`` (cheap: no heavy imports) and ``run(args) -> int``
(imports what it needs). A user's mistake surfaces as a :class:`ValueError` or :class:`OSError`,
or as a value the parser refuses; either is printed as one line naming the offending value and the
command exits with status 2. A command module that fails to import is an error too (one line, exit
status 1), never a command silently missing. Set ``DELTASERVO_TRACEBACK=1`` to see the traceback
instead.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from types import ModuleType
from typing import NoReturn

__all__ = ["main", "build_parser", "COMMANDS", "CommandLoadError"]

#: subcommand name -> module under deltaservo.sim.commands
COMMANDS = {
    "demo": "demo",
    "experiment": "experiment",
    "identify": "identify",
    "hdl": "hdl",
    "export-coeffs": "export_coeffs",
    "export-firmware": "export_firmware",
    "cosim": "cosim",
    "study": "study",
}


class CommandLoadError(RuntimeError):
    """A subcommand's module failed to import (a broken installation or a bug, not a user's mistake)."""


class _Parser(argparse.ArgumentParser):
    """argparse, with its refusals as one line (no usage block) and exit status 2.

    Subparsers inherit the class, so ``deltaservo hdl generate --axes x`` says
    ``deltaservo hdl generate: error: argument --axes: invalid int value: 'x'``.
    """

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _load(module_name: str) -> ModuleType:
    return importlib.import_module(f"deltaservo.sim.commands.{module_name}")


def build_parser() -> argparse.ArgumentParser:
    """The parser with every subcommand; :class:`CommandLoadError` if any module fails to import."""
    parser = _Parser(
        prog="deltaservo",
        description="FPGA/DSP co-design toolkit for the servo control of a delta robot.",
    )
    from importlib.metadata import version

    parser.add_argument("--version", action="version", version=f"deltaservo {version('deltaservo')}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, module_name in COMMANDS.items():
        try:
            module = _load(module_name)
        except Exception as exc:  # any failure to import: a missing command is never silent
            reason = f"{type(exc).__name__}: {exc}"
            raise CommandLoadError(f"the '{name}' command cannot be loaded: {reason}") from exc
        cmd = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_arguments(cmd)
        cmd.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    try:
        parser = build_parser()
    except CommandLoadError as exc:
        if os.environ.get("DELTASERVO_TRACEBACK"):
            raise
        first = str(exc).splitlines()[0]
        print(f"deltaservo: error: {first} (DELTASERVO_TRACEBACK=1 shows where)", file=sys.stderr)
        return 1
    args = parser.parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except (ValueError, OSError) as exc:
        if os.environ.get("DELTASERVO_TRACEBACK"):
            raise
        message = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"deltaservo {args.command}: error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("deltaservo: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
