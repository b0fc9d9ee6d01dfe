"""The public API as a user's code sees it, checked by mypy in strict mode (``.ci/run``), never run.

Each line uses a name of ``import handctl as hc`` the way the README and the API pages do; a
renamed class, a changed signature or a lost annotation of the public API fails the check.
"""

from __future__ import annotations

import numpy as np

import handctl as hc


def quick_start() -> float:
    hand: hc.HandModel = hc.mounted_hand("shadow")
    cfg: hc.HandConfiguration = hand.configuration()
    cfg.update(hand.neutral())
    p_world_tip: np.ndarray = cfg.tip_position("ff")
    grasp: hc.SphereGrasp = hc.synthesize_sphere_grasp(hand, 0.025)
    ctrl = hc.LocalManipulationController(hand, 0.005, hc.ControlParams(), q_rest=grasp.q)
    ctrl.reset(grasp.q)
    planner = hc.CentroidForcePlanner(hc.CentroidParams())
    plan: hc.ForcePlan = planner.plan(grasp.p_world_contact, np.zeros(6))
    gait_params = hc.GaitParams()
    assert gait_params.order
    return float(np.linalg.norm(p_world_tip)) + float(plan.magnitudes.sum())


def a_plant() -> hc.Plant:
    plant: hc.Plant = hc.make_plant("geometric", hand="shadow")
    return plant


def errors() -> str:
    try:
        hc.load_hand("no-such-hand")
    except hc.HandModelError as exc:
        return str(exc)
    except hc.HandctlError:
        raise
    return hc.__version__
