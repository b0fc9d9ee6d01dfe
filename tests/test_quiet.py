"""Quiet by default: nothing but results on stdout and the progress bar on stderr; OSQP's lines
go to handctl's debug log (``-vv``), handctl's own steps to its info log (``-v``)."""

from __future__ import annotations

import logging
import subprocess
import sys

import numpy as np

from handctl import forces as F


def interior_qp() -> F.QPProblem:
    """min 1/2 |x|^2 + c.x inside wide bounds: the optimum -c is interior, no active set, where
    OSQP 1.x prints "Polishing not needed - no active set detected at optimal point"."""
    return F.QPProblem(
        np.eye(2),
        np.array([1.0, -0.5]),
        None,
        None,
        None,
        None,
        -1e3 * np.ones(2),
        1e3 * np.ones(2),
        "test",
    )


def test_osqp_lines_go_to_the_debug_log_not_to_stdout(capfd, caplog):
    with caplog.at_level(logging.DEBUG, logger="handctl.forces"):
        x = F.solve(interior_qp(), "osqp").x
    out, err = capfd.readouterr()
    np.testing.assert_allclose(x, [-1.0, 0.5], atol=1e-9)
    assert out == "" and err == ""
    assert any("Polishing not needed" in r.getMessage() for r in caplog.records)


def test_the_persistent_workspace_is_quiet_too(capfd, caplog):
    """Both ways the planners call OSQP: solve() and the hot path update_solve()."""
    import scipy.sparse as sp

    from handctl.forces.osqp_workspace import _OSQPWorkspace, _SolverOutput

    p = interior_qp()
    A = sp.csc_matrix(np.eye(2))
    ws = _OSQPWorkspace(sp.csc_matrix(np.triu(p.P)), p.q, A, p.lb, p.ub, F.OSQPSettings())
    with caplog.at_level(logging.DEBUG, logger="handctl.forces"):
        x, _, _ = ws.solve()
        x2, _, _ = ws.update_solve(2 * p.lb, 2 * p.ub, A.data)
    out, err = capfd.readouterr()
    np.testing.assert_allclose(x, [-1.0, 0.5], atol=1e-7)
    np.testing.assert_allclose(x2, [-1.0, 0.5], atol=1e-7)
    assert out == "" and err == ""
    lines = [r for r in caplog.records if "Polishing not needed" in r.getMessage()]
    assert len(lines) >= 2, "both calls had the interior optimum OSQP prints its line for"
    assert sys.stdout is not None and not isinstance(sys.stdout, _SolverOutput)


def handctl(*argv, cwd):
    return subprocess.run(
        [sys.executable, "-m", "handctl.cli", *argv], cwd=cwd, capture_output=True, text=True
    )


def test_a_short_demo_prints_its_result_and_a_progress_bar_only(tmp_path):
    r = handctl("demo", "--degrees", "3", "--out", "run", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert len(lines) == 4, lines
    assert lines[0].startswith("rotation ") and lines[-1] == "-> run"
    # the line that says how far it turned and, if it stopped, why
    assert lines[-2].startswith("Turned ") and " deg of 3" in lines[-2]
    # stderr: the tqdm bar only (carriage-return updates of "demo: ...")
    for line in r.stderr.replace("\r", "\n").splitlines():
        assert not line.strip() or line.startswith("demo:"), line
    assert (tmp_path / "run" / "summary.json").is_file()
    # -v: handctl says where the initial grasp came from
    r = handctl("-v", "demo", "--degrees", "3", "--out", "run", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "handctl: INFO: initial grasp" in r.stderr
