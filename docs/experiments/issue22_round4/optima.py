"""Issue 22, round 4: the demo's gait from each local optimum of its grasp search.

    python docs/experiments/issue22_round4/optima.py DEGREES SEED K [K ...]

One line per optimum K (``Setup.grasp_optimum``; 0 is the shipped choice): rotation, drop,
explorations, the start grasp's joint margins and friction needs, the end.
"""

import sys
import time

import numpy as np

from handctl.benchmarks.exp_demo import demo_setup, run_demo


def main() -> None:
    degrees, seed = float(sys.argv[1]), int(sys.argv[2])
    for k in map(int, sys.argv[3:]):
        t0 = time.perf_counter()
        s = run_demo(seed, degrees, demo_setup(grasp_optimum=k))
        c0 = s["cycles"][0] if s["cycles"] else {}
        needs = {g: v["friction_need"] for g, v in c0.get("groups", {}).items()}
        margins = {f: round(v, 3) for f, v in c0.get("joint_margin", {}).items()}
        print(
            f"optimum {k} seed {seed}: {np.rad2deg(s['rotation_rad']):6.1f} deg"
            f"{' DROP' if s['dropped'] else ''}  explorations {s['explorations_per_finger']}"
            f"  margins {margins}  needs {needs}  [{time.perf_counter() - t0:.0f} s]"
            f"  end: {s['gait_end_reason'][:150]}",
            flush=True,
        )


if __name__ == "__main__":
    main()
