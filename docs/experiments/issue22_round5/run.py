"""Issue 22, round 5: the demo's gait from the demo's or the support grasp, with GaitParams
fields changed, one line per seed (rotation, drop, explorations per finger, cycles, drift,
the gait + controller budget, the end).

    python docs/experiments/issue22_round5/run.py {default|support} FIRST-LAST \
        [--degrees 360] [--axis x] [--gait '{"plan_phase": "still"}']
"""

import argparse
import json
import time

import numpy as np

from handctl.benchmarks.exp_demo import demo_setup, run_demo
from handctl.benchmarks.trials import gait_support_setup
from handctl.planning.gait import GaitParams


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("grasp", choices=("default", "support"))
    ap.add_argument("seeds", help="FIRST-LAST")
    ap.add_argument("--degrees", type=float, default=360.0)
    ap.add_argument("--axis", default="x")
    ap.add_argument("--gait", default="{}", help="GaitParams fields, JSON")
    args = ap.parse_args()
    first, last = (int(x) for x in args.seeds.split("-"))
    changes = json.loads(args.gait)
    for key, value in changes.items():
        if isinstance(value, list):
            changes[key] = tuple(value)
    setup = gait_support_setup() if args.grasp == "support" else demo_setup()
    rotations = []
    for seed in range(first, last + 1):
        t0 = time.perf_counter()
        s = run_demo(seed, args.degrees, setup, GaitParams(axis=args.axis, **changes))
        rotations.append(np.rad2deg(s["rotation_rad"]))
        drift = s["periodic"]["drift_after_first_median_m"]
        print(
            f"{args.grasp} seed {seed}: {rotations[-1]:6.1f} deg{' DROP' if s['dropped'] else ''}"
            f"  explorations {s['explorations_per_finger']}"
            f"  cycles {s['periodic']['cycles_completed']}"
            f"  drift {'-' if drift is None else f'{1e3 * drift:.1f} mm'}"
            f"  budget {s['timing']['schedule_and_controller_per_plant']:.2f}"
            f"  [{time.perf_counter() - t0:.0f} s]  end: {s['gait_end_reason'][:120]}",
            flush=True,
        )
    print(f"median {np.median(rotations):.1f} deg over {len(rotations)} seeds")


if __name__ == "__main__":
    main()
