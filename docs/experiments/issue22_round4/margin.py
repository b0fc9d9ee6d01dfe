"""Issue 22, round 4: the gait from a grasp with more joint range left (``grasp_margin``).

    python docs/experiments/issue22_round4/margin.py MARGIN DEGREES SEED [SEED ...]

Prints one line per seed: rotation, drop, end, the start grasp's smallest joint margin, the
first cycle's drift. Everything the gait reads is the demo's; only the synthesis margin differs.
"""

import sys
import time

import numpy as np

from handctl.benchmarks.exp_demo import demo_setup, run_demo


def main() -> None:
    margin, degrees = float(sys.argv[1]), float(sys.argv[2])
    for seed in map(int, sys.argv[3:]):
        t0 = time.perf_counter()
        s = run_demo(seed, degrees, demo_setup(grasp_margin=margin))
        p = s["periodic"]
        c0 = s["cycles"][0] if s["cycles"] else {}
        print(
            f"margin {margin:.2f} seed {seed}: {np.rad2deg(s['rotation_rad']):6.1f} deg"
            f"{' DROP' if s['dropped'] else ''}  explorations {s['explorations_per_finger']}"
            f"  start margin {c0.get('joint_margin_min', float('nan')):.3f}"
            f"  drift1 {1e3 * (p['drift_first_cycle_max_m'] or float('nan')):.1f} mm"
            f"  cycles {p['cycles_completed']}  [{time.perf_counter() - t0:.0f} s]"
            f"  end: {s['gait_end_reason'][:160]}",
            flush=True,
        )


if __name__ == "__main__":
    main()
