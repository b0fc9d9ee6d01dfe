"""Paper Fig. 7: one cycle of the finger gait, every finger exploring in turn (R, M, F, T).

``handctl experiment fig7 --out DIR [--seed S] [--mount fingers-down|palm-down|palm-up]``

The paper's order S_none - S_R - S_none - S_M - S_none - S_F - S_none - S_T - S_none, one
rotation step per state. By default the hand hangs fingers down: palm down, the fore, middle and
ring fingers alone cannot hold the sphere while the thumb explores (S_T drops it; measured, see
README), hanging, the sphere rests in their fingertips' cup. Writes the demo's run folder
(Fig. 7a contact points in the object frame, 7b quality criteria per state, rotation).
"""

from __future__ import annotations

import numpy as np

from benchmarks.exp_demo import parser, run_demo
from benchmarks.harness import Setup
from handctl.gait import GaitParams

PAPER_ORDER = ("rf", "mf", "ff", "th")


def run(argv: list[str] | None = None) -> dict:
    ap = parser("handctl experiment fig7", __doc__)
    ap.set_defaults(order=",".join(PAPER_ORDER), mount="fingers-down", out="runs/fig7")
    args = ap.parse_args(argv)
    order = tuple(args.order.split(","))
    gp = GaitParams(order=order, step_angle=np.deg2rad(args.step))
    degrees = len(order) * args.step
    setup = Setup(
        shape=args.object,
        diameter=args.diameter,
        length=args.length,
        noise=args.noise,
        mount=args.mount,
    )
    s = run_demo(args.seed, degrees, setup, gp, args.out, True, args.video, args.viewer)
    modes = {x["finger"]: x["modes"] for x in s["explorations"]}
    print(
        f"one gait cycle {'-'.join(order)}: rotation {np.rad2deg(s['rotation_rad']):.1f} deg "
        f"of {degrees:.0f}, regrasps {s['regrasps']}, dropped {s['dropped']}, "
        f"gait {s['gait_end']}" + (f" ({s['gait_failure']})" if s["gait_failure"] else "")
    )
    for finger, m in modes.items():
        print(f"  {finger} explored: " + ", ".join(f"{k} {v} cycles" for k, v in sorted(m.items())))
    print(f"-> {args.out}")
    return s


if __name__ == "__main__":
    run()
