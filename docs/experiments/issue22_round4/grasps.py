"""Issue 22, round 4: the gait from another grasp search.

    python docs/experiments/issue22_round4/gap.py GAP MARGIN SUPPORT DEGREES SEED [SEED ...]

The shipped demo grasp puts M and R 18 mm through each other, F, M, R's contacts within
12 mm of one another and the sphere's centre outside their triangle (F, M and R cannot carry
it while the thumb explores). This searches the grasp with ``GraspSynthesisParams.finger_gap``
GAP [m] (negative: None), ``limit_margin`` MARGIN and ``support`` F, M, R with
``support_margin`` SUPPORT [m] (negative: no support constraint), and runs the demo's gait
from it, one line per seed. ``TURN_DEG``: the support margin also kept with the contacts
turned by that angle either way about the gait's axis (``support_turn``).
"""

import dataclasses
import os
import sys
import time

import numpy as np

import handctl.benchmarks.harness as harness
from handctl.benchmarks.exp_demo import demo_setup, run_demo

_search = harness.grasp_search
STARTS = 24  # the shipped searches use 12; with the gap 12 found no grasp (2 mm, margin 0.05)


def with_search(gap: float, support: float, turn_deg: float = 0.0):
    changes = {"starts": STARTS, "finger_gap": None if gap < 0 else gap}
    if support >= 0:
        changes.update(support=("ff", "mf", "rf"), support_margin=support)
        changes.update(support_turn=float(np.deg2rad(turn_deg)))  # about the gait's x axis

    def grasp_search(hand, setup):
        radius, fingers, params = _search(hand, setup)
        return radius, fingers, dataclasses.replace(params, **changes)

    harness.grasp_search = grasp_search


def spread(cycle: dict) -> float:
    p = np.array([cycle["p_hand_m"][f] for f in ("ff", "mf", "rf")])
    return float(max(np.linalg.norm(a - b) for a in p for b in p))


def main() -> None:
    gap, margin, support, degrees = map(float, sys.argv[1:5])
    with_search(gap, support, float(os.environ.get("TURN_DEG", "0")))
    for seed in map(int, sys.argv[5:]):
        t0 = time.perf_counter()
        s = run_demo(seed, degrees, demo_setup(grasp_margin=margin))
        p = s["periodic"]
        c0 = s["cycles"][0] if s["cycles"] else {}
        drift = p["drift_after_first_median_m"]
        print(
            f"gap {gap} margin {margin:.2f} support {support} seed {seed}: {np.rad2deg(s['rotation_rad']):6.1f} deg"
            f"{' DROP' if s['dropped'] else ''}  rate {s['rotation_rate_rad_s']:.3f}"
            f"  explorations {s['explorations_per_finger']}"
            f"  start margin {c0.get('joint_margin_min', float('nan')):.3f}"
            f"  FMR spread {1e3 * spread(c0) if c0 else float('nan'):.1f} mm"
            f"  drift1 {1e3 * (p['drift_first_cycle_max_m'] or float('nan')):.1f} mm"
            f"  drift {1e3 * (drift if drift is not None else float('nan')):.1f} mm"
            f"  cycles {p['cycles_completed']}  [{time.perf_counter() - t0:.0f} s]"
            f"  end: {s['gait_end_reason'][:200]}",
            flush=True,
        )


if __name__ == "__main__":
    main()
