"""Issue 25's tuning loop: ``run_fig5`` (what ``fig5_trial`` runs) on one campaign condition
over a seed range, with fields of ``FIG5_CONTROL``'s SlipParams / ControlParams changed.

    python docs/experiments/issue25/run.py mass_200g 0-19 --slip '{"f_limit": 5.0}'

``FIG5_CONTROL`` is the checkout's: the tuning table's rows changed the one issue 16 left, which
issue 25 keeps as the default (its changes are options: ``FIG5_CONTROL_GRIP_5N``, ...).
"""

import argparse
import dataclasses
import json

import numpy as np

from handctl.benchmarks.exp_fig5 import run_fig5
from handctl.benchmarks.harness import FIG5_CONTROL
from handctl.benchmarks.trials import SUCCESS_FRACTION, setup_of
from handctl.run.scenarios import Fig5Params
from handctl.run.sweep import CONDITIONS

parser = argparse.ArgumentParser()
parser.add_argument("condition")
parser.add_argument("seeds", help="FIRST-LAST")
parser.add_argument("--slip", default="{}", help="SlipParams fields (JSON)")
parser.add_argument("--control", default="{}", help="ControlParams fields (JSON)")
parser.add_argument("--closing", default="{}", help="ClosingParams fields (JSON)")
parser.add_argument("--setup", default="{}", help="Setup fields (JSON)")
args = parser.parse_args()
first, last = map(int, args.seeds.split("-"))
slip = dataclasses.replace(FIG5_CONTROL.slip, **json.loads(args.slip))
control = dataclasses.replace(FIG5_CONTROL, slip=slip, **json.loads(args.control))
setup = setup_of(CONDITIONS[args.condition])
closing = dataclasses.replace(setup.closing, **json.loads(args.closing))
setup = dataclasses.replace(setup, control=control, closing=closing, **json.loads(args.setup))
held = 0
for seed in range(first, last + 1):
    s = run_fig5(seed, setup, Fig5Params(angle=np.deg2rad(5.0)))
    ok = (not s["dropped"]) and s["rotation_rad"] >= SUCCESS_FRACTION * s["angle_rad"]
    held += ok
    turn = s["rotation_rad"] / s["angle_rad"]
    at = f" at={s['dropped_at_s']:.2f}s" if s["dropped"] else ""
    print(
        f"seed {seed}: ok={ok} dropped={s['dropped']}{at} turn={turn:.2f} slip={s['slip_cycles']}"
    )
print(
    f"{args.condition} {held}/{last - first + 1} slip={args.slip} control={args.control}"
    f" closing={args.closing}"
)
