"""Trial functions of the robustness campaign (``handctl sweep``, :mod:`handctl.run.sweep`).

A trial takes a condition (the parameters of :data:`handctl.run.sweep.CONDITIONS`: object shape,
size, mass, friction, noise factor, sensing faults, model mismatch) and a seed, runs one
experiment, and returns its figures with ``success`` = no drop and at least 90 % of the
commanded rotation, measured on the simulator's truth.

- :func:`fig5_trial`: the paper's Fig. 5 (grasp, release, relax R, rotate 5° with T, F, M);
  the local manipulation controller alone. A few seconds each.
- :func:`gait_trial`: the finger gait (``handctl demo``) to a goal rotation; ~15 s each.
"""

from __future__ import annotations

import numpy as np

from handctl.benchmarks.harness import Setup

#: a sensing fault window is given relative to this schedule time in the sweep's grids; the
#: gait's rotation starts later, so its windows are shifted by GAIT_FAULT_SHIFT [s]
GAIT_FAULT_SHIFT = 4.0
SUCCESS_FRACTION = 0.9


def setup_of(condition: dict, base: Setup | None = None) -> Setup:
    """The experiment Setup a condition describes, on ``base`` (the Fig. 5 Setup if None)."""
    import dataclasses

    from handctl.sim.sensing import Dropout

    c = dict(condition)
    faults = dict(c.get("faults") or {})
    if "dropouts" in faults:
        faults["dropouts"] = tuple(Dropout(**d) for d in faults["dropouts"])
    if "position_bias" in faults:
        faults["position_bias"] = tuple(faults["position_bias"])
    return dataclasses.replace(
        base or Setup(),
        shape=c.get("shape", "sphere"),
        diameter=float(c.get("diameter", 0.05)),
        length=float(c.get("length", 0.06)),
        mass=float(c.get("mass", 0.05)),
        friction=float(c.get("friction", 1.0)),
        noise=float(c.get("noise", 1.0)),
        faults=faults,
        link_scale_error=float(c.get("link_scale_error", 0.0)),
        exponent=float(c.get("exponent", 4.0)),
        long_axis=c.get("long_axis", "x"),
        object_rotation=tuple(float(v) for v in c.get("object_rotation", (0.0, 0.0, 0.0))),
        coupled=bool(c.get("coupled", False)),
    )


def fig5_trial(condition: dict, seed: int, base: Setup | None = None) -> dict:
    from handctl.benchmarks.exp_fig5 import run_fig5
    from handctl.run.scenarios import Fig5Params

    params = Fig5Params(
        angle=np.deg2rad(float(condition.get("degrees", 5.0))), axis=condition.get("axis", "x")
    )
    s = run_fig5(seed, setup_of(condition, base), params)
    ok = (not s["dropped"]) and s["rotation_rad"] >= SUCCESS_FRACTION * s["angle_rad"]
    keep = (
        "rotation_rad",
        "angle_rad",
        "position_error_max_m",
        "orientation_error_max_rad",
        "dropped",
        "contacts_lost",
        "true_contact_lost",
        "realtime_factor",
        "slip_cycles",
        "grip_factor",
        "slip_speed_max_m_s",
        "grasp_extension_s",
        "grasp_adjustments",
        "grasp_accepted",
    )
    return {"success": bool(ok), **{k: s[k] for k in keep}}


def fig5_trial_grip_5n(condition: dict, seed: int) -> dict:
    """:func:`fig5_trial` with the raised grip allowed up to 5 N
    (:data:`~handctl.benchmarks.harness.FIG5_CONTROL_GRIP_5N`, issue 25's option)."""
    from handctl.benchmarks.harness import FIG5_CONTROL_GRIP_5N

    return fig5_trial(condition, seed, Setup(control=FIG5_CONTROL_GRIP_5N))


def fig5_trial_grip_5n_100g(condition: dict, seed: int) -> dict:
    """:func:`fig5_trial` with the raised grip up to 5 N and the planner compensating 100 g
    (:data:`~handctl.benchmarks.harness.FIG5_CONTROL_GRIP_5N_100G`, issue 25's option)."""
    from handctl.benchmarks.harness import FIG5_CONTROL_GRIP_5N_100G

    return fig5_trial(condition, seed, Setup(control=FIG5_CONTROL_GRIP_5N_100G))


def fig5_trial_cone(condition: dict, seed: int) -> dict:
    """:func:`fig5_trial` with the passive forces planned inside friction cones about the
    measured normals (:data:`~handctl.benchmarks.harness.FIG5_CONTROL_CONE`, issue 25's
    option)."""
    from handctl.benchmarks.harness import FIG5_CONTROL_CONE

    return fig5_trial(condition, seed, Setup(control=FIG5_CONTROL_CONE))


def fig5_trial_noise_following(condition: dict, seed: int) -> dict:
    """:func:`fig5_trial` with slip thresholds that follow the measured noise
    (:data:`~handctl.benchmarks.harness.FIG5_CONTROL_NOISE_FOLLOWING`)."""
    from handctl.benchmarks.harness import FIG5_CONTROL_NOISE_FOLLOWING

    return fig5_trial(condition, seed, Setup(control=FIG5_CONTROL_NOISE_FOLLOWING))


#: the option of issue 22's fourth round: the gait's grasp with the sphere's centre this far [m]
#: inside F, M and R's contact triangle seen along gravity (``Setup.grasp_support``), found in
#: this many starts
GAIT_SUPPORT, GAIT_SUPPORT_STARTS = 0.004, 24


def gait_support_setup() -> Setup:
    """The demo's Setup with the support grasp (:data:`GAIT_SUPPORT`; the coupled Shadow has
    none: its search found no such grasp in 24 starts)."""
    from handctl.benchmarks.exp_demo import demo_setup

    return demo_setup(grasp_support=GAIT_SUPPORT, grasp_starts=GAIT_SUPPORT_STARTS)


def gait_trial_support(condition: dict, seed: int) -> dict:
    """:func:`gait_trial` from the support grasp (issue 22's fourth round, an option)."""
    return gait_trial(condition, seed, base=gait_support_setup())


#: issue 22's fifth round, an option: the support grasp's gait relocating by lifts beyond
#: 6 mm, on the regularised surface fit (docs/robustness.md)
GAIT_LIFT = {"plan_fit": "regularised", "lift_distance": 0.006}


def gait_trial_lift(condition: dict, seed: int) -> dict:
    """:func:`gait_trial` from the support grasp with :data:`GAIT_LIFT` (issue 22, fifth
    round; an option)."""
    return gait_trial(condition, seed, base=gait_support_setup(), gait=GAIT_LIFT)


def gait_trial(
    condition: dict,
    seed: int,
    degrees: float = 45.0,
    base: Setup | None = None,
    gait: dict | None = None,
) -> dict:
    """The demo's finger gait; the condition may set ``degrees`` (goal), ``axis`` and
    ``step_deg`` (each turn's rotation step [deg]; default :class:`GaitParams`'). ``base``:
    the Setup the condition changes (default: the demo's, :func:`demo_setup`); ``gait``:
    :class:`GaitParams` fields changed."""
    from handctl.benchmarks.exp_demo import demo_setup, run_demo
    from handctl.planning.gait import GaitParams

    condition = dict(condition)
    faults = dict(condition.get("faults") or {})
    if "dropouts" in faults:
        faults["dropouts"] = [
            dict(d, t_start=d["t_start"] + GAIT_FAULT_SHIFT, t_end=d["t_end"] + GAIT_FAULT_SHIFT)
            for d in faults["dropouts"]
        ]
        condition["faults"] = faults
    degrees = float(condition.get("degrees", degrees))
    steps = {}
    if "step_deg" in condition:
        steps["step_angle"] = np.deg2rad(float(condition["step_deg"]))
    gp = GaitParams(axis=condition.get("axis", "x"), **steps, **(gait or {}))
    s = run_demo(seed, degrees, setup_of(condition, base or demo_setup()), gp)
    goal = np.deg2rad(degrees)
    ok = (not s["dropped"]) and s["rotation_rad"] >= SUCCESS_FRACTION * goal
    keep = (
        "rotation_rad",
        "rotation_rate_rad_s",
        "regrasps",
        "dropped",
        "gait_end",
        "gait_failure",
        "contacts_lost",
        "position_error_max_m",
        "orientation_error_max_rad",
        "realtime_factor",
        "drop_detected_at_s",
        "dropped_at_s",
        "explorations_per_finger",
        "slides",
        "lifts",
        "timing",
    )
    periodic = {k: s["periodic"][k] for k in ("cycles_completed", "drift_after_first_median_m")}
    return {"success": bool(ok), "goal_rotation_rad": goal, **{k: s[k] for k in keep}, **periodic}
