"""Bitstreams for both boards from this checkout: ``deltaservo hdl build --board B`` at each
board's default clock, one after the other (place and route is heavy: run it niced).

Usage: ``nice -n 10 .venv/bin/python bench/bench_boards.py [--out DIR] [--board B ...]``
(needs the ``[synth]`` extra). Prints, per board, the wall time, nextpnr's Fmax and the files;
exits 1 if a board fails (timing not met included). The figures go to docs/boards.md.
"""

import argparse
import subprocess
import sys
import time
from pathlib import Path

from deltaservo.hdl.boards.boards import BOARDS


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="build/boards", help="parent folder of one output folder per board")
    ap.add_argument("--board", action="append", choices=list(BOARDS), help="default: every board")
    args = ap.parse_args()
    exe = Path(sys.executable).parent / "deltaservo"
    failed = 0
    for name in args.board or list(BOARDS):
        out = Path(args.out) / name
        t0 = time.monotonic()
        proc = subprocess.run(
            [str(exe), "hdl", "build", "--board", name, "-o", str(out)],
            capture_output=True,
            text=True,
            check=False,
        )
        wall = time.monotonic() - t0
        print(f"== {name}: exit {proc.returncode}, {wall:.0f} s wall")
        print((proc.stdout + proc.stderr).strip())
        if proc.returncode == 0:
            bits = sorted(p.name for p in out.iterdir())
            print("files:", ", ".join(f"{b} ({(out / b).stat().st_size} B)" for b in bits))
        failed |= proc.returncode != 0
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
