"""The pieces the ``handctl`` command's parsers are made of: a parser whose errors read
``handctl: error: ...`` (exit status 2, no traceback), and value types that check a value where it
is parsed and say what is valid.

Every option of every command is declared with one of these types (or ``choices``), so a value
that passes the parser is one the experiment accepts; ``tests/test_cli.py`` checks that on every
option, with hypothesis.
"""

from __future__ import annotations

import argparse
import math
import os
import sys

#: largest seed the commands accept (numpy, MuJoCo and the sweep records all take it)
MAX_SEED = 2**31 - 1


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line ``handctl: error: <command>: <what>``, exit 2.

    Help shows each option's default (``(default: ...)``); units are in the help text, in brackets.
    """

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)

    def _get_values(self, action, arg_strings):
        # ``--opt=--``: argparse drops the "--" and hands the option an empty list, unconverted
        if action.option_strings and action.nargs is None and list(arg_strings) == ["--"]:
            raise argparse.ArgumentError(action, "expected one value, got '--'")
        return super()._get_values(action, arg_strings)

    def error(self, message: str):  # noqa: D102 - argparse's hook
        self.print_usage(sys.stderr)
        command = self.prog.removeprefix("handctl").strip()
        where = f"{command}: " if command else ""
        self.exit(2, f"handctl: error: {where}{message}\n")


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Keeps the description's line breaks; adds ``(default: X)`` to options that have one."""

    def _get_help_string(self, action):
        text = action.help or ""
        if (
            "%(default)" not in text
            and action.default is not None
            and action.default is not False
            and action.default is not argparse.SUPPRESS
            and action.option_strings
            and action.nargs != 0
        ):
            text += " (default: %(default)s)"
        return text


def _fmt(x: float) -> str:
    return f"{x:g}"


def number(
    low: float | None = None,
    high: float | None = None,
    unit: str = "",
    low_open: bool = False,
):
    """A type: a finite float in ``[low, high]`` (``(low, high]`` if ``low_open``); ``unit`` is
    shown in the message, e.g. ``"deg"``."""
    lo_br = "(" if low_open else "["
    rng = f"{lo_br}{_fmt(low) if low is not None else '-inf'}, "
    rng += f"{_fmt(high) if high is not None else 'inf'}]"
    what = f"a finite number in {rng}" + (f" [{unit}]" if unit else "")

    def convert(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}") from None
        bad = not math.isfinite(value)
        bad = bad or (low is not None and (value < low or (low_open and value == low)))
        bad = bad or (high is not None and value > high)
        if bad:
            raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}")
        return value

    convert.__name__ = "number"
    return convert


def integer(low: int | None = None, high: int | None = None, also: tuple[int, ...] = ()):
    """A type: an integer in ``[low, high]``, or one of ``also`` (e.g. ``-1`` for 'all CPUs')."""
    rng = f"[{low if low is not None else '-inf'}, {high if high is not None else 'inf'}]"
    what = f"an integer in {rng}" + (f" or {', '.join(map(str, also))}" if also else "")

    def convert(text: str) -> int:
        try:
            value = int(text.strip())
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}") from None
        if value in also:
            return value
        if (low is not None and value < low) or (high is not None and value > high):
            raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}")
        return value

    convert.__name__ = "integer"
    return convert


#: a seed: an integer in [0, MAX_SEED]
seed = integer(0, MAX_SEED)


def noise(text: str) -> str | float:
    """A type: ``paper``, ``none`` or a factor in [0, 10] on the paper's sensor noise."""
    if text in ("paper", "none"):
        return text
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and 0.0 <= value <= 10.0):
        raise argparse.ArgumentTypeError(
            f"must be 'paper', 'none' or a factor in [0, 10] on the paper's noise, got {text!r}"
        )
    return value


def finger_list(valid: tuple[str, ...]):
    """A type: comma-separated finger names out of ``valid`` (at least one), as a tuple."""

    def convert(text: str) -> tuple[str, ...]:
        names = tuple(t.strip() for t in text.split(","))
        if not text.strip() or any(n not in valid for n in names):
            raise argparse.ArgumentTypeError(
                f"must be comma-separated finger names out of {', '.join(valid)}, got {text!r}"
            )
        return names

    convert.__name__ = "finger list"
    return convert


def path(text: str) -> str:
    """A type: a non-empty path."""
    if not text.strip() or "\0" in text:
        raise argparse.ArgumentTypeError(f"must be a non-empty path, got {text!r}")
    return text


def _output(check, text: str, **kwargs) -> str:
    """``text`` if ``check`` (of :mod:`handctl.run.outputs`) finds it writable, else the parser's
    error with what ``check`` found."""
    from handctl.errors import OutputError

    path(text)
    try:
        check(text, **kwargs)
    except OutputError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def file_path(text: str) -> str:
    """A type: a file to write (new, or a regular file it replaces) in an existing folder that
    takes new files (:func:`handctl.run.outputs.check_file`)."""
    from handctl.run.outputs import check_file

    return _output(check_file, text)


def dir_path(text: str) -> str:
    """A type: a folder to write into (new or existing; not a file, not below a file or a missing
    folder; :func:`handctl.run.outputs.check_folder`)."""
    from handctl.run.outputs import check_folder

    return _output(check_folder, text)


def run_dir(text: str) -> str:
    """A type: a folder a run may be written to (new, empty, or a run folder it replaces), written
    beside itself and renamed (:func:`handctl.run.episode.run_folder`)."""
    from handctl.errors import HandctlError
    from handctl.run.episode import check_run_folder
    from handctl.run.outputs import check_folder

    path(text)
    try:
        check_run_folder(text)
    except HandctlError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return _output(check_folder, text, written_beside=True)


def gif_path(text: str) -> str:
    """A type: a file name ending in ``.gif``, written into the run folder (so no folder part:
    the run folder is where it goes)."""
    if not text.lower().endswith(".gif") or "\0" in text or len(text) <= 4:
        raise argparse.ArgumentTypeError(f"must be a file name ending in .gif, got {text!r}")
    if os.path.basename(text) != text:
        raise argparse.ArgumentTypeError(
            f"must be a file name ending in .gif, without a folder (it is written into the run "
            f"folder, --out), got {text!r}"
        )
    return text


def run_input(text: str) -> str:
    """A type: a run folder to read (it holds ``log.npz`` and ``summary.json``, as every
    experiment and the demo write; :func:`handctl.run.replay.check_run`)."""
    from handctl.errors import HandctlError
    from handctl.run.replay import check_run

    path(text)
    try:
        check_run(text)
    except HandctlError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


class RerunFlag(argparse.Action):
    """``--rerun``: a flag refused where it is parsed when the optional extra ``handctl[viz]``
    (Rerun) is not installed, so a long run does not end in that error."""

    def __init__(self, option_strings, dest, **kwargs):
        kwargs.setdefault("default", False)
        super().__init__(option_strings, dest, nargs=0, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        from handctl.run.replay import EXTRA, INSTALL, rerun_available

        if not rerun_available():
            parser.error(
                f"argument {option_string}: needs the optional extra handctl[{EXTRA}] "
                f"(rerun-sdk): {INSTALL}"
            )
        setattr(namespace, self.dest, True)


def add_rerun(parser: argparse.ArgumentParser) -> None:
    """``--rerun`` of the demo and the experiments (:func:`handctl.run.replay.save_into`)."""
    from handctl.run.replay import RECORDING

    parser.add_argument(
        "--rerun",
        action=RerunFlag,
        help=f"also write the run's Rerun recording into the run folder, {RECORDING} "
        f"(open it with 'rerun FILE'; needs the extra handctl[viz])",
    )


def standalone(prog: str, doc: str | None, add_arguments, **defaults) -> Parser:
    """A parser of one command on its own (``python -m ...``, ``run(argv)``)."""
    parser = Parser(prog=prog, description=doc)
    add_arguments(parser, **defaults)
    return parser


def add_verbose(parser: argparse.ArgumentParser, default=argparse.SUPPRESS) -> None:
    """``-v/--verbose``: once for handctl's informational log, twice for debug (solver lines)."""
    parser.add_argument(
        "-v",
        "--verbose",
        action="count",
        default=default,
        help="log what handctl does to stderr (-v: info, -vv: debug, incl. solver lines)",
    )
