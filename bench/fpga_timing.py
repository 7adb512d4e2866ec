"""Where the FPGA's clock period goes: the slowest register endpoints of one place-and-route run.

Usage: ``.venv/bin/python bench/fpga_timing.py [--device ice40-up5k] [--seed 1] [--limit-ns 18]
[--freq-mhz 50] [--keep DIR]`` (needs the ``[synth]`` extra).

Runs the same synthesis and place and route as ``deltaservo hdl report`` (same seed, same
placement) with nextpnr's detailed timing report, then prints

1. the figures of the run (LUT4, flip-flops, Fmax),
2. the critical path, step by step (clock-to-out, logic, routing, setup; zero-delay carry hops
   folded into one line per carry chain),
3. every register whose worst input arrives later than ``--limit-ns``, grouped by register (the
   cell name without the suffixes yosys and nextpnr add), worst first, with how many of its bits
   are late and the net that brings the latest arrival. These are nextpnr's data arrival times
   at the cell input (the larger of its pair), without setup time or clock skew: they rank the
   paths, but one can exceed the critical path's total (a sink whose clock arrives late), so
   the critical path above is the one that sets Fmax. Paths launched by input pins (reset,
   encoder pins) are left out; they are not constrained in this flow.

This was the fast loop of the timing rounds in docs/hdl.md: the groups show whether a change moved
the critical path or only reshuffled the placement (between seeds the UP5K figure moves by
several MHz, so compare groups over more than one seed before believing a gain).
"""

import argparse
import json
import re
import sys
import tempfile
from collections import defaultdict
from pathlib import Path

from deltaservo.hdl.generate import DEVICES, synth_report

_SUFFIX = re.compile(r"_SB_.*|\$.*|_DFFLC$|_LC$")


def late_groups(report: dict, limit_ns: float) -> list[tuple[float, int, str, str, str]]:
    """(worst arrival ns, late bits, register, input port, driving net) per register whose worst
    input arrives after ``limit_ns``, worst first, from nextpnr's ``detailed_net_timings``
    (register-to-register arrivals only: nets launched by an input pin are left out)."""
    groups = defaultdict(list)
    for net in report.get("detailed_net_timings", []):
        if not net.get("event", "").startswith("posedge"):
            continue  # launched by an input pin (reset, encoder pins): not a register path
        for end in net["endpoints"]:
            if not end.get("event", "").startswith("posedge"):
                continue
            arrival = max(end["delay"])
            if arrival >= limit_ns:
                groups[_SUFFIX.sub("", end["cell"])].append((arrival, end["port"], net["net"]))
    rows = []
    for reg, ends in groups.items():
        arrival, port, net = max(ends)
        rows.append((arrival, len(ends), reg, port, net))
    return sorted(rows, reverse=True)


def critical_path_lines(report: dict) -> list[str]:
    """The first critical path of the report, one line per step (carry hops folded)."""
    paths = report.get("critical_paths", [])
    if not paths:
        return []
    lines, carry = [], [0, 0.0]
    total = 0.0
    for step in paths[0]["path"]:
        total += step["delay"]
        hop = step["type"] == "logic" and step["from"]["port"] == "CIN" and step["to"]["port"] == "COUT"
        if hop or (
            step["type"] == "routing" and step["from"]["port"] == "COUT" and step["to"]["port"] == "CIN"
        ):
            carry[0] += hop
            carry[1] += step["delay"]
            continue
        if carry[0]:
            lines.append(f"  {'carry':9s} {carry[1]:6.2f}  {carry[0]} carry steps")
            carry = [0, 0.0]
        lines.append(
            f"  {step['type']:9s} {step['delay']:6.2f}  {step['to']['cell'][:70]}.{step['to']['port']}"
            f"   (at {total:.2f} ns)"
        )
    return lines


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", choices=sorted(DEVICES), default="ice40-up5k")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--freq-mhz", type=float, default=50.0)
    ap.add_argument("--limit-ns", type=float, default=18.0, help="list registers whose inputs arrive later")
    ap.add_argument("--keep", help="keep the synthesis files (and report.json) in this folder")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="deltaservo-timing-") as tmp:
        work = Path(args.keep or tmp)
        try:
            result = synth_report(
                args.device, target_mhz=args.freq_mhz, seed=args.seed, work_dir=work, detailed_timing=True
            )
        except OSError as exc:  # tools missing or failed: one line, as the CLI does
            print(f"fpga_timing: {exc}", file=sys.stderr)
            return 1
        report = json.loads((work / "report.json").read_text())
    print("\n".join(result.lines()))
    print("\ncritical path (ns):")
    print("\n".join(critical_path_lines(report)))
    rows = late_groups(report, args.limit_ns)
    print(
        f"\n{len(rows)} registers with an input arriving after {args.limit_ns} ns "
        "(arrival, late bits, register, port <- net):"
    )
    for arrival, bits, reg, port, net in rows:
        print(f"  {arrival:6.2f}  {bits:3d}  {reg}  {port} <- {net[:70]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
