"""``deltaservo hdl build --board``: bitstream, pin map and timing report (docs/boards.md)."""

from __future__ import annotations

import argparse

__all__ = ["add_arguments", "run"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--board", required=True, help="icebreaker or ulx3s-25f")
    p.add_argument("-o", "--out", required=True, help="output folder")


def run(args) -> int:
    raise ValueError("hdl build is not implemented yet")
