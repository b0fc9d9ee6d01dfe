"""Issue 22, round 4: the demo's gait about another hand axis (fingers down, the support grasp).

python docs/experiments/issue22_round4/axis.py AXIS DEGREES SEED [SEED ...]
"""

import sys
import time

import numpy as np

from handctl.benchmarks.exp_demo import demo_setup, hand_gait_params, run_demo


def main() -> None:
    axis, degrees = sys.argv[1], float(sys.argv[2])
    for seed in map(int, sys.argv[3:]):
        t0 = time.perf_counter()
        s = run_demo(seed, degrees, demo_setup(), hand_gait_params("shadow", axis=axis))
        print(
            f"axis {axis} seed {seed}: {np.rad2deg(s['rotation_rad']):6.1f} deg"
            f"{' DROP' if s['dropped'] else ''}  rate {s['rotation_rate_rad_s']:.3f}"
            f"  explorations {s['explorations_per_finger']}"
            f"  cycles {s['periodic']['cycles_completed']}"
            f"  drift {s['periodic']['drift_after_first_median_m']}"
            f"  [{time.perf_counter() - t0:.0f} s]  end: {s['gait_end_reason'][:150]}",
            flush=True,
        )


if __name__ == "__main__":
    main()
