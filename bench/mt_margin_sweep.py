"""MDDS on the model backend with the b̄ margin overridden (docs/experiments.md, "MDDS with the M/T
estimator: what limits it"): per joint RMS error [mrad] and TV(u) [V], and on the step the TV(u)
of the last 0.3 s (at rest).

Usage: python bench/mt_margin_sweep.py {trajectory|step} MARGIN VELOCITY   (writes /tmp/mt_sweep_*)
"""

import contextlib
import io
import sys

import numpy as np

import deltaservo.sim.controllers as controllers
from deltaservo.sim.cli import main

exp, margin, vel = sys.argv[1], float(sys.argv[2]), sys.argv[3]
controllers.B_BAR_MARGIN = margin  # read when the laws are built
out = f"/tmp/mt_sweep_{exp}_{margin}_{vel}"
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
        print(f"margin {margin} {vel}: {line}")
d = np.genfromtxt(f"{out}/{exp}/mdds_model.csv", delimiter=",", names=True, usecols=range(13))
rest = d["t_s"] >= d["t_s"][-1] - 0.3
print(
    f"margin {margin} {vel}: TV(u) of the last 0.3 s",
    [round(float(np.abs(np.diff(d[f"u_v_{j}"][rest])).sum()), 1) for j in (1, 2, 3)],
)
