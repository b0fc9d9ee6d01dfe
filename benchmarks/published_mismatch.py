"""How the published Shadow Hand MJCF differs from the model the controller keeps (our URDF).

``python -m handctl.benchmarks.published_mismatch`` (needs the ``handctl[published]`` extra)
prints, for our MuJoCo plant and the published one side by side, both with the coupled hand:

- kinematics: the largest distance [m] between MuJoCo's pad centres and Pinocchio's over 20
  configurations (zero and 19 seeded random ones on the coupling);
- at the grasp: the Fig. 5 experiment's initial grasp (and optimum 2 of its search), held at
  constant joint targets on the frozen sphere for 1 s (noise off): per finger, the distance
  [mm] of MuJoCo's pad centre from Pinocchio's at the *commanded* q (what the controller
  predicts), the largest joint error [mrad] and J1's distance from the coupling line [mrad];
- actuator lag: a free index finger (object far away), the J2 target stepped 0.05 -> 0.5 rad:
  the time [ms] to 90 % of the step and the error [mrad] left after 1 s.

sim/README.md ("The published Shadow Hand") quotes the figures.
"""

from __future__ import annotations

import numpy as np

from handctl.benchmarks.harness import PLANTS, build, hand_setup
from handctl.plant import Command
from handctl.sim import SensorNoise, make_plant, mounted_hand


def kinematic_offset(backend: str, n: int = 20) -> float:
    """Largest |p_mujoco - p_pinocchio| [m] of the pad centres over ``n`` configurations."""
    hand = mounted_hand("shadow", coupled=True)
    plant = make_plant(backend, hand=hand, noise=SensorNoise.off())
    rng = np.random.default_rng(20261222)
    worst = 0.0
    for k in range(n):
        q_a = rng.uniform(hand.lower_a, hand.upper_a) if k else np.zeros(hand.na)
        q = hand.full_q(q_a)
        plant.set_q(q)
        offset = plant.tip_positions() - hand.configuration(q).tip_positions()
        worst = max(worst, float(np.max(np.abs(offset))))
    return worst


def at_the_grasp(plant_name: str, optimum: int | None = None, seconds: float = 1.0) -> dict:
    """Pad offsets [m], joint errors and J1 off its coupling [rad] after ``seconds`` of constant
    targets at the initial grasp of Fig. 5 (``optimum``: another local optimum of its search,
    :class:`handctl.benchmarks.harness.Setup` ``grasp_optimum``; object frozen, noise off)."""
    setup = hand_setup(
        "shadow", coupled=True, plant=plant_name, noise="none", grasp_optimum=optimum
    )
    hand, grasp, plant, _ = build(setup, seed=0)
    q = hand.full_q(hand.actuated_q(grasp.q))
    plant.reset(q, seed=0)  # at the grasp, on the experiment's object pose
    for _ in range(round(seconds / plant.control_dt)):
        plant.step(Command(q))
    obs = plant.observe()
    offsets = np.linalg.norm(plant.tip_positions() - hand.configuration(q).tip_positions(), axis=1)
    follower = [hand.joint_names.index(c.follower) for c in hand.description.couplings]
    leader = [hand.joint_names.index(c.leader) for c in hand.description.couplings]
    ratio = np.array([c.ratio for c in hand.description.couplings])
    off_coupling = obs.q[follower] - ratio * obs.q[leader]
    return {
        "fingers": hand.finger_names,
        "pad_offset_m": offsets,
        "joint_error_max_rad": float(np.max(np.abs(obs.q - q))),
        "j1_off_coupling_max_rad": float(np.max(np.abs(off_coupling))),
        "f_normal_N": obs.f_normal,
    }


def step_response(backend: str, joint: str = "rh_FFJ2", q0: float = 0.05, q1: float = 0.5):
    """(time to 90 % [s], error after 1 s [rad]) of a free finger's J2 target step."""
    hand = mounted_hand("shadow", coupled=True)
    T_far = np.eye(4)
    T_far[:3, 3] = (0.0, 0.0, -1.0)  # the object out of reach
    plant = make_plant(backend, hand=hand, noise=SensorNoise.off(), T_world_object=T_far)
    a = hand.actuated_names.index(joint)
    j = hand.joint_names.index(joint)
    q_a = np.clip(np.zeros(hand.na), hand.lower_a, hand.upper_a)
    q_a[a] = q0
    plant.reset(hand.full_q(q_a))
    for _ in range(round(0.5 / plant.control_dt)):  # settle at q0
        plant.step(Command(hand.full_q(q_a)))
    q_a[a] = q1
    target = hand.full_q(q_a)
    t90 = None
    steps = round(1.0 / plant.control_dt)
    start = plant.observe().q[j]
    for k in range(steps):
        plant.step(Command(target))
        qj = plant.observe().q[j]
        if t90 is None and qj - start >= 0.9 * (q1 - start):
            t90 = (k + 1) * plant.control_dt
    return t90, float(q1 - plant.observe().q[j])


def main() -> None:
    backends = {name: PLANTS[name] for name in ("mujoco", "published")}
    print("kinematics: largest pad-centre distance MuJoCo - Pinocchio over 20 configurations")
    for name, backend in backends.items():
        print(f"  {name:10s} {kinematic_offset(backend):.2e} m")
    print("at the Fig. 5 grasp (constant targets, frozen sphere, 1 s): pad centre - Pinocchio's")
    print("  (the chosen grasp puts M and R through each other; optimum 2 keeps them apart)")
    for name, optimum in [(n, k) for k in (None, 2) for n in backends]:
        r = at_the_grasp(name, optimum)
        pads = ", ".join(
            f"{f} {d * 1e3:.2f}" for f, d in zip(r["fingers"], r["pad_offset_m"], strict=True)
        )
        forces = ", ".join(f"{f:.2f}" for f in r["f_normal_N"])
        label = "chosen" if optimum is None else f"opt. {optimum}"
        print(
            f"  {name:10s} {label} [mm] {pads};"
            f" joint error max {r['joint_error_max_rad'] * 1e3:.1f} mrad;"
            f" J1 off coupling max {r['j1_off_coupling_max_rad'] * 1e3:.1f} mrad;"
            f" forces [N] {forces}"
        )
    print("actuator lag: free FFJ2 target 0.05 -> 0.5 rad")
    for name, backend in backends.items():
        t90, err = step_response(backend)
        t90_text = "never" if t90 is None else f"{t90 * 1e3:.0f} ms"
        print(f"  {name:10s} 90 % in {t90_text}, error after 1 s {err * 1e3:.1f} mrad")


if __name__ == "__main__":
    main()
