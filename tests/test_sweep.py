"""The sweep runner: kill and resume, error records, the backends, the grids, the command.

The trial is :func:`handctl.run.sweep._selftest_trial`: deterministic in the seed, a fixed sleep,
and
it appends "<condition> <seed>" to a side file when it starts, so a test can count how often each
trial ran.
"""

from __future__ import annotations

import collections
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
import types

import pytest

from handctl.cli import main
from handctl.errors import ExperimentError
from handctl.run import sweep

TRIAL = "handctl.run.sweep:_selftest_trial"


def conditions_for(tmp_path, sleep=0.2, **extra):
    log = str(tmp_path / "executions.log")
    return {
        name: {"name": name, "sleep": sleep, "executions_file": log, "scale": scale, **extra}
        for name, scale in (("a", 1.0), ("b", 2.0))
    }


def executions(tmp_path) -> collections.Counter:
    path = tmp_path / "executions.log"
    if not path.exists():
        return collections.Counter()
    return collections.Counter(tuple(line.split()) for line in path.read_text().splitlines())


def expected_result(seed: int, scale: float) -> dict:
    return {"success": seed % 3 != 0, "value": (seed * seed) % 7 * scale, "seed_seen": seed}


def keys(records) -> collections.Counter:
    return collections.Counter((r["condition"], r["seed"]) for r in records)


# --------------------------------------------------------------------------------------------
# kill and resume


def test_a_killed_sweep_resumes_without_redoing_or_losing_a_trial(tmp_path):
    out = tmp_path / "out"
    conditions = conditions_for(tmp_path, sleep=0.2)
    seeds = list(range(8))
    script = textwrap.dedent(
        """
        import json, sys
        from handctl.run.sweep import run_sweep
        run_sweep(sys.argv[1], json.loads(sys.argv[2]), json.loads(sys.argv[3]), sys.argv[4],
                  n_jobs=2, progress=False, echo=False)
        """
    )
    args = [sys.executable, "-c", script, TRIAL, json.dumps(conditions), json.dumps(seeds), out]
    proc = subprocess.Popen(args, start_new_session=True, stderr=subprocess.PIPE)
    results = out / sweep.RESULTS_FILE
    try:
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            if results.exists() and results.read_bytes().count(b"\n") >= 4:
                break
            assert proc.poll() is None, proc.stderr.read().decode()
            time.sleep(0.02)
        else:
            pytest.fail("the sweep wrote no 4 results in 20 s")
    finally:
        # SIGKILL the sweep and its worker processes (its own process group), as a scheduler or
        # the OOM killer would: no cleanup code runs
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(10)
    assert proc.returncode == -signal.SIGKILL

    before = sweep.load_results(results)
    n_before = len(before)
    assert 4 <= n_before < 16, "kill too late to test resuming"
    assert max(keys(before).values()) == 1
    bytes_before = results.read_bytes()
    # a write cut off by the kill: the last line without its end
    with open(results, "ab") as f:
        f.write(b'{"condition": "a", "seed": 7, "result": {"succ')
    ran_before = executions(tmp_path)

    summary = sweep.run_sweep(
        TRIAL, conditions, seeds, out, n_jobs=2, progress=False, echo=False, plot=True
    )

    final_bytes = results.read_bytes()
    assert final_bytes.startswith(bytes_before), "records written before the kill were changed"
    lines = final_bytes.decode().splitlines()
    records = [json.loads(line) for line in lines]  # every line is a whole record again
    counts = keys(records)
    assert set(counts) == {(c, s) for c in conditions for s in seeds}
    assert max(counts.values()) == 1, "a trial is recorded twice"
    ran = executions(tmp_path)
    for r in before:  # recorded before the kill: run exactly once, never redone
        assert ran[(r["condition"], str(r["seed"]))] == 1, r
    for key in counts:  # every trial ran at least once; reruns only of unrecorded ones
        assert ran[(key[0], str(key[1]))] >= 1
    redone = sum(ran.values()) - sum(ran_before.values())
    assert redone == 16 - n_before
    for r in records:
        assert r["error"] is None
        assert r["result"] == expected_result(r["seed"], conditions[r["condition"]]["scale"])
    rows = {row["condition"]: row for row in summary["conditions"]}
    for name in conditions:
        assert rows[name]["trials"] == 8 and rows[name]["missing"] == 0
        assert rows[name]["successes"] == sum(s % 3 != 0 for s in seeds)
    for name in ("summary.md", "summary.json", "success_rate.png", "sweep.json"):
        assert (out / name).stat().st_size > 0
    assert json.loads((out / "summary.json").read_text())["total"]["trials"] == 16


def test_a_complete_sweep_reruns_nothing(tmp_path):
    out = tmp_path / "out"
    conditions = conditions_for(tmp_path, sleep=0.0)
    sweep.run_sweep(TRIAL, conditions, [0, 1, 2], out, backend="serial", progress=False, echo=False)
    content = (out / sweep.RESULTS_FILE).read_bytes()
    ran = executions(tmp_path)
    summary = sweep.run_sweep(
        TRIAL, conditions, [0, 1, 2], out, backend="serial", progress=False, echo=False
    )
    assert (out / sweep.RESULTS_FILE).read_bytes() == content
    assert executions(tmp_path) == ran
    assert summary["total"]["trials"] == 6 and summary["total"]["missing"] == 0
    # more seeds later: only the new ones run
    sweep.run_sweep(
        TRIAL, conditions, [0, 1, 2, 3], out, backend="serial", progress=False, echo=False
    )
    assert sum(executions(tmp_path).values()) == sum(ran.values()) + 2


# --------------------------------------------------------------------------------------------
# errors, backends


def test_a_trial_that_raises_is_recorded_as_a_failure_and_can_be_retried(tmp_path):
    out = tmp_path / "out"
    conditions = conditions_for(tmp_path, sleep=0.0, fail_seeds=[1])
    summary = sweep.run_sweep(
        TRIAL, conditions, [0, 1, 2], out, backend="serial", progress=False, echo=False
    )
    records = sweep.load_results(out / sweep.RESULTS_FILE)
    failed = [r for r in records if r["seed"] == 1]
    assert len(failed) == 2 and all(r["result"] is None for r in failed)
    assert all("fails on seed 1 by request" in r["error"] for r in failed)
    row = summary["conditions"][0]
    assert row["errors"] == 1 and row["trials"] == 3 and 1 in row["failed_seeds"]
    sweep.run_sweep(
        TRIAL,
        conditions,
        [0, 1, 2],
        out,
        backend="serial",
        retry_errors=True,
        progress=False,
        echo=False,
    )
    assert executions(tmp_path)[("a", "1")] == 2 and executions(tmp_path)[("a", "0")] == 1


def test_a_trial_that_returns_no_dict_is_an_error_record(tmp_path):
    summary = sweep.run_sweep(
        lambda params, seed: [seed],
        {"x": {}},
        [0],
        tmp_path,
        backend="serial",
        progress=False,
        echo=False,
        plot=False,
    )
    assert summary["conditions"][0]["errors"] == 1
    record = sweep.load_results(tmp_path / sweep.RESULTS_FILE)[0]
    assert "not a dict" in record["error"]


def test_changed_parameters_under_a_recorded_name_are_refused(tmp_path):
    conditions = conditions_for(tmp_path, sleep=0.0)
    sweep.run_sweep(TRIAL, conditions, [0], tmp_path, backend="serial", progress=False, echo=False)
    conditions["a"]["scale"] = 5.0
    with pytest.raises(ExperimentError, match="'a'.*rename"):
        sweep.run_sweep(TRIAL, conditions, [0], tmp_path, backend="serial", progress=False)


def test_ray_backend_without_ray_says_how_to_get_it(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    with pytest.raises(ExperimentError, match="pip install 'ray'"):
        sweep.run_sweep(TRIAL, {"a": {"sleep": 0}}, [0], tmp_path, backend="ray", progress=False)


def fake_ray() -> types.ModuleType:
    """A synchronous stand-in for ray's task API (init, remote, wait, get)."""
    ray = types.ModuleType("ray")
    ray.calls = {"init": 0, "submitted": 0, "max_in_flight": 0}
    in_flight = set()

    class Ref:
        def __init__(self, value):
            self.value = value

    def remote(**_options):
        def wrap(fn):
            def submit(*args):
                ray.calls["submitted"] += 1
                ref = Ref(fn(*args))
                in_flight.add(ref)
                ray.calls["max_in_flight"] = max(ray.calls["max_in_flight"], len(in_flight))
                return ref

            return types.SimpleNamespace(remote=submit)

        return wrap

    def wait(refs, num_returns=1):
        return refs[:num_returns], refs[num_returns:]

    def get(ref):
        in_flight.discard(ref)
        return ref.value

    ray.is_initialized = lambda: ray.calls["init"] > 0
    ray.init = lambda **kw: ray.calls.__setitem__("init", ray.calls["init"] + 1)
    ray.remote, ray.wait, ray.get = remote, wait, get
    return ray


def test_ray_backend_drives_tasks_and_records_them(tmp_path, monkeypatch):
    ray = fake_ray()
    monkeypatch.setitem(sys.modules, "ray", ray)
    conditions = conditions_for(tmp_path, sleep=0.0)
    summary = sweep.run_sweep(
        TRIAL,
        conditions,
        [0, 1, 2],
        tmp_path / "out",
        n_jobs=2,
        backend="ray",
        progress=False,
        echo=False,
        plot=False,
    )
    assert ray.calls["init"] == 1 and ray.calls["submitted"] == 6
    assert ray.calls["max_in_flight"] <= 2
    assert summary["total"]["trials"] == 6 and summary["total"]["errors"] == 0


def test_joblib_backend_runs_a_callable_trial(tmp_path):
    def trial(params, seed):
        return {"success": seed == params["good"]}

    summary = sweep.run_sweep(
        trial, {"c": {"good": 1}}, [0, 1], tmp_path, n_jobs=2, progress=False, echo=False
    )
    assert summary["conditions"][0]["successes"] == 1


def test_a_second_sweep_on_the_same_folder_is_refused(tmp_path):
    fcntl = pytest.importorskip("fcntl")
    with open(tmp_path / ".sweep.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        with pytest.raises(ExperimentError, match="another sweep"):
            sweep.run_sweep(TRIAL, {"a": {}}, [0], tmp_path, backend="serial", progress=False)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"seeds": []}, "seeds"),
        ({"seeds": [0, 0]}, "repeat"),
        ({"seeds": [-1]}, "seeds"),
        ({"seeds": "12"}, "seeds"),
        ({"n_jobs": 0}, "n_jobs"),
        ({"backend": "dask"}, "backend"),
        ({"conditions": {}}, "conditions"),
        ({"conditions": {"a": 3}}, "parameters must be a dict"),
        ({"conditions": {"a": {"x": float("nan")}}}, "JSON"),
        ({"trial": "no_such_module:f"}, "cannot import"),
        ({"trial": "handctl.run.sweep:no_such_function"}, "no function"),
        ({"trial": "handctl.run.sweep._selftest_trial"}, "module:function"),
    ],
)
def test_bad_arguments_raise_experiment_error(tmp_path, kwargs, match):
    args = {"trial": TRIAL, "conditions": {"a": {}}, "seeds": [0], "out_dir": tmp_path}
    args.update(backend="serial", progress=False)
    args.update(kwargs)
    with pytest.raises(ExperimentError, match=match):
        sweep.run_sweep(**args)


def test_a_corrupt_record_inside_the_file_is_an_error(tmp_path):
    path = tmp_path / sweep.RESULTS_FILE
    path.write_text('{"condition": "a", "seed": 0}\nnot json\n{"condition": "a", "seed": 1}\n')
    with pytest.raises(ExperimentError, match=":2 is not a JSON record"):
        sweep.load_results(path)


# --------------------------------------------------------------------------------------------
# grids and the command


def test_grids_name_each_condition_with_one_set_of_parameters():
    seen: dict[str, str] = {}
    for grid_name, conditions in sweep.GRIDS.items():
        for name, params in conditions.items():
            text = json.dumps(params, sort_keys=True, allow_nan=False)
            assert seen.setdefault(name, text) == text, (grid_name, name)
    campaign = sweep.grid("campaign")
    for name in (
        "noise_x0", "paper", "noise_x2", "noise_x3", "mass_-50%", "mass_+100%", "mu_0.3",
        "sphere_d40", "sphere_d70", "ellipsoid", "cylinder", "dropout_20ms", "dropout_100ms",
        "spikes_2N", "bias_1mm_x", "links_+5%",
    ):  # fmt: skip
        assert name in campaign
    assert campaign["paper"] == sweep.BASELINE
    assert campaign["noise_x3"]["noise"] == 3.0
    window = campaign["dropout_100ms"]["faults"]["dropouts"][0]
    assert window["t_end"] - window["t_start"] == pytest.approx(0.1)
    with pytest.raises(ExperimentError, match="grids: noise"):
        sweep.grid("nope")


def test_the_command_runs_a_grid_and_reports(tmp_path, capsys):
    out = tmp_path / "cli"
    argv = ["sweep", "--out", str(out), "--grid", "selftest", "--trial", TRIAL, "--seeds", "3"]
    assert main([*argv, "--jobs", "1", "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "| fast | 3 |" in text and "| slow | 3 |" in text
    assert (out / "summary.md").read_text().strip() in text
    assert len(sweep.load_results(out / sweep.RESULTS_FILE)) == 6
    assert main(["sweep", "--out", str(out), "--grid", "nope"]) == 2
    assert main(["sweep", "--out", str(out), "--trial", "no_such_module:trial"]) == 2
    assert main(["sweep", "--list-grids"]) == 0
    assert "campaign:" in capsys.readouterr().out
