"""Margin against the grasp: Fig. 5 and the demo from every local optimum of the grasp search.

The initial grasp is one of many local optima of its search (:func:`handctl.model.synthesis.
grasp_optima`), and which one a search returns hinges on the machine's round-off
(:mod:`handctl.benchmarks.grasp_table`). A controller that holds from one and drops from another
has no margin. This experiment runs Fig. 5 (``--seeds`` seeds each) and the finger gait
(``--demo-degrees``, the demo's default seed) from every optimum of the searches of the Fig. 5
setup and of the demo's setup, and Fig. 5 from ``--perturbations`` perturbed copies of the
chosen grasp (its joints moved by ``--sigma`` and projected back onto the sphere). Prints a line
a grasp and writes ``summary.json`` with every run.
"""

from __future__ import annotations

import numpy as np

from handctl.benchmarks.harness import HANDS, hand_setup
from handctl.cli.args import integer, number, run_dir, seed, standalone
from handctl.run.episode import run_folder, write_summary

#: Fig. 5's figures in the paper (position, orientation error max) [m], [rad]
PAPER = (0.001, 0.01)


def add_arguments(parser) -> None:
    parser.add_argument("--out", type=run_dir, default="runs/grasps", help="run folder")
    parser.add_argument("--hand", default="shadow", choices=HANDS, help="the hand")
    parser.add_argument("--seed", type=seed, default=0, help="first seed of Fig. 5's runs")
    parser.add_argument("--seeds", type=integer(1, 100), default=5, help="Fig. 5 seeds a grasp")
    parser.add_argument(
        "--perturbations",
        type=integer(0, 100),
        default=5,
        help="perturbed copies of the chosen Fig. 5 grasp (one Fig. 5 seed each)",
    )
    parser.add_argument(
        "--sigma",
        type=number(0.0, 0.5, "rad"),
        default=0.05,
        help="size of a perturbation: Gaussian noise on each grasping joint [rad]",
    )
    parser.add_argument(
        "--demo-degrees",
        type=number(0.0, 3600.0, "deg"),
        default=45.0,
        help="the demo's goal from each of its search's optima [deg] (0: no demo runs)",
    )
    parser.add_argument(
        "--jobs", type=integer(-1, 64), default=1, help="runs in parallel (-1: one per CPU)"
    )


def run(argv: list[str] | None = None):
    """``handctl experiment grasps`` with the options ``argv``."""
    return main(standalone("handctl experiment grasps", __doc__, add_arguments).parse_args(argv))


def _fig5_run(hand: str, optimum: int | None, sigma: float, seed_: int) -> dict:
    from handctl.benchmarks.exp_fig5 import run_fig5

    setup = hand_setup(hand, grasp_optimum=optimum, grasp_perturbation=sigma)
    s = run_fig5(seed_, setup)
    within = (
        not s["dropped"]
        and s["position_error_max_m"] < PAPER[0]
        and s["orientation_error_max_rad"] < PAPER[1]
    )
    return {
        "kind": "fig5",
        "optimum": optimum,
        "perturbation_rad": sigma,
        "seed": seed_,
        "within_paper": bool(within),
        **{
            k: s[k]
            for k in (
                "position_error_max_m",
                "orientation_error_max_rad",
                "dropped",
                "contacts_lost",
                "rotation_rad",
            )
        },
        "limit_margin": s["grasp"]["limit_margin"],
    }


def _demo_run(hand: str, optimum: int, degrees: float) -> dict:
    from handctl.benchmarks.exp_demo import demo_setup, run_demo

    s = run_demo(0, degrees, demo_setup(hand=hand, grasp_optimum=optimum))
    return {
        "kind": "demo",
        "optimum": optimum,
        "seed": 0,
        "goal_deg": degrees,
        "rotation_deg": float(np.rad2deg(s["rotation_rad"])),
        "regrasps": s["regrasps"],
        "dropped": s["dropped"],
        "gait_end": s.get("gait_end"),
        "limit_margin": s["grasp"]["limit_margin"],
    }


def _optima_count(setup) -> int:
    from handctl.benchmarks.grasp_table import search_of
    from handctl.model.synthesis import grasp_optima

    hand, radius, fingers, params = search_of(setup)
    return len(grasp_optima(hand, radius, fingers, params=params))


def main(args):
    from joblib import Parallel, delayed

    from handctl.benchmarks.exp_demo import demo_setup

    n_fig5 = _optima_count(hand_setup(args.hand))
    jobs = [
        delayed(_fig5_run)(args.hand, k, 0.0, args.seed + i)
        for k in range(n_fig5)
        for i in range(args.seeds)
    ]
    jobs += [
        delayed(_fig5_run)(args.hand, None, args.sigma, args.seed + i)
        for i in range(args.perturbations)
    ]
    n_demo = 0
    if args.demo_degrees > 0:
        n_demo = _optima_count(demo_setup(hand=args.hand))
        jobs += [delayed(_demo_run)(args.hand, k, args.demo_degrees) for k in range(n_demo)]
    rows = list(Parallel(n_jobs=args.jobs)(jobs))
    fig5 = [r for r in rows if r["kind"] == "fig5"]
    for k in range(n_fig5):
        _print_fig5(f"fig5 optimum {k}", [r for r in fig5 if r["optimum"] == k])
    if args.perturbations:
        _print_fig5(
            f"fig5 perturbed ({args.sigma} rad)", [r for r in fig5 if r["perturbation_rad"] > 0]
        )
    for r in (r for r in rows if r["kind"] == "demo"):
        print(
            f"demo optimum {r['optimum']} (margin {r['limit_margin']:.3f}): "
            f"{r['rotation_deg']:.1f} deg of {r['goal_deg']:.0f} in {r['regrasps']} regrasps, "
            f"dropped {r['dropped']}, {r['gait_end']}"
        )
    summary = {
        "hand": args.hand,
        "fig5_optima": n_fig5,
        "demo_optima": n_demo,
        "fig5_within_paper": sum(r["within_paper"] for r in fig5),
        "fig5_runs": len(fig5),
        "demo_drops": sum(r["dropped"] for r in rows if r["kind"] == "demo"),
        "runs": rows,
    }
    with run_folder(args.out) as folder:
        write_summary(folder, summary)
    print(
        f"Fig. 5 within the paper's figures in {summary['fig5_within_paper']}/{len(fig5)} runs; "
        f"demo drops {summary['demo_drops']}/{n_demo} -> {args.out}"
    )
    return summary


def _print_fig5(label: str, rows: list[dict]) -> None:
    if not rows:
        return
    pos = np.array([r["position_error_max_m"] for r in rows]) * 1e3
    rot = np.array([r["orientation_error_max_rad"] for r in rows])
    print(
        f"{label} (margin {min(r['limit_margin'] for r in rows):.3f}): within the paper "
        f"{sum(r['within_paper'] for r in rows)}/{len(rows)}, position max worst "
        f"{pos.max():.3f} mm, orientation max median {np.median(rot):.4f} worst {rot.max():.4f} "
        f"rad, drops {sum(r['dropped'] for r in rows)}"
    )


if __name__ == "__main__":
    run()
