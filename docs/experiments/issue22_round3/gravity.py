"""For the demo's grasp, the friction each three-finger group needs to carry the load, as a
function of the direction of gravity in the hand frame: which mount lets every group hold?"""

import sys

import numpy as np

import handctl.model.synthesis as S
from handctl.benchmarks.exp_demo import demo_setup
from handctl.benchmarks.harness import grasp_search, setup_hand
from handctl.planning.prediction import FrictionNeed

mount = sys.argv[1] if len(sys.argv) > 1 else "fingers-down"
setup = demo_setup(mount=mount)
hand = setup_hand(setup)
radius, fingers, params = grasp_search(hand, setup)
g = S.grasp_optima(hand, radius, fingers, params=params)[0]
P, N, c = np.asarray(g.p_world_contact), np.asarray(g.n_world_contact), np.asarray(g.center_world)
fingers = list(g.fingers)
fn = FrictionNeed(iterations=7)
R_wb = hand.T_world_base.rotation
print("normals (base frame):")
for f, n in zip(fingers, N, strict=True):
    print(f"  {f}: {np.round(R_wb.T @ n, 3)}")


def needs(down_world, load=0.5, touch=0.1, th_touch=0.3):
    out = {}
    for x, fx in enumerate(fingers):
        rows = [k for k in range(4) if k != x]
        f = -(th_touch if fx == "th" else touch) * N[x]
        force = load * down_world + f
        out[fx] = fn(P[rows], N[rows], c, force, np.cross(P[x] - c, f))
    return out


here = needs(np.array([0.0, 0.0, -1.0]))
print("gravity -z world (this mount): need without", {k: round(v, 2) for k, v in here.items()})
rng = np.random.default_rng(0)
dirs = rng.normal(size=(400, 3))
dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
best = []
for d in dirs:
    n = needs(d)
    best.append((max(n.values()), d, n))
best.sort(key=lambda b: b[0])
for worst, d, n in best[:5]:
    print(
        f"worst {worst:.2f} gravity(base) {np.round(R_wb.T @ d, 2)}",
        {k: round(v, 2) for k, v in n.items()},
    )
