"""Side-by-side lsq variants on a seed range: one oracle per seed, every variant on it.

``python variants.py VARIANTS.py FIRST END OUT``: seeds FIRST .. END-1 (or FIRST a list
``S1,S2,...`` and END ignored); VARIANTS.py defines
``VARIANTS``, a dict name -> options made by ``variant(**changes)`` (the trials' lsq OPTIONS
with the changes). Prints a line per run and a summary per variant; writes OUT.json (the
judged rows, as ``handctl experiment trials`` gives them, with ``variant``) and OUT.npz (the
oracle's fraction of the way along each run's true path).
"""

import copy
import dataclasses
import json
import sys
import time

import numpy as np

from handctl.benchmarks.exp_fig6 import explore_run
from handctl.benchmarks.exp_trials import EXPLORE_FORCE, OPTIONS, _oracle_for, _true_path, judge
from handctl.benchmarks.harness import hand_setup
from handctl.planning.exploration import ExplorationParams, ManipulabilityObjective
from handctl.run.scenarios import ExploreParams

KNOWN = {f.name for f in dataclasses.fields(ExplorationParams)}


def variant(**kw):
    """The trials' lsq options with the changes ``kw`` (``best_points=1`` is the default where
    the option does not exist yet, on 9cd5f57 with tried.patch)."""
    if kw.get("best_points") == 1 and "best_points" not in KNOWN:
        del kw["best_points"]
    o = copy.deepcopy(OPTIONS["lsq"])
    eo = kw.pop("estimator_options", {})
    o.update(kw)
    o["estimator_options"] = dict(o["estimator_options"], **eo)
    return o


VARIANTS = {}
exec(open(sys.argv[1]).read())  # defines VARIANTS
if "," in sys.argv[2]:
    seeds = [int(x) for x in sys.argv[2].split(",")]
else:
    seeds = range(int(sys.argv[2]), int(sys.argv[3]))
out = sys.argv[4]
rows = []
traces = {}
for s in seeds:
    oracle = best = None
    for name, opts in VARIANTS.items():
        t0 = time.time()
        opts = copy.deepcopy(opts)
        run = explore_run(
            s,
            ManipulabilityObjective(),
            "lsq",
            params=ExploreParams(explore_force=EXPLORE_FORCE),
            setup=hand_setup("shadow"),
            **opts,
        )
        if oracle is None:
            oracle, best = _oracle_for(run)
        r = judge(run, oracle, best, "lsq", s)
        r["variant"] = name
        path, _ = _true_path(oracle, run)
        phi = oracle.along(path)
        frac = (phi - best["phi0"]) / (r["phi_star"] - best["phi0"])
        traces[f"{name}/{s}"] = frac
        rows.append(r)
        print(
            f"{s:5d} {name:12s} ok={int(r['success'])} frac={r['fraction_of_way']:.3f} c95={r['cycles_to_95']} "
            f"lost={r['contacts_lost']} ret={r['return_cycles']} max={np.nanmax(frac):.3f} ({time.time() - t0:.1f}s)",
            flush=True,
        )
json.dump(rows, open(out + ".json", "w"), default=str)
np.savez_compressed(out + ".npz", **traces)
print("== summary")
for name in VARIANTS:
    rr = [r for r in rows if r["variant"] == name]
    fails = [(r["seed"], round(r["fraction_of_way"], 3)) for r in rr if not r["success"]]
    print(
        f"{name:12s} {sum(r['success'] for r in rr)}/{len(rr)} lost {sum(r['contacts_lost'] for r in rr)} "
        f"median frac {np.median([r['fraction_of_way'] for r in rr]):.3f} "
        f"reached95 {sum(r['cycles_to_95'] is not None for r in rr)} fails {fails}"
    )
