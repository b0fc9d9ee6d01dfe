"""The mass the force planner compensates, corrected online from the tracked pose's sag
(``ControlParams.sag_gain``, issue 25): its law, its wiring in the control cycle, and that it
leaves a hold that does not sink alone."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from handctl.controller.control import ControlParams
from handctl.controller.force_plan import ForcePlan
from handctl.errors import ParameterError
from handctl.forces import CentroidForcePlanner, CentroidParams

DT = 0.005


def _force_plan(**changes) -> ForcePlan:
    params = ControlParams(**changes)
    planner = CentroidForcePlanner(CentroidParams(f_min=params.f_min, f_max=params.f_max))
    return ForcePlan(planner, params, nf=5, dt=DT)


def _at(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def test_the_mass_grows_with_the_sag_beyond_the_deadband_at_the_gain():
    plan = _force_plan(sag_gain=30.0)
    target = _at()
    for _ in range(200):  # 1 s, 3 mm below the target
        plan._observe_sag(_at(z=-0.003), target)
    assert plan.mass == pytest.approx(0.01 + 30.0 * (0.003 - 0.001) * 1.0, rel=1e-9)
    np.testing.assert_allclose(plan.f_ext, plan.mass * np.array([0.0, 0.0, -9.81]), rtol=1e-12)
    grown = plan.mass
    plan._observe_sag(_at(z=-0.0009), target)  # within the deadband
    plan._observe_sag(_at(x=0.02, y=-0.02), target)  # across gravity
    assert plan.mass == grown
    plan.reset()
    assert plan.mass == 0.01 and plan.f_ext[2] == pytest.approx(-0.0981)


def test_the_correction_follows_gravity_and_stays_within_its_bounds():
    g = (9.81, 0.0, 0.0)  # a hand mounted fingers-down: gravity along world x
    plan = _force_plan(sag_gain=30.0, gravity_world=g, sag_max=0.2)
    for _ in range(10):
        plan._observe_sag(_at(z=-0.01), _at())  # along world z: not along gravity
    assert plan.mass == 0.01
    for _ in range(20_000):  # far along gravity for 100 s: the cap
        plan._observe_sag(_at(x=0.01), _at())
    assert plan.mass == pytest.approx(0.01 + 0.2)
    for _ in range(20_000):  # risen: the estimate falls, never below 0
        plan._observe_sag(_at(x=-0.01), _at())
    assert plan.mass == 0.0 and np.all(plan.f_ext == 0.0)


@pytest.mark.parametrize("name", ["sag_gain", "sag_deadband", "sag_max"])
@pytest.mark.parametrize("value", [-1.0, float("nan"), "1", None])
def test_bad_sag_parameters_are_named(name, value):
    with pytest.raises(ParameterError, match=name):
        ControlParams(**{name: value})


def _recorded_run(monkeypatch, condition: str, seed: int, control: ControlParams):
    """run_fig5 on a campaign condition with every call of the observer recorded:
    (sag along gravity [m], mass before, mass after)."""
    from handctl.benchmarks.exp_fig5 import run_fig5
    from handctl.benchmarks.trials import setup_of
    from handctl.run.scenarios import Fig5Params
    from handctl.run.sweep import CONDITIONS

    calls = []
    observe = ForcePlan._observe_sag

    def recorded(self, T_object, T_target):
        before = self.mass
        observe(self, T_object, T_target)
        sag = float((T_object[:3, 3] - T_target[:3, 3]) @ self._down)
        calls.append((sag, before, self.mass))

    monkeypatch.setattr(ForcePlan, "_observe_sag", recorded)
    setup = dataclasses.replace(setup_of(CONDITIONS[condition]), control=control)
    summary = run_fig5(seed, setup, Fig5Params(angle=np.deg2rad(5.0)))
    return summary, np.array(calls).reshape(-1, 3)


def test_in_the_loop_the_mass_moves_only_where_the_tracked_object_sinks(monkeypatch):
    """MuJoCo, the cylinder across the fingers (the hold that sinks): every cycle with two
    passive contacts the observer sees the tracked pose against the target; the mass moves
    exactly where the sag passes the deadband, by the gain's step, and the summary reports the
    mass the planner ended with."""
    from handctl.benchmarks.harness import FIG5_CONTROL_SAG

    control = FIG5_CONTROL_SAG
    p = control
    moved_any = False
    for seed in (2, 4):  # tuning seeds on which the cylinder sinks
        summary, calls = _recorded_run(monkeypatch, "cylinder", seed, control)
        assert len(calls) > 200
        sag, before, after = calls.T
        excess = np.sign(sag) * np.maximum(np.abs(sag) - p.sag_deadband, 0.0)
        expected = np.clip(before + p.sag_gain * excess * DT, 0.0, p.mass_estimate + p.sag_max)
        np.testing.assert_allclose(after, expected, rtol=0, atol=1e-12)
        still = np.abs(sag) <= p.sag_deadband
        assert np.all(after[still] == before[still])
        moved_any |= bool(np.any(after != before))
        assert summary["mass_compensated_kg"] == pytest.approx(after[-1])
    assert moved_any  # the cylinder does sink past 1 mm on these seeds


def test_a_hold_that_does_not_sink_is_left_as_it_is(monkeypatch):
    """The paper's sphere sinks ~0.1 mm at most, ten times less than the deadband: with the
    observer on, its run is the run without it, to the bit."""
    from handctl.benchmarks.harness import FIG5_CONTROL, FIG5_CONTROL_SAG

    on, calls = _recorded_run(monkeypatch, "paper", 0, FIG5_CONTROL_SAG)
    assert len(calls) > 200 and np.all(calls[:, 2] == FIG5_CONTROL.mass_estimate)
    assert np.abs(calls[:, 0]).max() < 0.5 * FIG5_CONTROL_SAG.sag_deadband
    off, _ = _recorded_run(monkeypatch, "paper", 0, FIG5_CONTROL)
    for key in ("rotation_rad", "position_error_max_m", "orientation_error_max_rad"):
        assert on[key] == off[key]
