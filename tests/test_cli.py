"""The ``handctl`` command: help that lists every option with its default and unit, and every bad
value ending in one ``handctl: error: ...`` line with exit status 2, never a traceback.

The parsers are walked as built (``build_parser(full=True)``), so an option added later is
covered without touching these tests. Nothing here runs an experiment: a value the parser accepts
is checked by building what the experiment builds from it (Setup, GaitParams, Fig5Params).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import io
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from handctl import cli
from handctl.cli import args as cliargs
from handctl.cli.args import MAX_SEED

PACKAGE = cli.PACKAGE


def subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def commands() -> dict[tuple[str, ...], argparse.ArgumentParser]:
    """Every leaf command: ("demo",), ("experiment", "fig5"), ..., ("sweep",) -> its parser."""
    out = {}
    for name, p in subparsers(cli.build_parser(full=True)).items():
        inner = subparsers(p)
        if inner:
            out.update({(name, n): q for n, q in inner.items()})
        else:
            out[(name,)] = p
    return out


COMMANDS = commands()


def options(parser) -> list[argparse.Action]:
    return [
        a
        for a in parser._actions
        if a.option_strings and not isinstance(a, argparse._HelpAction) and a.dest != "verbose"
    ]


def valued_options():
    """(command, option string, action) of every option that takes a value."""
    return [
        (cmd, a.option_strings[-1], a)
        for cmd, p in COMMANDS.items()
        for a in options(p)
        if a.nargs != 0
    ]


VALUED = valued_options()


def run_main(argv):
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        status = cli.main(argv)
    return status, out.getvalue(), err.getvalue()


def parse(argv):
    """(namespace or None, exit status, stderr) of parsing argv, nothing run."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            return cli.build_parser(argv).parse_args(argv), 0, err.getvalue()
        except SystemExit as exc:
            return None, exc.code, err.getvalue()


def test_the_commands_the_issue_names_exist():
    assert {("demo",), ("sweep",)} <= set(COMMANDS)
    experiments = importlib.import_module(PACKAGE).EXPERIMENTS
    benchmarks = importlib.import_module(PACKAGE).BENCHMARKS
    assert {("experiment", n) for n in experiments} <= set(COMMANDS)
    assert {("bench", n) for n in benchmarks} <= set(COMMANDS)
    assert set(experiments) == {"fig5", "fig6", "trials", "fig7", "grasps"}
    assert set(benchmarks) == {"kinematics", "forces", "sim", "cycle"}


@pytest.mark.parametrize("command, kind", [("experiment", "exp"), ("bench", "bench")])
def test_experiment_and_bench_help_list_what_exists_one_line_each(command, kind):
    status, out, err = run_main([command, "--help"])
    assert status == 0 and err == ""
    registry = importlib.import_module(PACKAGE)
    names = registry.EXPERIMENTS if kind == "exp" else registry.BENCHMARKS
    flat = " ".join(out.split())
    for name in names:
        module = importlib.import_module(f"{PACKAGE}.{kind}_{name}")
        # the line shown is the module's first docstring line, read without importing it
        line = module.__doc__.splitlines()[0]
        assert registry.summary(f"{kind}_{name}") == line
        assert f"{name} {' '.join(line.split())}" in flat


@pytest.mark.parametrize("cmd", sorted(COMMANDS), ids=" ".join)
def test_help_lists_every_option_with_its_default_and_unit(cmd):
    status, out, err = run_main([*cmd, "--help"])
    assert status == 0 and err == ""
    flat = " ".join(out.split())
    for action in options(COMMANDS[cmd]):
        for s in action.option_strings:
            assert s in out
        assert action.help, f"{cmd} {action.option_strings} has no help"
        if action.nargs != 0 and action.default is not None:
            assert f"(default: {action.default})" in flat, (cmd, action.option_strings)
        if getattr(action.type, "__name__", "") == "number":
            assert "[" in action.help, f"{cmd} {action.option_strings}: no unit in the help"


def test_the_two_known_tracebacks_are_clean_errors_now():
    for argv, option in (
        (["demo", "--step", "0"], "--step"),
        (["demo", "--degrees", "nan"], "--degrees"),
    ):
        status, out, err = run_main(argv)
        assert status == 2
        last = err.strip().splitlines()[-1]
        assert last.startswith(f"handctl: error: demo: argument {option}: must be")
        assert "Traceback" not in err


BAD_SPECIAL = [
    "",
    " ",
    "nan",
    "inf",
    "-inf",
    "-1",
    "0",
    "1e309",
    "1e9",
    "abc",
    "1,2",
    "-0.5",
    "\u00e9",
    "0x10",
    "9" * 40,
]


def check_accepted(cmd, args):
    """What the command builds from accepted values builds without an error."""
    if cmd in (("demo",), ("experiment", "fig7")):
        mod = importlib.import_module(f"{PACKAGE}.exp_demo")
        setup, gait = mod.setup_of(args)
        importlib.import_module(f"{PACKAGE}.harness").object_spec(setup)
        importlib.import_module(f"{PACKAGE}.harness").sensor_noise(setup.noise)
        assert gait.step_angle > 0
        if cmd == ("demo",):
            assert np.isfinite(np.ceil(np.deg2rad(args.degrees) / gait.step_angle))
    elif cmd == ("experiment", "fig5"):
        from handctl.run.scenarios import Fig5Params

        Fig5Params(angle=np.deg2rad(args.degrees), axis=args.axis)
        importlib.import_module(f"{PACKAGE}.harness").sensor_noise(args.noise)
    if hasattr(args, "seed"):
        assert 0 <= args.seed <= MAX_SEED


@pytest.mark.parametrize(
    "cmd, option, action", VALUED, ids=[f"{' '.join(c)} {o}" for c, o, _ in VALUED]
)
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_every_option_either_parses_to_a_valid_value_or_is_a_clean_error(cmd, option, action, data):
    value = data.draw(
        st.one_of(
            st.sampled_from(BAD_SPECIAL),
            st.text(max_size=12),
            st.floats(allow_nan=True, allow_infinity=True).map(repr),
            st.integers(-(10**12), 10**12).map(str),
            st.sampled_from([str(c) for c in (action.choices or ())] or ["x"]),
        ),
        label="value",
    )
    argv = [*cmd, f"{option}={value}"]
    args, status, err = parse(argv)
    if args is None:
        assert status == 2, (argv, status, err)
        last = err.strip().splitlines()[-1]
        assert last.startswith("handctl: error: "), (argv, err)
        assert option in last, (argv, last)
        assert "Traceback" not in err
    else:
        check_accepted(cmd, args)


@pytest.mark.parametrize(
    "cmd, option, action", VALUED, ids=[f"{' '.join(c)} {o}" for c, o, _ in VALUED]
)
def test_every_option_rejects_garbage_and_says_what_is_valid(cmd, option, action):
    if action.type is None and action.choices is None:
        pytest.skip("free text")
    garbage = "no-such-value\u00e9"
    args, status, err = parse([*cmd, f"{option}={garbage}"])
    if args is not None and getattr(action.type, "__name__", "") in (
        "path",
        "file_path",
        "dir_path",
        "run_dir",
        "_trial",
    ):
        pytest.skip("a path may be any text")
    assert args is None and status == 2
    last = err.strip().splitlines()[-1]
    assert last.startswith("handctl: error: ") and option in last
    # says what is valid: a range, a list of choices, or the form
    assert any(w in last for w in ("must be", "choose from", "valid", "look like")), last


def test_every_default_is_accepted_by_its_own_parser():
    for cmd in COMMANDS:
        args, status, err = parse(list(cmd))
        if cmd == ("sweep",):
            assert args is not None
            continue
        assert args is not None, (cmd, err)
        check_accepted(cmd, args)


def test_main_turns_a_handctl_error_into_one_line_and_status_2():
    status, out, err = run_main(["sweep", "--grid", "smoke"])  # no --out
    assert status == 2
    assert err.strip() == "handctl: error: handctl sweep needs --out DIR"


def test_paths_that_cannot_be_written_are_clean_errors(tmp_path):
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    others = tmp_path / "others"
    others.mkdir()
    (others / "thesis.tex").write_text("x")
    cases = [
        (["demo", "--out", "."], "--out"),
        (["demo", "--out", str(a_file)], "--out"),
        (["demo", "--out", str(others)], "--out"),  # a run replaces its folder: not this one
        (["experiment", "fig5", "--out", str(a_file / "run")], "--out"),
        (["bench", "kinematics", "--json", str(tmp_path)], "--json"),
        (["bench", "sim", "--json", str(a_file / "x.json")], "--json"),
        (["sweep", "--out", str(a_file)], "--out"),
    ]
    for argv, option in cases:
        args, status, err = parse(argv)
        assert args is None and status == 2, argv
        assert err.strip().splitlines()[-1].startswith("handctl: error: "), err
        assert f"argument {option}" in err
    assert (others / "thesis.tex").read_text() == "x"
    # a run folder written before is replaced by the next run: allowed
    run = tmp_path / "run"
    run.mkdir()
    (run / "summary.json").write_text("{}")
    assert parse(["demo", "--out", str(run)])[0] is not None


@pytest.mark.parametrize(
    "argv, says",
    [
        ([], "required: COMMAND"),
        (["nope"], "invalid choice: 'nope'"),
        (["experiment"], "required: NAME"),
        (["experiment", "fig9"], "choose from 'fig5', 'fig6', 'trials', 'fig7'"),
        (["bench", "gpu"], "choose from 'kinematics', 'forces', 'sim', 'cycle'"),
        (["demo", "--nope", "1"], "unrecognized arguments: --nope 1"),
        (["demo", "--seed"], "argument --seed: expected one argument"),
    ],
)
def test_missing_or_unknown_commands_and_options_are_clean_errors(argv, says):
    status, out, err = run_main(argv)
    assert status == 2 and out == ""
    last = err.strip().splitlines()[-1]
    assert last.startswith("handctl: error: ") and says in last, last


# -- the paths a command writes (issue 25, "Bad paths lose results silently") ------------------

#: the output types of handctl.cli.args, by what they name: a file, a folder, a file name in the
#: run folder (--video)
OUTPUT_KINDS = {
    cliargs.file_path: "file",
    cliargs.dir_path: "folder",
    cliargs.run_dir: "folder",
    cliargs.gif_path: "name",
}
OUTPUTS = [(cmd, o, OUTPUT_KINDS[a.type]) for cmd, o, a in VALUED if a.type in OUTPUT_KINDS]
OUTPUT_IDS = [f"{' '.join(c)} {o}" for c, o, _ in OUTPUTS]


def test_every_option_that_names_something_to_write_has_an_output_type():
    expected = {
        (("demo",), "--out"),
        (("demo",), "--video"),
        *((("experiment", n), "--out") for n in ("fig5", "fig6", "trials", "fig7", "grasps")),
        (("experiment", "fig7"), "--video"),
        *((("bench", n), "--json") for n in ("kinematics", "forces", "sim", "cycle")),
        (("sweep",), "--out"),
        (("replay",), "--save"),
    }
    pathlike = {
        (cmd, o)
        for cmd, o, a in VALUED
        if a.dest in ("out", "json", "video", "save") or a.metavar in ("FILE", "DIR", "FILE.gif")
    }
    assert pathlike <= {(c, o) for c, o, _ in OUTPUTS} == expected


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """A folder holding a regular file and a folder, and no folder named 'missing'; the
    commands run in it (so their default run folders, runs/NAME, would go there)."""
    root = tmp_path_factory.mktemp("world")
    (root / "a_file").write_text("x")
    (root / "a_folder").mkdir()
    return root


@contextlib.contextmanager
def no_work(cwd):
    """Every command's work replaced by a recorder, run in ``cwd``: yields the list of the
    commands whose work was started (parsing done, an experiment's or benchmark's ``main`` or
    the sweep's ``run_sweep`` called)."""
    started = []

    def recorder(cmd):
        def work(*args, **kwargs):
            started.append(cmd)
            return {"total": {"missing": 0}}  # what _sweep reads of a summary

        return work

    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(cwd)
        for cmd in COMMANDS:
            if cmd == ("sweep",):
                mp.setattr("handctl.run.sweep.run_sweep", recorder(cmd))
            elif cmd == ("replay",):
                mp.setattr("handctl.run.replay.save", recorder(cmd))
            else:
                kind = "bench" if cmd[0] == "bench" else "exp"
                module = importlib.import_module(f"{PACKAGE}.{kind}_{cmd[-1]}")
                mp.setattr(module, "main", recorder(cmd))
        yield started


NAMES = st.from_regex(r"[a-z0-9][a-z0-9_-]{0,11}", fullmatch=True)


def bad_paths(world, kind: str):
    """(why, path): paths a command cannot write, as root too (who passes every permission
    bit): the kernel's /proc and /sys, below a regular file, below a missing folder, a folder
    for a file, a file for a folder, an existing file or folder in /proc or /sys."""
    suffix = {"file": ".json", "folder": "", "name": ".gif"}[kind]

    def named(why, where):
        return NAMES.map(lambda n: (why, f"{where}/{n}{suffix}"))

    cases = [
        named("not writable, even by root", "/proc"),
        named("below a regular file", world / "a_file"),
        named("below a missing folder", world / "missing"),
        named("below missing folders", world / "missing" / "deeper"),
        named("below a missing folder in runs/", "runs/missing"),
    ]
    if Path("/sys/kernel").is_dir():
        cases.append(named("not writable, even by root", "/sys/kernel"))
    if kind == "file":
        cases.append(st.just(("a folder given for a file", str(world / "a_folder"))))
        cases.append(st.just(("an existing file root cannot write", "/proc/version")))
    if kind == "folder":
        cases.append(st.just(("a file given for a folder", str(world / "a_file"))))
        cases.append(st.just(("an existing folder root cannot write", "/proc/self")))
    return st.one_of(cases)


def assert_one_error_line(err: str, option: str, path: str) -> None:
    lines = err.strip().splitlines()
    assert "Traceback" not in err, err
    assert [x for x in lines if x.startswith("handctl: error: ")] == lines[-1:], err
    assert f"argument {option}: " in lines[-1] and path in lines[-1], lines[-1]


@pytest.mark.parametrize("cmd, option, kind", OUTPUTS, ids=OUTPUT_IDS)
@settings(
    max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=st.data())
def test_a_path_that_cannot_be_written_is_refused_before_any_work(cmd, option, kind, world, data):
    why, path = data.draw(bad_paths(world, kind), label="path")
    before = sorted(world.rglob("*"))
    with no_work(world) as started:
        status, out, err = run_main([*cmd, option, path])
    assert status == 2, (why, path, status, err)
    assert started == [], f"{why}: the work started with {option} {path}"
    assert_one_error_line(err, option, path)
    assert sorted(world.rglob("*")) == before, "the check left something behind"


@pytest.mark.parametrize("cmd, option, kind", OUTPUTS, ids=OUTPUT_IDS)
def test_a_path_that_can_be_written_goes_through_to_the_work(cmd, option, kind, world):
    """The other half of the test above: with a good path the work does start, so 'refused
    before any work' there is the check's doing, not the recorder's."""
    path = {"file": str(world / "report.json"), "folder": "runs/new", "name": "demo.gif"}[kind]
    with no_work(world) as started:
        status, out, err = run_main([*cmd, option, path])
    assert (status, started, err) == (0, [cmd], "")
    assert not (world / "runs").exists(), "runs/ is made by the run, not by the check"


def test_a_write_that_fails_after_the_work_is_an_error_not_a_success(tmp_path, monkeypatch):
    """bench kinematics runs; its report's folder turns into a file before the report is
    written: the command ends in one error line naming the file, not in status 0."""
    monkeypatch.chdir(tmp_path)
    reports = tmp_path / "reports"
    reports.mkdir()
    target = str(reports / "kinematics.json")
    module = importlib.import_module(f"{PACKAGE}.bench_kinematics")
    print_table = module.print_table

    def print_table_then_lose_the_folder(*args, **kwargs):
        print_table(*args, **kwargs)
        reports.rmdir()
        reports.write_text("a file now")

    monkeypatch.setattr(module, "print_table", print_table_then_lose_the_folder)
    status, out, err = run_main(["bench", "kinematics", "--n", "1", "--json", target])
    assert status == 2 and "| row" in out  # the work ran, then the write failed
    assert err.strip().startswith(f"handctl: error: writing {target!r} failed: "), err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


@pytest.mark.parametrize("argv", [["bench", "forces", "--seed=--"], ["demo", "--degrees=--"]])
def test_an_option_given_the_end_of_options_marker_as_its_value_is_a_clean_error(argv):
    """argparse turns ``--opt=--`` into an empty list the option's type never sees (found by
    the property test above drawing ``--``); the parser says so on one line."""
    args, status, err = parse(argv)
    assert args is None and status == 2
    last = err.strip().splitlines()[-1]
    assert last.startswith("handctl: error: ") and argv[-1].split("=")[0] in last
    assert "Traceback" not in err
