"""The ``handctl`` command: ``demo``, ``experiment NAME``, ``bench NAME``, ``sweep``, ``replay``.

Every option is checked where it is parsed: a bad value ends the command with one line
``handctl: error: ...`` saying what is valid, and exit status 2. Quiet by default: results on
stdout, progress bars on stderr; ``-v`` logs what handctl does, ``-vv`` also the solvers' lines.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from handctl.cli.args import Parser, add_verbose, dir_path, file_path, integer, run_input, seed
from handctl.errors import HandctlError

PACKAGE = "handctl.benchmarks"  # the experiments and benchmarks (the folder benchmarks/)


def _registry():
    return importlib.import_module(PACKAGE)


def _module(kind: str, name: str):
    return importlib.import_module(f"{PACKAGE}.{kind}_{name}")


def _run_module(kind: str, name: str):
    def run(args: argparse.Namespace) -> int:
        _module(kind, name).main(args)
        return 0

    return run


def _add_named(sub, command: str, kind: str, names, selected: str | None, full: bool, help_):
    """``handctl experiment|bench NAME``: one subparser a name, its options only when needed
    (importing an experiment costs ~0.5 s; ``handctl bench --help`` lists the names only)."""
    p = sub.add_parser(
        command,
        help=help_,
        description=f"{help_[0].upper()}{help_[1:]}. 'handctl {command} NAME --help' lists the "
        "options of NAME.",
    )
    add_verbose(p)
    table = {name: _registry().summary(f"{kind}_{name}") for name in names}
    sub_names = p.add_subparsers(dest="name", metavar="NAME", required=True, parser_class=Parser)
    for name, line in table.items():
        np_ = sub_names.add_parser(name, help=line, description=line)
        add_verbose(np_)
        if full or name == selected:
            module = _module(kind, name)
            np_.description = module.__doc__
            module.add_arguments(np_)
        np_.set_defaults(func=_run_module(kind, name))


def _demo(args: argparse.Namespace) -> int:
    _module("exp", "demo").main(args)
    return 0


# -- sweep (handctl/run/sweep.py) ---------------------------------------------------------------


def _trial(text: str) -> str:
    from handctl.run import sweep

    try:
        sweep.resolve_trial(text)
    except HandctlError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def _sweep(args: argparse.Namespace) -> int:
    from handctl.run import sweep

    if args.list_grids:
        for name, conditions in sweep.GRIDS.items():
            print(f"{name}: {', '.join(conditions)}")
        return 0
    if args.out is None:
        raise HandctlError("handctl sweep needs --out DIR")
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
    from handctl.run.sweep import BACKENDS, DEFAULT_TRIAL, GRIDS

    p = sub.add_parser(
        "sweep",
        help="run a trial over a grid of conditions x seeds in parallel (resumable)",
        description="Run a trial over a grid of conditions x seeds; each finished trial is "
        "appended to DIR/results.jsonl at once, a rerun skips what is there. Writes "
        "DIR/summary.md, summary.json and success_rate.png.\n\n"
        "On an existing Ray cluster: RAY_ADDRESS=auto (or ray://HOST:10001) handctl sweep "
        "--backend ray --jobs -1 ...",
    )
    add_verbose(p)
    p.add_argument(
        "--out", type=dir_path, metavar="DIR", help="output folder (results.jsonl, summaries)"
    )
    p.add_argument("--grid", default="campaign", choices=tuple(GRIDS), help="condition grid")
    p.add_argument("--seeds", type=integer(1, 100000), default=20, help="seeds per condition")
    p.add_argument("--first-seed", type=seed, default=0, help="first seed")
    p.add_argument(
        "--jobs",
        type=integer(1, 1024, also=(-1,)),
        default=2,
        help="trials in parallel (-1: one per CPU, or all in flight on Ray)",
    )
    p.add_argument(
        "--backend",
        choices=BACKENDS,
        default="joblib",
        help="joblib: local processes; ray: ray.init() joins $RAY_ADDRESS or starts a local Ray",
    )
    p.add_argument(
        "--trial",
        type=_trial,
        default=DEFAULT_TRIAL,
        help="package.module:function(condition, seed)",
    )
    p.add_argument("--retry-errors", action="store_true", help="rerun trials that raised")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--list-grids", action="store_true", help="list the grids and exit")
    p.set_defaults(func=_sweep)


# -- end of sweep ------------------------------------------------------------------------------

# -- replay (handctl/run/replay.py)
# -----------------------------------------------------------------

#: the run folder ``handctl replay`` shows without RUN_DIR: the demo's
REPLAY_DEFAULT = "runs/demo"


def _replay(args: argparse.Namespace) -> int:
    from handctl.run import replay

    folder = args.run or REPLAY_DEFAULT
    if args.save is None:
        replay.view(folder)
        return 0
    path = replay.save(folder, args.save)
    print(f"wrote {path} (open it with: rerun {path})")
    return 0


def _add_replay_parser(sub) -> None:
    help_ = "watch a run folder in Rerun: the hand, object, contacts, forces in 3D and in time"
    p = sub.add_parser(
        "replay",
        help=help_,
        description=f"{help_[0].upper()}{help_[1:]}\n"
        "(help(handctl.run.replay) lists what is shown).\n\n"
        "Needs the optional extra handctl[viz]: pip install 'handctl[viz]'. Headless, write\n"
        "the recording with --save FILE.rrd and open it where there is a display:\n"
        "    rerun FILE.rrd",
    )
    add_verbose(p)
    p.add_argument(
        "run",
        nargs="?",
        type=run_input,
        metavar="RUN_DIR",
        help=f"a run folder of 'handctl demo' or 'handctl experiment NAME' "
        f"(default: {REPLAY_DEFAULT})",
    )
    p.add_argument(
        "--save",
        type=file_path,
        metavar="FILE.rrd",
        help="write the recording to this file instead of opening the viewer",
    )
    p.set_defaults(func=_replay)


# -- end of replay -----------------------------------------------------------------------------


def _selected(argv: list[str], command: str) -> str | None:
    """The NAME of ``handctl [-v] COMMAND NAME ...`` in argv, if COMMAND is the command."""
    words = [w for w in argv if not w.startswith("-")]
    return words[1] if len(words) >= 2 and words[0] == command else None


def build_parser(argv: list[str] | None = None, full: bool = False) -> Parser:
    """The parser of ``handctl``; ``full``: with the options of every experiment and benchmark
    (else only those of the one ``argv`` names)."""
    argv = [] if argv is None else list(argv)
    registry = _registry()
    parser = Parser(prog="handctl", description=__doc__)
    from handctl import __version__

    parser.add_argument("--version", action="version", version=f"handctl {__version__}")
    add_verbose(parser, default=0)
    sub = parser.add_subparsers(
        dest="command", metavar="COMMAND", required=True, parser_class=Parser
    )
    words = [w for w in argv if not w.startswith("-")]
    demo_help = "the whole finger gait: continuous rotation with every finger exploring"
    demo = sub.add_parser("demo", help=demo_help, description=demo_help)
    add_verbose(demo)
    if full or words[:1] == ["demo"]:
        module = _module("exp", "demo")
        demo.description = module.__doc__
        module.add_arguments(demo)
    demo.set_defaults(func=_demo)
    _add_named(
        sub,
        "experiment",
        "exp",
        registry.EXPERIMENTS,
        _selected(argv, "experiment"),
        full,
        "reproduce a figure or study of the paper",
    )
    _add_named(
        sub,
        "bench",
        "bench",
        registry.BENCHMARKS,
        _selected(argv, "bench"),
        full,
        "time a part of the stack (JSON report with --json FILE)",
    )
    _add_sweep_parser(sub)  # handctl/run/sweep.py
    _add_replay_parser(sub)  # handctl/run/replay.py
    return parser


def configure_logging(verbose: int) -> None:
    """handctl's log on stderr: warnings only (0), info (1) or debug (2+)."""
    level = logging.WARNING if verbose <= 0 else logging.INFO if verbose == 1 else logging.DEBUG
    logger = logging.getLogger("handctl")
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("handctl: %(levelname)s: %(message)s"))
    logger.handlers[:] = [handler]
    logger.setLevel(level)
    logger.propagate = False
    # matplotlib's one-off notice on a new machine ("building the font cache") is not a problem
    logging.getLogger("matplotlib.font_manager").setLevel(level if verbose else logging.ERROR)


def main(argv: list[str] | None = None) -> int:
    """Run ``handctl`` with ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        args = build_parser(argv).parse_args(argv)
    except SystemExit as exc:  # --help (0) or a bad value (2, the message is printed)
        return int(exc.code or 0)
    configure_logging(getattr(args, "verbose", 0))
    try:
        return int(args.func(args))
    except HandctlError as exc:
        print(f"handctl: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("handctl: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
