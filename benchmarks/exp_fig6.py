"""Paper Fig. 6: the ring finger explores the unknown surface (Algorithm 1).

``handctl experiment fig6 --out DIR [--seed S] [--estimator algorithm1|lsq]``

From the same start (grasp, release, relax R), the ring finger explores three times: with the
manipulability only, with the ½/½ superposition of manipulability and stability the paper argues
against, and with the paper's hierarchical switch at a stability threshold above the start's
(so it must pick the stability gradient). Plots: manipulability, average grasp stability,
σ_min of G and the combined value over the cycles, as in Fig. 6; ``summary.json`` with each run's
start and end values.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from handctl.benchmarks.harness import COUPLED_HELP, HANDS, Setup, build, hand_setup
from handctl.cliargs import run_dir, seed, standalone
from handctl.episode import Episode, run_folder, write_summary
from handctl.exploration import (
    ExplorationParams,
    ExplorationState,
    HierarchicalObjective,
    ManipulabilityObjective,
    SuperpositionObjective,
    SurfaceExplorer,
    manipulability_value,
    sigma_min_value,
    stability_value,
)
from handctl.scenarios import ExploreParams, ExploreSchedule

#: per-estimator gain η [m/s per unit gradient]: Algorithm 1's per-axis slopes overstate the
#: gradient (by 1/|u_x|, 1/|u_y|, then clipped at ∇max), the least-squares fit does not, so at
#: one common η it would move ~3x slower; each gets the η that makes the contact travel at
#: comparable speeds (measured: 5-8 mm over 4 s).
GAINS = {"algorithm1": 0.02, "lsq": 0.05}


def explore_run(
    seed, objective, estimator="algorithm1", setup=None, params=None, gain=None, max_cycles=None
):
    """One exploration from the Fig. 5 start; returns (log, schedule, episode, explorer)."""
    setup = setup or Setup()
    params = params or ExploreParams()
    n_max = max_cycles or ExplorationParams().max_cycles
    # the phase lasts long enough for N_max cycles at 5 ms
    params = dataclasses.replace(params, explore_time=max(params.explore_time, n_max * 0.005 + 0.5))
    # the start (grasp) is the same for every seed; the seed draws the sensor noise and the
    # random initial gradient, identically for every estimator and objective
    hand, _, plant, ctrl = build(setup, seed)
    eparams = ExplorationParams(gain=GAINS[estimator] if gain is None else gain, max_cycles=n_max)
    explorer = SurfaceExplorer(objective, eparams, estimator, np.random.default_rng(seed))
    schedule = ExploreSchedule(plant, hand, explorer, params)
    episode = Episode(plant, ctrl, schedule)
    log = episode.run(params.duration)
    return log, schedule, episode, explorer


def quality_series(log, schedule) -> dict[str, np.ndarray]:
    """Manipulability, stability and σ_min per exploration cycle, from the logged estimates."""
    hand = schedule.hand
    cfg = hand.configuration()
    m = log["phase"] == "explore"
    out = {"manipulability": [], "stability": [], "sigma_min": []}
    for q, p in zip(log["q"][m], log["p_world_contact"][m], strict=True):
        cfg.update(q)
        n = np.zeros_like(p)
        valid = np.all(np.isfinite(p), axis=1)
        state = ExplorationState(cfg, p, n, valid, schedule.active, schedule.next_passive)
        ok = valid[schedule.active]
        out["manipulability"].append(manipulability_value(state) if ok else np.nan)
        out["stability"].append(stability_value(state))
        out["sigma_min"].append(sigma_min_value(state))
    return {k: np.array(v) for k, v in out.items()}


def _rel(x):
    x = np.asarray(x, float)
    first = x[np.isfinite(x)][0]
    return x / first


def add_arguments(parser) -> None:
    """The options of ``handctl experiment fig6``."""
    parser.add_argument("--seed", type=seed, default=0, help="seed of the sensor noise")
    parser.add_argument("--out", type=run_dir, default="runs/fig6", help="run folder to write")
    parser.add_argument(
        "--hand", default="shadow", choices=HANDS, help="the hand, with its object (sim/scene.py)"
    )
    parser.add_argument(
        "--estimator",
        default="algorithm1",
        choices=sorted(GAINS),
        help="gradient estimator: Algorithm 1 as printed, or windowed least squares",
    )
    parser.add_argument("--coupled", action="store_true", help=COUPLED_HELP)


def run(argv: list[str] | None = None):
    """``handctl experiment fig6`` with the options ``argv``."""
    return main(standalone("handctl experiment fig6", __doc__, add_arguments).parse_args(argv))


def main(args):
    wall0 = time.perf_counter()
    runs = {
        "manipulability": ManipulabilityObjective(),
        "superposition": SuperpositionObjective(),
        "hierarchical": HierarchicalObjective(threshold=1.2, relative=True),
    }
    series, summary = {}, {"seed": args.seed, "hand": args.hand, "estimator": args.estimator}
    summary["runs"] = {}
    for name, objective in runs.items():
        log, schedule, episode, explorer = explore_run(
            args.seed, objective, args.estimator, hand_setup(args.hand, coupled=args.coupled)
        )
        q = quality_series(log, schedule)
        modes = [mode for _, mode in explorer.history]
        combined = 0.5 * _rel(q["manipulability"]) + 0.5 * _rel(q["stability"])
        series[name] = dict(q, combined=combined)
        summary["runs"][name] = {
            "cycles": explorer.cycles,
            "stop": explorer.reason or "time",
            "dropped": episode.dropped_at is not None,
            "contacts_lost": int(episode.controller.stats["lost_contacts"]),
            "manipulability_change": float(_rel(q["manipulability"])[-1] - 1),
            "stability_change": float(_rel(q["stability"])[-1] - 1),
            "combined_change": float(combined[-1] - 1),
            "modes": {m: modes.count(m) for m in set(modes)},
        }
        r = summary["runs"][name]
        print(
            f"{name:15s} cycles {r['cycles']:4d} ({r['stop']}), manipulability "
            f"{r['manipulability_change']:+.1%}, stability {r['stability_change']:+.1%}, "
            f"combined {r['combined_change']:+.1%}, modes {r['modes']}, "
            f"contacts lost {r['contacts_lost']}, dropped {r['dropped']}"
        )
    summary["wall_time_s"] = time.perf_counter() - wall0
    with run_folder(args.out) as folder:
        write_summary(folder, summary)
        np.savez_compressed(
            folder / "log.npz",
            **{f"{run_name}/{k}": v for run_name, s in series.items() for k, v in s.items()},
        )
        _plot(series, folder)
    print(f"-> {args.out}")
    return summary


def _plot(series, folder) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(4, 1, figsize=(7, 8), sharex=True)
    styles = {
        "manipulability": ("r-", "manipulability only"),
        "superposition": ("b:", "superposition ½/½"),
        "hierarchical": ("g--", "hierarchical (stability below threshold)"),
    }
    for name, s in series.items():
        style, label = styles[name]
        axes[0].plot(_rel(s["manipulability"]), style, label=label)
        axes[1].plot(_rel(s["stability"]), style)
        axes[2].plot(_rel(s["sigma_min"]), style)
        axes[3].plot(s["combined"], style)
    for ax, ylabel in zip(
        axes,
        (
            "manipulability\n(rel. to start)",
            "grasp stability\n(rel.)",
            "σ_min(G)\n(rel.)",
            "½/½ combined",
        ),
        strict=True,
    ):
        ax.set_ylabel(ylabel)
    axes[0].legend(fontsize=7)
    axes[-1].set_xlabel("control cycle of the exploration")
    fig.suptitle("Fig. 6: quality measures while the ring finger explores")
    fig.tight_layout()
    fig.savefig(folder / "fig6_quality.png", dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    run()
