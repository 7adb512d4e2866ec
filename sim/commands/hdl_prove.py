"""``deltaservo hdl prove``: k-induction proofs of the cores' properties (docs/proofs.md).

Prints one row per property (property, engine, depth, result, time); with ``--mutants`` each
property is also run on its deliberately broken core, which must be refuted. Writes
``proofs.md`` (the table) and one VCD per counterexample (``<property>.vcd``, and
``<property>__<bug>.vcd`` for the mutants) to ``--out``, all at once when the run ends.
Exit status 0 when every property is proved (and every mutant refuted), 1 otherwise.
"""

from __future__ import annotations

import argparse

__all__ = ["add_arguments", "run"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--property",
        action="append",
        metavar="NAME",
        help="prove only this property (repeatable; default: all, see docs/proofs.md)",
    )
    p.add_argument(
        "--mutants",
        action="store_true",
        help="also run each property on its deliberately broken core (must fail)",
    )
    p.add_argument(
        "-o",
        "--out",
        default="build/prove",
        help="folder for proofs.md and the counterexample VCDs (default build/prove)",
    )


def _selected(names):
    from deltaservo.hdl.prove import PROOFS, proof_names

    if not names:
        return list(PROOFS)
    known = proof_names()
    for name in names:
        if name not in known:
            raise ValueError(f"--property must be one of {', '.join(known)}, not {name!r}")
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise ValueError(f"--property names {dup!r} twice")
    return [p for p in PROOFS if p.name in names]


def _row(name, r, expect):
    ok = r.result == expect
    verdict = r.result if ok else f"{r.result} (expected {expect})"
    return f"| {name} | {r.engine} | {r.depth} | {verdict} | {r.time_s:.1f} |", ok


def run(args) -> int:
    import shutil
    import tempfile
    from pathlib import Path

    from deltaservo.common import StagedOutput, check_output_folder, write_text_atomic
    from deltaservo.hdl.prove import find_tools, prove

    proofs = _selected(args.property)
    check_output_folder(args.out)
    tools = find_tools()
    header = ["| property | engine | depth | result | time (s) |", "|---|---|---|---|---|"]
    print("\n".join(header), flush=True)
    rows, traces, all_ok = [], [], True
    with tempfile.TemporaryDirectory(prefix="deltaservo-prove-") as tmp:
        for proof in proofs:
            runs = [(proof.name, None, "pass")]
            if args.mutants:
                runs.append((f"{proof.name} [bug: {proof.bug}]", proof.bug, "fail"))
            for label, bug, expect in runs:
                r = prove(proof, Path(tmp), bug=bug, tools=tools)
                row, ok = _row(label, r, expect)
                all_ok &= ok
                rows.append(row)
                print(row, flush=True)
                if r.result not in ("pass", "fail"):
                    print(f"  {r.log_tail.splitlines()[-1] if r.log_tail else r.result}", flush=True)
                if r.trace is not None:
                    traces.append((r.name, r.trace))
        with StagedOutput(args.out, ["proofs.md", "*.vcd"]) as stage:
            write_text_atomic(stage / "proofs.md", "\n".join(header + rows) + "\n")
            for name, trace in traces:
                shutil.copyfile(trace, stage / f"{name}.vcd")
    for name, _ in traces:
        print(f"counterexample: {Path(args.out) / (name + '.vcd')}")
    n_runs = len(rows)
    print(
        f"{'all' if all_ok else 'NOT all'} {n_runs} runs as expected"
        + ("" if all_ok else ": see the rows marked 'expected'")
    )
    return 0 if all_ok else 1
