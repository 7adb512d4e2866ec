"""Wall time of one study on local processes (``--workers 2``) against a 2-worker Dask
LocalCluster on loopback (issue 13: the Dask path within 20 % of local processes).

Method: the same spec (default: 4 controllers x 4 variants, 0.3 s of Experiment 2), each engine
``--repeat`` times, alternating, into fresh folders; the cluster is started once before timing
(its start-up is not the study's cost); the minimum wall time of each engine is kept and the
load average printed (the machine is shared).

    .venv/bin/python bench/bench_study.py [SPEC.toml] [--repeat 2]
"""

from __future__ import annotations

import argparse
import os
import pathlib
import shutil
import tempfile
import time

SPEC = """
[study]
experiment = "trajectory"
controllers = ["mdds", "adrc", "ctc", "pid-tuned"]
duration_s = 0.3
[vary]
"masses.payload_kg" = [0.0, 0.5]
"drive.torque_constant_nm_a" = {min = 0.035, max = 0.065, n = 2}
"""


def main() -> None:
    from distributed import LocalCluster

    from deltaservo.sim.study import run_study

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("spec", nargs="?", help="a study spec (default: a 16-run one)")
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args()
    tmp = pathlib.Path(tempfile.mkdtemp(prefix="bench_study-"))
    spec = pathlib.Path(args.spec) if args.spec else tmp / "spec.toml"
    if not args.spec:
        spec.write_text(SPEC)
    times: dict[str, list[float]] = {"local processes (--workers 2)": [], "Dask LocalCluster (2 workers)": []}
    print(f"load average at start: {os.getloadavg()[0]:.2f} (2 cores)")
    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
    ) as cluster:
        for rep in range(args.repeat):
            for name in times:
                out = tmp / f"out{rep}-{len(times[name])}-{name[:5]}"
                t0 = time.perf_counter()
                if name.startswith("local"):
                    run_study(spec, out, workers=2, progress=False, plots=False)
                else:
                    run_study(spec, out, scheduler=cluster.scheduler_address, progress=False, plots=False)
                times[name].append(time.perf_counter() - t0)
    for name, ts in times.items():
        print(f"{name:32s} min {min(ts):6.2f} s  (all: {', '.join(f'{t:.2f}' for t in ts)})")
    print(f"load average at end: {os.getloadavg()[0]:.2f}")
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
