"""Issue 22, round 4: the thumb's state (the object held still) guarded by the friction the
group needs only, not by the stability threshold (eq. 2) of the moving states.

From the support grasp the thumb rarely explores: S_T is refused because F, M, R's stability
falls below half the weakest group's start value, while the same group's friction need (the
gravity-aware test) passes. ``NORMALPLAN=1`` also applies ``normalplan.py``'s force plan.

    python docs/experiments/issue22_round4/stillguard.py DEGREES SEED [SEED ...]
"""

import os
import sys
import time

from handctl.planning import gait

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
if os.environ.get("NORMALPLAN"):
    import normalplan  # noqa: F401  (patches the force plan)

_guard = gait.FingerGait.guard


def guard(self, ctrl, finger, still=False):
    if not still:
        return _guard(self, ctrl, finger, still)
    kept, self.s_threshold = self.s_threshold, 0.0
    try:
        return _guard(self, ctrl, finger, still)
    finally:
        self.s_threshold = kept


gait.FingerGait.guard = guard


def main() -> None:
    from common import line

    from handctl.benchmarks.exp_demo import run_demo

    degrees = float(sys.argv[1])
    for seed in map(int, sys.argv[2:]):
        t0 = time.perf_counter()
        s = run_demo(seed, degrees)
        print(
            line(
                f"still guard{' + normal plan' if os.environ.get('NORMALPLAN') else ''} seed {seed}",
                s,
                t0,
            ),
            flush=True,
        )


if __name__ == "__main__":
    main()
