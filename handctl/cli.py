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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="handctl", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    bench = sub.add_parser("bench", help="run a benchmark (kinematics, forces, sim, cycle)")
    bench.add_argument("name")
    bench.add_argument("--json", metavar="FILE", help="write the report to FILE")
    bench.set_defaults(func=_bench)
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
