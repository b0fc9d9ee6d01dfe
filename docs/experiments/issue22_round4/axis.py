"""Issue 22, round 4: the demo's gait about another hand axis (fingers down, the support grasp).

python docs/experiments/issue22_round4/axis.py AXIS DEGREES SEED [SEED ...]
"""

import sys
import time

from common import line

from handctl.benchmarks.exp_demo import demo_setup, hand_gait_params, run_demo


def main() -> None:
    axis, degrees = sys.argv[1], float(sys.argv[2])
    for seed in map(int, sys.argv[3:]):
        t0 = time.perf_counter()
        s = run_demo(seed, degrees, demo_setup(), hand_gait_params("shadow", axis=axis))
        print(line(f"axis {axis} seed {seed}", s, t0), flush=True)


if __name__ == "__main__":
    main()
