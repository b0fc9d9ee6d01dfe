"""`handctl bench forces`: the rows, the accuracy against quadprog, the peers, without ProxQP."""

from __future__ import annotations

import numpy as np
import pytest
import qpsolvers

from handctl.benchmarks import bench_forces as B

pytestmark = pytest.mark.skipif(
    not {"daqp", "quadprog"} <= set(qpsolvers.available_solvers), reason="needs handctl[bench]"
)


def _sequence(count: int = 12) -> list[tuple]:
    """A short stand-in for the recorded closed loop: hand-like grasps of the sphere with 4
    and 3 passive contacts, the weight at the centre (main planner and handoff planner)."""
    rng = np.random.default_rng(7)
    f = B.MASS * B.GRAVITY
    out = []
    for k in range(count):
        p, n = B.hand_grasp(rng)
        if k % 2:
            p, n = p[1:], n[1:]
        w = np.concatenate((f, np.cross(-p.mean(axis=0), f)))
        out.append(("main" if k % 3 else "handoff", p, n, f, w))
    return out


def test_rows_report_the_deviation_from_quadprog_and_the_fastest_peer():
    rows, ratios, details = B.timing_rows(_sequence(), 1)
    names = {r.name for r in rows}
    for planner, ours in B.DEFAULT_PATH.items():
        for nc in (3, 4):
            assert f"{planner}/{nc}c/{ours}" in names
            assert any(k.startswith(f"{planner}/{nc}c: {ours} / fastest peer") for k in ratios)
    for name, d in details.items():
        assert d["equal_accuracy"], (name, d["max_force_deviation_from_quadprog_N"])
    if "proxqp" in qpsolvers.available_solvers:
        assert "friction-cone/4c/proxqp-direct" in names
        assert "centroid/3c/qpsolvers-proxqp" in names
    targets = B.check_targets(rows)
    assert "friction-cone/4c/active-set <= fastest peer" in targets


def test_without_proxsuite_the_proxqp_rows_are_skipped_with_a_note(monkeypatch, capsys):
    without = [s for s in qpsolvers.available_solvers if s != "proxqp"]
    monkeypatch.setattr(qpsolvers, "available_solvers", without)
    monkeypatch.setattr(B, "QP_SOLVERS", [s for s in B.QP_SOLVERS if s != "proxqp"])
    rows, _, _ = B.timing_rows(_sequence(6), 1)
    assert not any("proxqp" in r.name for r in rows)
    assert "proxsuite is not installed" in capsys.readouterr().out
