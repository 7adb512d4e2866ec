"""The ``deltaservo`` command line.

Each subcommand lives in its own module under :mod:`deltaservo.sim.commands` and provides
``HELP`` (one line), ``add_arguments(parser)`` (cheap: no heavy imports) and ``run(args) -> int``
(imports what it needs). A user's mistake surfaces as a :class:`ValueError` or :class:`OSError`;
it is printed as one line naming the offending value and the command exits with status 2. Set
``DELTASERVO_TRACEBACK=1`` to see the traceback instead.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

__all__ = ["main", "COMMANDS"]

#: subcommand name -> module under deltaservo.sim.commands
COMMANDS = {
    "demo": "demo",
    "experiment": "experiment",
    "identify": "identify",
    "hdl": "hdl",
    "export-coeffs": "export_coeffs",
    "cosim": "cosim",
}


def _load(module_name: str):
    return importlib.import_module(f"deltaservo.sim.commands.{module_name}")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="deltaservo",
        description="FPGA/DSP co-design toolkit for the servo control of a delta robot.",
    )
    from importlib.metadata import version

    parser.add_argument("--version", action="version", version=f"deltaservo {version('deltaservo')}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, module_name in COMMANDS.items():
        try:
            module = _load(module_name)
        except ModuleNotFoundError as exc:  # a command not built yet must not break the others
            if exc.name != f"deltaservo.sim.commands.{module_name}":
                raise
            continue
        cmd = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_arguments(cmd)
        cmd.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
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
