"""The shipped grasp table (``handctl/data/grasps.json``): the initial grasps of the experiments.

The grasp search (:func:`handctl.model.synthesis.grasp_optima`: SLSQP from seeded random starts) has
many local optima, and which one a start ends in depends on the floating-point order of the
machine: measured on one machine, the native OpenBLAS kernel and ``OPENBLAS_CORETYPE=Prescott``
found eleven optima each from the same twelve starts of the 5 cm sphere, no two alike. Every
figure starts from its grasp, so the grasps the shipped hands' experiments use are searched
once, here, and shipped: each entry holds the chosen grasp and every local optimum the search
found (``handctl experiment fig5 --grasp-optimum K`` starts from the K-th), and the versions and
BLAS kernel it was made with.

``python -m handctl.benchmarks.grasp_table [--out FILE] [--jobs N]`` searches every grasp the
experiments ask for (:func:`searches`) and writes the table; entries already in ``FILE`` are
kept unless ``--redo``. ``tests/test_synthesis.py`` checks that every experiment's grasp is in
the shipped table and that each is a feasible local optimum on the machine running the test.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from handctl.benchmarks.harness import Setup, grasp_search, hand_setup, setup_hand
from handctl.errors import ExperimentError
from handctl.model.synthesis import _GraspProblem, grasp_optima, grasp_search_key

TABLE = Path(__file__).resolve().parent.parent / "handctl" / "data" / "grasps.json"


def setups() -> dict[str, Setup]:
    """Every distinct Setup an experiment, a grid condition or the demo builds, by a name."""
    from handctl.benchmarks.exp_demo import demo_setup
    from handctl.benchmarks.trials import gait_support_setup, setup_of
    from handctl.run.sweep import CONDITIONS
    from handctl.sim.scene import SIM_HANDS

    out: dict[str, Setup] = {}
    for hand in SIM_HANDS:
        out[f"{hand}/fig5"] = hand_setup(hand)
        out[f"{hand}/demo"] = demo_setup(hand=hand)
        for mount in ("palm-down", "fingers-down", "palm-up"):
            out[f"{hand}/demo/{mount}"] = demo_setup(hand=hand, mount=mount)
    out["shadow/fig5/coupled"] = hand_setup("shadow", coupled=True)
    out["shadow/demo/coupled"] = demo_setup(coupled=True)
    support = gait_support_setup()  # the option of issue 22's fourth round
    out["shadow/demo/support"] = support
    for name, condition in CONDITIONS.items():
        gait = "degrees" in condition and name.startswith("gait")
        base = demo_setup() if gait else Setup()
        out[f"shadow/{name}"] = setup_of(condition, base)
        if gait and not condition.get("coupled"):
            out[f"shadow/{name}/support"] = setup_of(condition, support)
    return out


def search_of(setup: Setup) -> tuple:
    """(hand, radius, fingers, params) of the search :func:`harness.initial_grasp` runs."""
    hand = setup_hand(setup)
    return (hand, *grasp_search(hand, setup))


def searches() -> dict[str, tuple[list[str], tuple]]:
    """Search name -> (the setups that use it, its arguments), one entry per distinct search."""
    out: dict[str, tuple[list[str], tuple]] = {}
    for name, setup in setups().items():
        args = search_of(setup)
        key = grasp_search_key(*args)
        if key in out:
            out[key][0].append(name)
        else:
            out[key] = ([name], args)
    return out


def made_with() -> dict:
    """The versions and BLAS kernel a table entry was searched with."""
    from handctl.run.provenance import numerical_stack

    return numerical_stack()


#: the largest constraint violation [m] of a shipped optimum (the search accepts
#: ``feasibility_tol``; ``tests/test_synthesis.py`` checks this on every machine)
SHIPPED_FEASIBILITY = 1e-9


def entry(names: list[str], args: tuple) -> dict:
    hand, radius, fingers, params = args
    optima = grasp_optima(hand, radius, fingers, params=params)
    problem = _GraspProblem(hand, radius, fingers, None, params)
    feasible = [
        g
        for g in optima[1:]
        if problem.violation(problem.pack(g.q, g.center_world)) < SHIPPED_FEASIBILITY
    ]
    optima = optima[:1] + feasible  # the chosen one first, whatever it is (the test checks it)
    fields = {}
    if params.support:  # not in the params' repr (searches named before it existed keep names)
        fields = {"support": list(params.support), "support_margin": params.support_margin}
    return {
        "used_by": names,
        "hand": hand.name,
        "coupled": bool(hand.coupled),
        "radius": radius,
        "fingers": list(fingers),
        "params": repr(params),
        **fields,
        "q": optima[0].q.tolist(),
        "c": optima[0].center_world.tolist(),
        "optima": [
            {
                "q": g.q.tolist(),
                "c": g.center_world.tolist(),
                "objective": g.objective,
                "limit_margin": g.limit_margin,
            }
            for g in optima
        ],
        "made_with": made_with(),
    }


def _entry_job(key, names, args):
    return key, entry(names, args)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m handctl.benchmarks.grasp_table")
    ap.add_argument("--out", type=Path, default=TABLE, help="the table [json]")
    ap.add_argument("--jobs", type=int, default=1, help="searches run in parallel")
    ap.add_argument("--redo", action="store_true", help="search again entries already there")
    ap.add_argument("--list", action="store_true", help="list the searches and exit")
    args = ap.parse_args(argv)
    todo = searches()
    if args.list:
        for key, (names, _) in todo.items():
            print(key, ", ".join(names))
        return 0
    table = {"version": 1, "grasps": {}}
    if args.out.is_file():
        table = json.loads(args.out.read_text())
    pending = [(k, n, a) for k, (n, a) in todo.items() if args.redo or k not in table["grasps"]]
    for key, entry_kept in table["grasps"].items():  # names of the setups of entries kept
        # (an entry no setup searches any more stays, for runs that ask for its search)
        entry_kept["used_by"] = todo[key][0] if key in todo else []
    from joblib import Parallel, delayed

    def write() -> None:
        tmp = args.out.with_name(args.out.name + ".tmp")
        tmp.write_text(json.dumps(table, indent=1) + "\n")
        tmp.replace(args.out)

    write()  # the kept entries' names, even with nothing to search
    for key, value in Parallel(n_jobs=args.jobs, return_as="generator_unordered")(
        delayed(_entry_job)(k, n, a) for k, n, a in pending
    ):
        table["grasps"][key] = value
        write()
        print(f"{key}: {len(value['optima'])} optima ({', '.join(value['used_by'])})", flush=True)
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except ExperimentError as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)
