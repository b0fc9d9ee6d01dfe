"""The random-start study of section V-b: N random initial gradients, Algorithm 1 vs the faster one.

``handctl experiment trials --n 50 --seed S --out DIR [--jobs 2] [--hand shadow|allegro]``

Each trial: the Fig. 5 start (grasp, release, relax R), then the ring finger maximises its
manipulability. Seed ``S + k`` draws trial k's random initial gradient (line 2 of Algorithm 1)
and its sensor noise, the same for both estimators. Per estimator, ``summary.json`` holds:

- ``success``: trials whose objective ends ≥ 10 % above its start, converged (stopped by ε, or
  its last 20 % of cycles changed it by less than 2 % of the start), and did not drop;
- ``median_cycles_to_95``: cycles until the improvement first reaches 95 % of the final one
  (on a 10-cycle moving average of φ);
- the final objective's spread (median, IQR, min, max of φ_end/φ_0), contacts lost, drops.
"""

from __future__ import annotations

import time

import numpy as np

from handctl.benchmarks.exp_fig6 import GAINS, explore_run
from handctl.benchmarks.harness import HANDS, hand_setup
from handctl.cliargs import integer, run_dir, seed, standalone
from handctl.episode import run_folder, write_summary
from handctl.exploration import ExplorationParams, ManipulabilityObjective

ESTIMATORS = ("algorithm1", "lsq")


def trial(seed: int, estimator: str, max_cycles: int | None = None, hand: str = "shadow") -> dict:
    """One exploration trial; the figures of one row of the study."""
    log, schedule, episode, explorer = explore_run(
        seed, ManipulabilityObjective(), estimator, hand_setup(hand), max_cycles=max_cycles
    )
    phi = np.array([v for v, _ in explorer.history])
    rel = phi / phi[0]
    smooth = np.convolve(rel, np.ones(10) / 10, mode="valid")
    gain = smooth[-1] - smooth[0]
    reached = np.flatnonzero(smooth - smooth[0] >= 0.95 * gain) if gain > 0 else []
    tail = smooth[int(0.8 * len(smooth)) :]
    plateau = bool(len(tail) and tail.max() - tail.min() < 0.02)
    converged = explorer.reason == "converged" or plateau
    dropped = episode.dropped_at is not None
    return {
        "seed": seed,
        "estimator": estimator,
        "final_ratio": float(smooth[-1]),
        "cycles": explorer.cycles,
        "stop": explorer.reason or "time",
        "converged": converged,
        "cycles_to_95": int(reached[0]) if len(reached) else None,
        "dropped": dropped,
        "contacts_lost": int(episode.controller.stats["lost_contacts"]),
        "success": bool(smooth[-1] >= 1.10 and converged and not dropped),
    }


def _trial_args(args):
    return trial(*args)


def aggregate(rows: list[dict]) -> dict:
    ratios = np.array([r["final_ratio"] for r in rows])
    c95 = [r["cycles_to_95"] for r in rows if r["cycles_to_95"] is not None]
    return {
        "trials": len(rows),
        "success": int(sum(r["success"] for r in rows)),
        "success_rate": float(np.mean([r["success"] for r in rows])),
        "median_cycles_to_95": float(np.median(c95)) if c95 else None,
        "final_ratio_median": float(np.median(ratios)),
        "final_ratio_iqr": float(np.subtract(*np.percentile(ratios, [75, 25]))),
        "final_ratio_min": float(ratios.min()),
        "final_ratio_max": float(ratios.max()),
        "converged": int(sum(r["converged"] for r in rows)),
        "stopped_by_epsilon": int(sum(r["stop"] == "converged" for r in rows)),
        "dropped": int(sum(r["dropped"] for r in rows)),
        "contacts_lost_total": int(sum(r["contacts_lost"] for r in rows)),
        "gain_m_per_s": GAINS[rows[0]["estimator"]],
    }


def add_arguments(parser) -> None:
    """The options of ``handctl experiment trials``."""
    parser.add_argument(
        "--n", type=integer(1, 10000), default=50, help="random starts per estimator"
    )
    parser.add_argument("--seed", type=seed, default=0, help="first seed (one per start)")
    parser.add_argument("--out", type=run_dir, default="runs/trials", help="run folder to write")
    parser.add_argument(
        "--hand", default="shadow", choices=HANDS, help="the hand, with its object (sim/scene.py)"
    )
    parser.add_argument(
        "--jobs", type=integer(1, 256), default=2, help="parallel processes (1: in this one)"
    )
    parser.add_argument(
        "--max-cycles",
        type=integer(1, 100000),
        default=None,
        help="N_max of Algorithm 1 [control cycles of 5 ms] (default: ExplorationParams')",
    )


def run(argv: list[str] | None = None):
    """``handctl experiment trials`` with the options ``argv``."""
    return main(standalone("handctl experiment trials", __doc__, add_arguments).parse_args(argv))


def main(args):
    wall0 = time.perf_counter()
    jobs = [
        (args.seed + k, e, args.max_cycles, args.hand) for e in ESTIMATORS for k in range(args.n)
    ]
    if args.jobs > 1:
        from joblib import Parallel, delayed

        rows = Parallel(n_jobs=args.jobs)(delayed(_trial_args)(j) for j in jobs)
    else:
        rows = [_trial_args(j) for j in jobs]
    estimators = {e: aggregate([r for r in rows if r["estimator"] == e]) for e in ESTIMATORS}
    a, b = estimators["algorithm1"], estimators["lsq"]
    ratio = None
    if a["median_cycles_to_95"] and b["median_cycles_to_95"]:
        ratio = b["median_cycles_to_95"] / a["median_cycles_to_95"]
    summary = {
        "n": args.n,
        "seed": args.seed,
        "hand": args.hand,
        "objective": "manipulability of the ring finger",
        "max_cycles": args.max_cycles or ExplorationParams().max_cycles,
        "estimators": estimators,
        "ratio_cycles_to_95_lsq_over_algorithm1": ratio,
        "wall_time_s": time.perf_counter() - wall0,
        "trials": rows,
    }
    with run_folder(args.out) as folder:
        write_summary(folder, summary)
    for name, s in estimators.items():
        print(
            f"{name:10s} success {s['success']}/{s['trials']}, median cycles to 95 % "
            f"{s['median_cycles_to_95']}, final φ/φ0 median {s['final_ratio_median']:.3f} "
            f"(IQR {s['final_ratio_iqr']:.3f}, min {s['final_ratio_min']:.3f}), "
            f"drops {s['dropped']}, contacts lost {s['contacts_lost_total']}"
        )
    if ratio is not None:
        print(f"cycles to 95 %: lsq / algorithm1 = {ratio:.2f}")
    print(f"-> {args.out}")
    return summary


if __name__ == "__main__":
    run()
