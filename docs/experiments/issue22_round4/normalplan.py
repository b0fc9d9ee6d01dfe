"""Issue 22, round 4: a force plan balanced for the directions the gait applies (the normals).

The gait's controller (``force_direction="normal"``) applies the centroid planner's magnitudes
along the estimated normals, which leaves part of the load unbalanced (round 2). Here, after the
planner, the passive magnitudes are replaced by the balance nearest the nominal grip along the
normals themselves: ``min |f - f_nominal|^2`` subject to ``sum f_i nu_i + f_ext = 0`` (its
achievable part), ``f_min <= f_i <= f_max`` (an active set on the box, at most m passes).

    python docs/experiments/issue22_round4/normalplan.py DEGREES SEED [SEED ...]
"""

import sys
import time

import numpy as np

from handctl.controller import force_plan

_update = force_plan.ForcePlan.update


def balanced(nu: np.ndarray, b: np.ndarray, f0: float, lo: float, hi: float) -> np.ndarray:
    """Magnitudes (m,) along the unit directions ``nu`` (m, 3) nearest ``f0`` whose sum of
    forces is ``b`` (3,) (the part of it the directions span), within ``[lo, hi]``."""
    m = nu.shape[0]
    f = np.full(m, float(f0))
    free = np.ones(m, bool)
    for _ in range(m + 1):
        D = nu[free].T
        rest = b - nu[~free].T @ f[~free]
        f[free] = f0 + np.linalg.pinv(D, rcond=1e-6) @ (rest - D @ np.full(free.sum(), f0))
        below, above = (f < lo - 1e-12) & free, (f > hi + 1e-12) & free
        if not (below.any() or above.any()):
            break
        worst = np.argmax(np.where(below, lo - f, 0.0) + np.where(above, f - hi, 0.0))
        f[worst] = lo if below[worst] else hi
        free[worst] = False
        if not free.any():
            break
    return np.clip(f, lo, hi)


def update(self, sets, est, T_object, roles, active_force):
    status = _update(self, sets, est, T_object, roles, active_force)
    p = self.params
    m = sets.m
    if p.force_direction == "normal" and m >= 2 and self.handoff is None:
        passive = np.asarray(sets.passive[:m])
        nu = -est.n_world[passive]
        nu = nu / np.linalg.norm(nu, axis=1)[:, None]
        f_ext = self.f_ext + self.slip.load
        sets.f_planned[passive] = balanced(nu, -f_ext, p.f_nominal, p.f_min, p.f_max)
    return status


force_plan.ForcePlan.update = update


def main() -> None:
    sys.path.insert(0, __file__.rsplit("/", 1)[0])
    from common import line

    from handctl.benchmarks.exp_demo import run_demo

    degrees = float(sys.argv[1])
    for seed in map(int, sys.argv[2:]):
        t0 = time.perf_counter()
        s = run_demo(seed, degrees)
        print(line(f"normal plan seed {seed}", s, t0), flush=True)


if __name__ == "__main__":
    main()
