"""The sweep on a real local Ray (``ray.init(num_cpus=2)``, no cluster) gives the joblib
backend's results, and neither backend's workers print anything to the terminal.

The trial is :func:`handctl.sweep._selftest_trial` with ``qp``: each trial solves with OSQP a QP
whose optimum is inside its bounds, where OSQP 1.x prints "Polishing not needed ..." unless
handctl sends it to the debug log.
"""

from __future__ import annotations

import json

import pytest

from handctl import sweep

ray = pytest.importorskip("ray", reason="the test extra installs ray")

TRIAL = "handctl.sweep:_selftest_trial"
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
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="warning")
    yield ray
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
