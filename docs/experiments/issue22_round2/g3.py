import json
import pickle
import sys
import time

import numpy as np

import handctl.model.synthesis as S
from handctl.benchmarks import harness
from handctl.benchmarks.exp_demo import hand_gait_params, run_demo

kw = json.loads(sys.argv[1])
pk = sys.argv[2]
which = int(sys.argv[3])
seeds = [int(s) for s in sys.argv[4].split(",")]
deg = float(sys.argv[5]) if len(sys.argv) > 5 else 90
if pk != "shipped":
    opt = pickle.load(open(pk, "rb"))
    q, c, obj = opt[which]

    def initial_grasp(hand, setup, seed=0):
        radius, fingers, params = harness.grasp_search(hand, setup)
        return S._grasp_from(hand, q, c, radius, fingers, source="experiment")

    harness.initial_grasp = initial_grasp
for seed in seeds:
    t0 = time.time()
    gp = hand_gait_params("shadow", **kw)
    s = run_demo(seed=seed, degrees=deg, gait_params=gp)
    per = s["periodic"]
    cyc = s["cycles"]
    drifts = [round(c["drift_max_m"] * 1000, 1) for c in cyc if c.get("drift_max_m") is not None]
    print(
        f"{pk[-20:]}#{which} seed {seed} rot {np.rad2deg(s['rotation_rad']):.1f} drop {s['dropped']} end {s['gait_end']} "
        f"expl {s['explorations_per_finger']} aborts {s['aborts']} drift/cycle {drifts} jm {per['joint_margin_min']:.3f} "
        f"poserr {s['orientation_error_max_rad']:.3f} wall {time.time() - t0:.0f}s | {s['gait_end_reason'][:120]}",
        flush=True,
    )
