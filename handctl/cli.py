"""The ``handctl`` command: ``bench``, ``experiment``, ``demo``, ``sweep``."""

from __future__ import annotations

import argparse
import importlib
import sys

from handctl.errors import HandctlError


def _bench(args: argparse.Namespace, rest: list[str]) -> int:
    from benchmarks import BENCHMARKS

    if args.name not in BENCHMARKS:
        raise HandctlError(f"unknown benchmark {args.name!r}; valid: {', '.join(BENCHMARKS)}")
    module = importlib.import_module(f"benchmarks.bench_{args.name}")
    argv = list(rest)
    if args.json:
        argv += ["--json", args.json]
    module.run(argv)
    return 0


def _experiment(args: argparse.Namespace, rest: list[str]) -> int:
    from benchmarks import EXPERIMENTS

    if args.name not in EXPERIMENTS:
        raise HandctlError(f"unknown experiment {args.name!r}; valid: {', '.join(EXPERIMENTS)}")
    importlib.import_module(f"benchmarks.exp_{args.name}").run(list(rest))
    return 0


def _demo(args: argparse.Namespace, rest: list[str]) -> int:
    importlib.import_module("benchmarks.exp_demo").run(list(rest))
    return 0


# -- sweep (handctl/sweep.py) ---------------------------------------------------------------


def _sweep(args: argparse.Namespace, rest: list[str]) -> int:
    from handctl import sweep

    if rest:
        raise HandctlError(f"handctl sweep: unknown arguments {' '.join(rest)}")
    if args.list_grids:
        for name, conditions in sweep.GRIDS.items():
            print(f"{name}: {', '.join(conditions)}")
        return 0
    if args.out is None:
        raise HandctlError("handctl sweep needs --out DIR")
    if args.seeds < 1 or args.first_seed < 0:
        raise HandctlError("--seeds must be >= 1 and --first-seed >= 0")
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    summary = sweep.run_sweep(
        args.trial,
        sweep.grid(args.grid),
        list(seeds),
        args.out,
        n_jobs=args.jobs,
        backend=args.backend,
        retry_errors=args.retry_errors,
        progress=not args.no_progress,
    )
    return 0 if summary["total"]["missing"] == 0 else 1


def _add_sweep_parser(sub) -> None:
    from handctl.sweep import BACKENDS, DEFAULT_TRIAL

    p = sub.add_parser(
        "sweep",
        help="run a trial over a grid of conditions x seeds in parallel (resumable)",
        description="Run a trial over a grid of conditions x seeds; each finished trial is "
        "appended to DIR/results.jsonl at once, a rerun skips what is there. Writes "
        "DIR/summary.md, summary.json and success_rate.png.",
    )
    p.add_argument("--out", metavar="DIR", help="output folder (results.jsonl, summaries)")
    p.add_argument("--grid", default="campaign", help="condition grid (see --list-grids)")
    p.add_argument("--seeds", type=int, default=20, help="seeds per condition (default 20)")
    p.add_argument("--first-seed", type=int, default=0, help="first seed (default 0)")
    p.add_argument("--jobs", type=int, default=2, help="parallel trials (-1: one per CPU)")
    p.add_argument("--backend", choices=BACKENDS, default="joblib")
    p.add_argument("--trial", default=DEFAULT_TRIAL, help="module:function (condition, seed)")
    p.add_argument("--retry-errors", action="store_true", help="rerun trials that raised")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--list-grids", action="store_true", help="list the grids and exit")
    p.set_defaults(func=_sweep)


# -- end of sweep ------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="handctl", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    bench = sub.add_parser("bench", help="run a benchmark (kinematics, forces, sim, cycle)")
    bench.add_argument("name")
    bench.add_argument("--json", metavar="FILE", help="write the report to FILE")
    bench.set_defaults(func=_bench)
    experiment = sub.add_parser(
        "experiment", help="reproduce a figure of the paper (fig5, fig6, trials, fig7)"
    )
    experiment.add_argument("name")
    experiment.set_defaults(func=_experiment)
    demo = sub.add_parser(
        "demo", help="the whole finger gait: continuous rotation with every finger exploring"
    )
    demo.set_defaults(func=_demo)
    _add_sweep_parser(sub)  # handctl/sweep.py
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args, rest = parser.parse_known_args(argv)
    try:
        return args.func(args, rest)
    except HandctlError as exc:
        print(f"handctl: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
