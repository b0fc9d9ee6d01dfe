"""Paper Fig. 6: the ring finger explores the unknown surface (Algorithm 1).

``handctl experiment fig6 --out DIR [--seed S] [--estimator algorithm1|algorithm1-corrected|lsq]
[--trial-settings]``

From the same start (grasp, release, relax R), the ring finger explores three times: with the
manipulability only, with the ½/½ superposition of manipulability and stability the paper argues
against, and with the paper's hierarchical switch at a stability threshold above the start's
(so it must pick the stability gradient). Plots: manipulability, average grasp stability,
σ_min of G and the combined value over the cycles, as in Fig. 6, and, for the manipulability run,
the oracle's φ along the true path and φ*, the maximum of the start's basin on the true surface
(:mod:`handctl.benchmarks.oracle`); ``summary.json`` with each run's start and end values.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from handctl.benchmarks.harness import COUPLED_HELP, HANDS, Setup, build, hand_setup
from handctl.cli.args import run_dir, seed, standalone
from handctl.planning.exploration import (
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
from handctl.run.episode import Episode, run_folder, write_summary
from handctl.run.scenarios import ExploreParams, ExploreSchedule

#: per-estimator gain η [m/s per unit gradient]: Algorithm 1's per-axis slopes overstate the
#: gradient (by 1/|u_x|, 1/|u_y|, then clipped at ∇max), the least-squares fit does not, so at
#: one common η it would move ~3x slower; each gets the η that makes the contact travel at
#: comparable speeds (measured: 5-8 mm over 4 s). The corrected line 6 measures the slope along
#: the motion, as the fit does, and gets the fit's η.
GAINS = {"algorithm1": 0.02, "algorithm1-corrected": 0.05, "lsq": 0.05}


def explore_run(
    seed,
    objective,
    estimator="algorithm1",
    setup=None,
    params=None,
    gain=None,
    max_cycles=None,
    estimator_options=None,
    **exploration,
):
    """One exploration from the Fig. 5 start; returns (log, schedule, episode, explorer).

    exploration: further fields of :class:`ExplorationParams` (e.g. ``limit_aware=True``).
    """
    setup = setup or Setup()
    params = params or ExploreParams()
    n_max = max_cycles or ExplorationParams().max_cycles
    # the phase lasts long enough for N_max cycles at 5 ms
    params = dataclasses.replace(params, explore_time=max(params.explore_time, n_max * 0.005 + 1.0))
    # the start (grasp) is the same for every seed; the seed draws the sensor noise and the
    # random initial gradient, identically for every estimator and objective
    hand, _, plant, ctrl = build(setup, seed)
    eparams = ExplorationParams(
        gain=GAINS[estimator] if gain is None else gain, max_cycles=n_max, **exploration
    )
    explorer = SurfaceExplorer(
        objective, eparams, estimator, np.random.default_rng(seed), estimator_options
    )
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
        help="gradient estimator: Algorithm 1 as printed, with line 6 corrected, or windowed "
        "least squares",
    )
    parser.add_argument(
        "--trial-settings",
        action="store_true",
        help="run as `handctl experiment trials` does: its sliding force and the estimator's "
        "options there (default: the paper's 0.1 N and line 11)",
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
    kwargs = {}
    if args.trial_settings:
        from handctl.benchmarks.exp_trials import EXPLORE_FORCE, OPTIONS

        kwargs = dict(OPTIONS[args.estimator], params=ExploreParams(explore_force=EXPLORE_FORCE))
        summary["trial_settings"] = {k: str(v) for k, v in kwargs.items()}
    oracle_series = None
    for name, objective in runs.items():
        setup = hand_setup(args.hand, coupled=args.coupled)
        run = explore_run(args.seed, objective, args.estimator, setup, **kwargs)
        log, schedule, episode, explorer = run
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
        if name == "manipulability":
            oracle_series = _oracle_series(run)
            summary["runs"][name].update(
                phi_star_over_phi0=oracle_series["phi_star_over_phi0"],
                oracle_end_over_phi0=float(oracle_series["phi"][-1]),
                star_distance_mm=oracle_series["star_distance_mm"],
                star_edge=oracle_series["edge"],
            )
        r = summary["runs"][name]
        print(
            f"{name:15s} cycles {r['cycles']:4d} ({r['stop']}), manipulability "
            f"{r['manipulability_change']:+.1%}, stability {r['stability_change']:+.1%}, "
            f"combined {r['combined_change']:+.1%}, modes {r['modes']}, "
            f"contacts lost {r['contacts_lost']}, dropped {r['dropped']}"
        )
        if name == "manipulability":
            print(
                f"{'':15s} oracle: phi*/phi0 {r['phi_star_over_phi0']:.4f} "
                f"({r['star_distance_mm']:.1f} mm from the start, on the {r['star_edge']} edge), "
                f"phi_end/phi0 {r['oracle_end_over_phi0']:.4f} at the true contacts"
            )
    summary["wall_time_s"] = time.perf_counter() - wall0
    with run_folder(args.out) as folder:
        write_summary(folder, summary)
        np.savez_compressed(
            folder / "log.npz",
            **{f"{run_name}/{k}": v for run_name, s in series.items() for k, v in s.items()},
        )
        _plot(series, folder, oracle_series)
    print(f"-> {args.out}")
    return summary


def _oracle_series(run) -> dict:
    """The oracle's φ (true surface, the finger's IK) along the run's true path, and φ*."""
    from handctl.benchmarks.exp_trials import _oracle_for, _true_path

    oracle, best = _oracle_for(run)
    path, _ = _true_path(oracle, run)
    phi = oracle.along(path) / best["phi0"]
    return {
        "phi": phi,
        "phi_star_over_phi0": float(max(best["phi_star"] / best["phi0"], np.nanmax(phi))),
        "star_distance_mm": 1000 * best["distance_to_star_m"],
        "edge": best["edge"] or "none",
    }


def _plot(series, folder, oracle_series=None) -> None:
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
    if oracle_series is not None:
        axes[0].plot(
            oracle_series["phi"], "k-", lw=0.8, label="manipulability only, oracle (truth)"
        )
        axes[0].axhline(
            oracle_series["phi_star_over_phi0"], color="k", ls="-.", lw=1.0, label="φ* (oracle)"
        )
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
