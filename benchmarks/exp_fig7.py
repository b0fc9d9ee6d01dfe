"""Paper Fig. 7: one cycle of the finger gait, every finger exploring in turn (R, M, F, T).

``handctl experiment fig7 --out DIR [--seed S] [--mount fingers-down|palm-down|palm-up]``

The paper's order S_none - S_R - S_none - S_M - S_none - S_F - S_none - S_T - S_none, with
the demo's defaults (the hand hanging fingers down, the gait's guard and anticipating
objective; F, M and R hold the sphere still while the thumb explores): one visit of each state.
Writes the demo's run folder (Fig. 7a contact points in the object frame, 7b quality criteria
per state, 7c rotation, 7d joint margins per regrasp).
"""

from __future__ import annotations

import numpy as np

from handctl.benchmarks.exp_demo import add_arguments as add_demo_arguments
from handctl.benchmarks.exp_demo import run_demo, setup_of
from handctl.cli.args import standalone

PAPER_ORDER = ("rf", "mf", "ff", "th")


def add_arguments(ap) -> None:
    """The demo's options, with the paper's order and runs/fig7 by default."""
    # one visit of each state ends the run: no --degrees
    add_demo_arguments(ap, order=PAPER_ORDER, out="runs/fig7", degrees=False)


def run(argv: list[str] | None = None) -> dict:
    """``handctl experiment fig7`` with the options ``argv``."""
    return main(standalone("handctl experiment fig7", __doc__, add_arguments).parse_args(argv))


def main(args) -> dict:
    setup, gp = setup_of(args)
    order = gp.order
    degrees = 360.0  # the cycle ends the run, not a rotation goal
    s = run_demo(
        args.seed, degrees, setup, gp, args.out, True, args.video, args.viewer, turns=len(order)
    )
    if args.rerun:
        from handctl.run.replay import save_into

        save_into(args.out)
    modes = {x["finger"]: x["modes"] for x in s["explorations"]}
    print(
        f"one gait cycle {'-'.join(order)}: rotation {np.rad2deg(s['rotation_rad']):.1f} deg, "
        f"regrasps {s['regrasps']}, dropped {s['dropped']}, "
        f"gait {s['gait_end']}" + (f" ({s['gait_failure']})" if s["gait_failure"] else "")
    )
    for finger, m in modes.items():
        print(f"  {finger} explored: " + ", ".join(f"{k} {v} cycles" for k, v in sorted(m.items())))
    print(f"-> {args.out}")
    return s


if __name__ == "__main__":
    run()
