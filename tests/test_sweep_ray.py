"""The sweep on a real local Ray (``ray.init(num_cpus=2)``, no cluster) gives the joblib
backend's results, and neither backend's workers print anything to the terminal.

The trial is :func:`handctl.run.sweep._selftest_trial` with ``qp``: each trial solves with OSQP a QP
whose optimum is inside its bounds, where OSQP 1.x prints "Polishing not needed ..." unless
handctl sends it to the debug log.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from handctl.run import sweep

ray = pytest.importorskip("ray", reason="the test extra installs ray")

TRIAL = "handctl.run.sweep:_selftest_trial"
CONDITIONS = {
    "a": {"name": "a", "sleep": 0.0, "scale": 1.0, "qp": True},
    "b": {"name": "b", "sleep": 0.0, "scale": 2.0, "qp": True},
}
SEEDS = [0, 1, 2]


def results(out) -> dict:
    records = sweep.load_results(out / sweep.RESULTS_FILE)
    assert all(r["error"] is None for r in records), [r["error"] for r in records]
    return {(r["condition"], r["seed"]): r["result"] for r in records}


@pytest.fixture(scope="module")
def local_ray():
    context = ray.init(
        num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="warning"
    )
    yield context.address_info["address"]
    ray.shutdown()


def run(backend, out):
    return sweep.run_sweep(
        TRIAL,
        CONDITIONS,
        SEEDS,
        out,
        n_jobs=2,
        backend=backend,
        progress=False,
        echo=False,
        plot=False,
    )


def test_ray_sweep_equals_the_joblib_sweep_and_is_quiet(local_ray, tmp_path, capfd):
    capfd.readouterr()
    run("joblib", tmp_path / "joblib")
    joblib_out = capfd.readouterr()
    summary = run("ray", tmp_path / "ray")
    ray_out = capfd.readouterr()

    by_joblib, by_ray = results(tmp_path / "joblib"), results(tmp_path / "ray")
    assert len(by_ray) == len(CONDITIONS) * len(SEEDS)
    assert by_ray == by_joblib
    for (_, seed), result in by_ray.items():
        c = [1.0 * (1 + seed), -0.5 * (1 + seed)]
        assert result["qp_x"] == pytest.approx([-c[0], -c[1]], abs=1e-6)
    assert summary["sweep"]["backend"] == "ray"
    assert json.loads((tmp_path / "ray" / "summary.json").read_text())["total"]["missing"] == 0
    # the tasks ran in Ray's workers, not here
    workers = {r["worker"] for r in sweep.load_results(tmp_path / "ray" / sweep.RESULTS_FILE)}
    assert all(not w.endswith(f":{__import__('os').getpid()}") for w in workers)
    for captured in (joblib_out, ray_out):
        assert "Polishing" not in captured.out + captured.err
        assert captured.out == ""


def test_the_command_joins_an_existing_ray_cluster_by_ray_address(local_ray, tmp_path):
    """The README's recipe: RAY_ADDRESS=... handctl sweep --backend ray, here with the cluster
    this module started (another process's Ray, as a cluster's would be)."""
    argv = ["--grid", "selftest", "--seeds", "3", "--trial", TRIAL, "--no-progress"]
    env = dict(os.environ, RAY_ADDRESS=local_ray)
    ray_run = subprocess.run(
        [
            sys.executable,
            "-m",
            "handctl.cli",
            "sweep",
            "--backend",
            "ray",
            "--jobs",
            "-1",
            "--out",
            str(tmp_path / "ray"),
            *argv,
        ],
        env=env,
        capture_output=True,
        text=True,
    )
    assert ray_run.returncode == 0, ray_run.stderr
    assert ray_run.stderr == ""
    serial = subprocess.run(
        [
            sys.executable,
            "-m",
            "handctl.cli",
            "sweep",
            "--backend",
            "serial",
            "--out",
            str(tmp_path / "serial"),
            *argv,
        ],
        capture_output=True,
        text=True,
    )
    assert serial.returncode == 0, serial.stderr
    assert results(tmp_path / "ray") == results(tmp_path / "serial")
    assert len(results(tmp_path / "ray")) == 2 * 3
