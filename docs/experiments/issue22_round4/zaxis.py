"""Issue 22, round 4: 180° about the hand's z axis (along gravity in the demo's mount, so the
turns do not tilt F, M and R's cradle), from the demo's grasp or the support grasp.

    python docs/experiments/issue22_round4/zaxis.py {default|support} FIRST_SEED N
"""

import sys

import numpy as np

from handctl.benchmarks.trials import gait_trial, gait_trial_support


def main() -> None:
    trial = gait_trial_support if sys.argv[1] == "support" else gait_trial
    first, n = int(sys.argv[2]), int(sys.argv[3])
    condition = {"degrees": 180.0, "axis": "z"}
    for seed in range(first, first + n):
        r = trial(condition, seed)
        print(
            f"{sys.argv[1]} z seed {seed}: {np.rad2deg(r['rotation_rad']):6.1f} deg"
            f"{' DROP' if r['dropped'] else ''} success {r['success']}"
            f"  rate {r['rotation_rate_rad_s']:.3f}  explorations {r['explorations_per_finger']}"
            f"  end: {(r['gait_failure'] or r['gait_end'] or '')[:100]}",
            flush=True,
        )


if __name__ == "__main__":
    main()
