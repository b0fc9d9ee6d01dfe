"""Record per-cycle (pad c, measured phi, fit value) and the oracle's fraction along the true path."""

import copy
import pickle
import sys

import numpy as np

from handctl.benchmarks.exp_fig6 import explore_run
from handctl.benchmarks.exp_trials import EXPLORE_FORCE, OPTIONS, _oracle_for, _true_path, judge
from handctl.benchmarks.harness import hand_setup
from handctl.planning import exploration as ex
from handctl.run.scenarios import ExploreParams

cur = {}
orig_up = ex.WindowedLeastSquares.update


def update(self, c, phi, R):
    orig_up(self, c, phi, R)
    cur["rows"].append((c.copy(), phi, self.value if self.value is not None else np.nan))


ex.WindowedLeastSquares.update = update
orig_step = ex.SurfaceExplorer.step


def step(self, state):
    n0 = len(cur["rows"])
    v = orig_step(self, state)
    cur["steps"].append(len(cur["rows"]) - 1 if len(cur["rows"]) > n0 else -1)
    return v


ex.SurfaceExplorer.step = step
out = {}
for s in range(int(sys.argv[1]), int(sys.argv[2])):
    cur["rows"], cur["steps"] = [], []
    run = explore_run(
        s,
        ex.ManipulabilityObjective(),
        "lsq",
        params=ExploreParams(explore_force=EXPLORE_FORCE),
        setup=hand_setup("shadow"),
        **copy.deepcopy(OPTIONS["lsq"]),
    )
    oracle, best = _oracle_for(run)
    r = judge(run, oracle, best, "lsq", s)
    path, _ = _true_path(oracle, run)
    phi = oracle.along(path)
    frac = (phi - best["phi0"]) / (r["phi_star"] - best["phi0"])
    out[s] = dict(
        row=r,
        frac=frac,
        steps=np.array(cur["steps"]),
        c=np.array([x[0] for x in cur["rows"]]),
        phi=np.array([x[1] for x in cur["rows"]]),
        val=np.array([x[2] for x in cur["rows"]]),
    )
    print(s, r["success"], round(r["fraction_of_way"], 3), len(frac), len(cur["steps"]), flush=True)
pickle.dump(out, open(sys.argv[3], "wb"))
