import dataclasses
import json
import sys
import time

import conefix  # noqa: F401
import numpy as np

from handctl.benchmarks.exp_demo import GAIT_CONTROL, demo_setup, hand_gait_params, run_demo
from handctl.controller.control import ControlParams
from handctl.controller.estimation import EstimatorParams
from handctl.controller.slip import SlipParams

kw = json.loads(sys.argv[1])
ck = json.loads(sys.argv[2])
seeds = [int(s) for s in sys.argv[3].split(",")]
deg = float(sys.argv[4]) if len(sys.argv) > 4 else 90
base = GAIT_CONTROL
if ck.pop("fig5", False):
    base = ControlParams(force_direction="normal", slip=SlipParams(enabled=False))
if "pose_filter" in ck:
    base = dataclasses.replace(base, estimator=EstimatorParams(pose_filter=ck.pop("pose_filter")))
ctrl = dataclasses.replace(base, **ck)
for seed in seeds:
    t0 = time.time()
    gp = hand_gait_params("shadow", **kw)
    s = run_demo(seed=seed, degrees=deg, gait_params=gp, setup=demo_setup(control=ctrl))
    per = s["periodic"]
    cyc = s["cycles"]
    drifts = [round(c["drift_max_m"] * 1000, 1) for c in cyc if c.get("drift_max_m") is not None]
    print(
        f"seed {seed} rot {np.rad2deg(s['rotation_rad']):.1f} drop {s['dropped']} end {s['gait_end']} "
        f"expl {s['explorations_per_finger']} aborts {s['aborts']} drift/cycle {drifts} jm {per['joint_margin_min']:.3f} "
        f"poserr {s['orientation_error_max_rad']:.3f} wall {time.time() - t0:.0f}s | {s['gait_end_reason'][:120]}",
        flush=True,
    )
