import copy
import sys

import numpy as np

from handctl.benchmarks.exp_fig6 import explore_run
from handctl.benchmarks.exp_trials import EXPLORE_FORCE, OPTIONS, _oracle_for, _true_path
from handctl.benchmarks.harness import hand_setup
from handctl.planning import exploration as ex
from handctl.run.scenarios import ExploreParams

s = int(sys.argv[1])
run = explore_run(
    s,
    ex.ManipulabilityObjective(),
    "lsq",
    params=ExploreParams(explore_force=EXPLORE_FORCE),
    setup=hand_setup("shadow"),
    **copy.deepcopy(OPTIONS["lsq"]),
)
log, sched, ep, explorer = run
oracle, best = _oracle_for(run)
path, _ = _true_path(oracle, run)
phio = oracle.along(path)
rows = np.flatnonzero(log["phase"] == "explore")
hand = sched.hand
cfg = hand.configuration()
i = sched.active
idx = hand.finger_joint_indices(hand.finger_names[i])
m0 = None
q_ik0 = None
for j in range(0, len(rows), 50):
    k = rows[j]
    q = log["q"][k]
    cfg.update(q)
    pe = log["p_world_contact"][k][i]
    T = log["T_true"][k]
    pt = T[:3, :3] @ path[j] + T[:3, 3]
    me = float(cfg.manipulabilities(pe[None], np.array([i]))[0])
    mt = float(cfg.manipulabilities(pt[None], np.array([i]))[0])
    if m0 is None:
        m0 = (me, mt, phio[0])
    print(
        f"j={j:3d} est_c={me / m0[0]:.4f} true_c={mt / m0[1]:.4f} oracle={phio[j] / m0[2]:.4f} |pe-pt|={np.linalg.norm(pe - pt) * 1e3:.2f}mm q={np.round(q[idx], 3)}"
    )
print(explorer.history[0][0], m0)
