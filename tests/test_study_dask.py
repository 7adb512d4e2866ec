"""The study on a Dask distributed cluster (a 2-worker LocalCluster on loopback) gives the rows of
local processes."""

from __future__ import annotations

import csv

import pytest

from deltaservo.sim.study import run_study

distributed = pytest.importorskip("distributed")

SPEC = """
[study]
experiment = "step"
controllers = ["mdds", "pid-tuned"]
duration_s = 0.15
[vary]
"masses.payload_kg" = [0.0, 0.5]
"encoder.lines_per_rev" = [500, 2000]
"""


def _rows(folder):
    with open(folder / "results.csv", newline="") as fh:
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(fh)]


def test_a_local_dask_cluster_gives_the_rows_of_local_processes(tmp_path):
    spec = tmp_path / "spec.toml"
    spec.write_text(SPEC)
    run_study(spec, tmp_path / "local", workers=2, progress=False, plots=False)
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
        ) as cluster,
    ):
        run_study(spec, tmp_path / "dask", scheduler=cluster.scheduler_address, progress=False, plots=False)
    local, dask = _rows(tmp_path / "local"), _rows(tmp_path / "dask")
    assert len(local) == 4 * 2 * 3
    assert dask == local
