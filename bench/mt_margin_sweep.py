"""MDDS on the model backend with the b̄ margin overridden (docs/experiments.md, "MDDS with the M/T
estimator: what limits it"): per joint RMS error [mrad] and TV(u) [V], and on the step the TV(u)
of the last 0.3 s (at rest).

Usage: python bench/mt_margin_sweep.py {trajectory|step|trajectory-fast} MARGIN VELOCITY [BAND]
(writes /tmp/mt_sweep_*; BAND: "COUNTS,COUNTS_PER_SAMPLE"). MARGIN and BAND override
sim/controllers.py's entries for VELOCITY (B_BAR_MARGIN, REST_BAND_COUNTS).
"""

import contextlib
import io
import sys

import numpy as np

import deltaservo.sim.controllers as controllers
from deltaservo.sim.cli import main

exp, margin, vel = sys.argv[1], float(sys.argv[2]), sys.argv[3]
controllers.B_BAR_MARGIN[vel] = margin  # read when the laws are built
band = controllers.REST_BAND_COUNTS[vel]
if len(sys.argv) > 4:  # "POSITION_COUNTS,VELOCITY_COUNTS_PER_SAMPLE"
    band = controllers.REST_BAND_COUNTS[vel] = tuple(float(x) for x in sys.argv[4].split(","))
out = f"/tmp/mt_sweep_{exp}_{margin}_{vel}_{band[0]}_{band[1]}"
buf = io.StringIO()
with contextlib.redirect_stdout(buf):
    main(
        [
            "experiment",
            exp,
            "--backend",
            "model",
            "--velocity",
            vel,
            "--controller",
            "mdds",
            "--no-plots",
            "--out",
            out,
        ]
    )
for line in buf.getvalue().splitlines():
    if line.startswith("mdds"):
        print(f"margin {margin} {vel} band {band}: {line}")
d = np.genfromtxt(f"{out}/{exp}/mdds_model.csv", delimiter=",", names=True, usecols=range(13))
rest = d["t_s"] >= d["t_s"][-1] - 0.3
print(
    f"margin {margin} {vel} band {band}: TV(u) of the last 0.3 s",
    [round(float(np.abs(np.diff(d[f"u_v_{j}"][rest])).sum()), 1) for j in (1, 2, 3)],
)
