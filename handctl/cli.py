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
