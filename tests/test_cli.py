"""The command line: --help everywhere, and a user's mistake is one line, never a traceback."""

import subprocess
import sys

import pytest

from deltaservo.sim import cli


def _run(*args):
    return subprocess.run(
        [sys.executable, "-m", "deltaservo.sim", *args], capture_output=True, text=True, timeout=300
    )


def test_every_subcommand_has_help():
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    assert sub.choices, "no subcommands registered"
    for name, subparser in sub.choices.items():
        text = subparser.format_help()
        assert name in text and "usage" in text


def test_console_help_exits_zero():
    result = _run("--help")
    assert result.returncode == 0
    assert "usage: deltaservo" in result.stdout
