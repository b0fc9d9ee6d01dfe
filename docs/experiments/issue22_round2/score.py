import pickle
import sys

import numpy as np

import handctl.model.synthesis as S
from handctl.benchmarks.exp_demo import demo_setup
from handctl.benchmarks.harness import grasp_search, setup_hand
from handctl.planning.prediction import (
    FrictionNeed,
    HoldPredictor,
    joint_margin,
    travelled_contacts,
)
from handctl.run.scenarios import palm_axis


def score(
    hand,
    g,
    axis,
    mu=0.5,
    load=0.5,
    touch=0.1,
    th_touch=0.3,
    angles=np.deg2rad(np.linspace(0, 18, 7)),
):
    fingers = list(g.fingers)
    P, N, c = (
        np.asarray(g.p_world_contact),
        np.asarray(g.n_world_contact),
        np.asarray(g.center_world),
    )
    fn = FrictionNeed(iterations=7)
    needs = {}
    for x, fx in enumerate(fingers):
        rows = [k for k in range(4) if k != x]
        f = -(th_touch if fx == "th" else touch) * N[x]
        force = np.array([0, 0, -load]) + f
        mom = np.cross(P[x] - c, f)
        needs[fx] = fn(P[rows], N[rows], c, force, mom)
    hp = HoldPredictor(hand)
    T = np.eye(4)
    T[:3, 3] = c
    margins = {}
    for k, f in enumerate(fingers):
        tg = travelled_contacts(P[k], T, axis, angles)
        pr = hp.predict(f, g.q, P[k], tg)
        margins[f] = min(pr.worst_margin, joint_margin(hand, f, g.q))
    return needs, margins


setup = demo_setup()
hand = setup_hand(setup)
radius, fingers, params = grasp_search(hand, setup)
axis = palm_axis(hand, "x")
opts = []
for src in sys.argv[1:]:
    if src == "shipped":
        opts += [
            ("shipped", i, g)
            for i, g in enumerate(S.grasp_optima(hand, radius, fingers, params=params))
        ]
    else:
        for i, (q, c, _o) in enumerate(pickle.load(open(src, "rb"))):
            opts.append((src[-22:], i, S._grasp_from(hand, q, c, radius, fingers)))
for src, i, g in opts:
    needs, margins = score(hand, g, axis)
    print(
        f"{src} #{i} obj {g.objective:.2e} need "
        + " ".join(f"-{f}:{v:.2f}" for f, v in needs.items())
        + " | margin ±12° "
        + " ".join(f"{f}:{v:.3f}" for f, v in margins.items())
    )
