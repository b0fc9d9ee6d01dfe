"""Simulation benchmark: the MuJoCo plant alone, hand and object in contact.

Scene: the palm-down Shadow Hand (or ``--hand allegro``) holding the default 5 cm sphere with T,
F, M and R (a :func:`handctl.sim.find_grasp` posture pressed 1 mm into the surface), paper noise on.
With ``--frozen`` (the default) the object is welded in place, so the contacts persist however
long the timing runs; ``--released`` lets the fingers hold it (contacts may slowly change).

Rows (median / p95 per call, in microseconds):
- ``mujoco/step``: one control period (``control_dt / timestep`` = 5 physics steps of 1 ms);
- ``mujoco/mj_step (bare)``: the same physics steps called on the same model directly
  (``mujoco.mj_step(model, data, nstep)``), the plant's wrapper left out; timed taking turns
  with ``mujoco/step`` call by call (timed one after the other on a loaded machine the pair's
  ratio read 1.76, taking turns 1.04-1.05);
- ``mujoco/observe``: contact sensing (the compiled merge per finger, ``handctl.sim.kernels``)
  plus noise;
- ``mujoco/step+observe``: one control cycle's worth of plant;
- ``mujoco/truth``: the ground truth (for logs); ``truth(after observe)``: the same once
  ``observe()`` has merged this state's contacts (they are cached per physics state);
- ``geometric/step+observe``: the same cycle on the geometric plant;
- ``published/step+observe``: the same cycle on the published Shadow Hand MJCF (Shadow only,
  when the ``handctl[published]`` extra is installed; the coupled hand, the same posture
  projected onto the coupling);
- ``drake/step+observe``: the same cycle on the Drake plant (our URDF in pydrake, SAP, point
  contact, when the ``handctl[drake]`` extra is installed; the same hand and posture as the
  MuJoCo rows); ``drake-hydroelastic/step+observe``: the same with its hydroelastic pads.
``realtime_factor`` = ``control_dt`` / median(step+observe); target >= 20 on one core
(``realtime_factors``: every backend's).

Run: ``handctl bench sim [--json FILE] [--n N] [--hand shadow|allegro] [--released]``.
"""

from __future__ import annotations

from handctl.benchmarks.common import (
    print_table,
    report,
    time_call,
    time_calls_interleaved,
    write_json,
)
from handctl.cli.args import file_path, integer, standalone
from handctl.plant import Command
from handctl.sim import GeometricPlant, MujocoPlant, find_grasp, mounted_hand

TARGET_REALTIME_FACTOR = 20.0


def _setup(plant, grasp, frozen: bool) -> None:
    plant.reset(grasp.q, seed=0)
    plant.apply(Command(grasp.q))
    for _ in range(40):  # 0.2 s: the fingers settle on the object
        plant.step()
    if not frozen:
        plant.release_object()
        for _ in range(40):
            plant.step()


def add_arguments(parser) -> None:
    """The options of ``handctl bench sim``."""
    parser.add_argument("--json", type=file_path, metavar="FILE", help="write the report to FILE")
    parser.add_argument("--n", type=integer(1, 10**7), default=2000, help="timed calls per row")
    parser.add_argument(
        "--hand", default="shadow", choices=("shadow", "allegro"), help="the simulated hand"
    )
    group = parser.add_mutually_exclusive_group()
    group.add_argument(
        "--frozen",
        dest="frozen",
        action="store_true",
        default=True,
        help="the object frozen in place (default)",
    )
    group.add_argument(
        "--released", dest="frozen", action="store_false", help="the object free under gravity"
    )


def run(argv: list[str] | None = None):
    """``handctl bench sim`` with the options ``argv``."""
    return main(standalone("handctl bench sim", __doc__, add_arguments).parse_args(argv))


def main(args):

    hand = mounted_hand(args.hand)
    plant = MujocoPlant(hand)
    grasp = find_grasp(hand, plant.object, plant.T_world_object0, squeeze=0.001)
    _setup(plant, grasp, args.frozen)
    n, warmup = args.n, min(200, args.n)

    def cycle():
        plant.step()
        return plant.observe()

    def fresh_observe():
        plant._sensed = False  # as after a step: merge the contacts anew
        return plant.observe()

    def fresh_truth():
        plant._sensed = False
        return plant.truth()

    import mujoco  # the bare physics step of the same model, beside the plant's

    def bare_step():
        mujoco.mj_step(plant.model, plant.data, plant.n_substeps)

    # the plant's step and the bare one take turns (the same load, the same state)
    results = [
        *time_calls_interleaved(
            {"mujoco/step": plant.step, "mujoco/mj_step (bare)": bare_step}, n=n, warmup=warmup
        ),
        time_call("mujoco/observe", fresh_observe, n=n, warmup=warmup),
        time_call("mujoco/step+observe", cycle, n=n, warmup=warmup),
        time_call("mujoco/truth", fresh_truth, n=n, warmup=warmup),
        time_call("mujoco/truth(after observe)", plant.truth, n=n, warmup=warmup),
    ]
    truth = plant.truth()
    contacts = int(truth.in_contact.sum())

    geometric = GeometricPlant(hand)
    _setup(geometric, grasp, frozen=True)

    def geometric_cycle():
        geometric.step()
        return geometric.observe()

    results.append(time_call("geometric/step+observe", geometric_cycle, n=n, warmup=warmup))
    published = _published_plant(args.hand, grasp)
    if published is not None:

        def published_cycle():
            published.step()
            return published.observe()

        results.append(time_call("published/step+observe", published_cycle, n=n, warmup=warmup))
    drake = None
    for label, contact_model in (
        ("drake", None),
        ("drake-hydroelastic", "hydroelastic_with_fallback"),
    ):
        drake_plant = _drake_plant(hand, grasp, args.frozen, contact_model)
        if drake_plant is None:
            break
        drake = drake or drake_plant

        def drake_cycle(plant=drake_plant):
            plant.step()
            return plant.observe()

        # Drake's cycle is 10-100x MuJoCo's: a tenth of the calls (at least 20) keeps it short
        n_drake = max(20, n // 10)
        results.append(
            time_call(f"{label}/step+observe", drake_cycle, n=n_drake, warmup=min(warmup, n_drake))
        )
    by_name = {r.name: r for r in results}
    cycle_us = by_name["mujoco/step+observe"].median_us
    realtime = plant.control_dt / (cycle_us * 1e-6)
    physics_rate = plant.n_substeps / (by_name["mujoco/step"].median_us * 1e-6)
    ratios = {
        "mujoco/geometric step+observe": cycle_us / by_name["geometric/step+observe"].median_us,
        "mujoco observe/step": by_name["mujoco/observe"].median_us
        / by_name["mujoco/step"].median_us,
        "mujoco step/bare mj_step": by_name["mujoco/step"].median_us
        / by_name["mujoco/mj_step (bare)"].median_us,
    }
    realtime_factors = {
        name.split("/")[0]: plant.control_dt / (r.median_us * 1e-6)
        for name, r in by_name.items()
        if name.endswith("step+observe")
    }
    if published is not None:
        ratios["published/mujoco step+observe"] = (
            by_name["published/step+observe"].median_us / cycle_us
        )
    if drake is not None:
        for label in ("drake", "drake-hydroelastic"):
            ratios[f"{label}/mujoco step+observe"] = (
                by_name[f"{label}/step+observe"].median_us / cycle_us
            )
    data = report(
        "sim",
        results,
        ratios,
        hand=args.hand,
        object=plant.object.shape,
        frozen=args.frozen,
        control_dt=plant.control_dt,
        timestep=plant.settings.timestep,
        substeps=plant.n_substeps,
        fingers_in_contact=contacts,
        contacts=int(plant.data.ncon),
        dropped=bool(truth.dropped),
        mujoco_warnings=int(plant.stats["mujoco_warnings"]),
        realtime_factor=realtime,
        realtime_factors=realtime_factors,
        control_steps_per_second=1e6 / cycle_us,
        physics_steps_per_second=physics_rate,
        target={"realtime_factor": TARGET_REALTIME_FACTOR},
    )
    print_table(results, ratios)
    print(
        f"realtime factor (step+observe): {realtime:.1f}x "
        f"(target >= {TARGET_REALTIME_FACTOR:.0f}x); "
        f"{1e6 / cycle_us:.0f} control steps/s, {physics_rate:.0f} physics steps/s; "
        f"{contacts} fingers in contact, {plant.data.ncon} contacts"
    )
    print(
        "realtime factors: "
        + ", ".join(f"{name} {value:.1f}x" for name, value in realtime_factors.items())
    )
    if args.json:
        write_json(data, args.json)
    return data


if __name__ == "__main__":
    run()


def _drake_plant(hand, grasp, frozen: bool, contact_model: str | None = None):
    """The Drake plant (its default contact model, or ``contact_model``) at ``grasp`` on the
    sphere, settled as the MuJoCo one; None without the extra."""
    import importlib.util

    if importlib.util.find_spec("pydrake") is None:
        return None
    from handctl.sim.drake_plant import DrakePlant, DrakeSettings

    settings = (
        DrakeSettings() if contact_model is None else DrakeSettings(contact_model=contact_model)
    )
    plant = DrakePlant(hand, settings=settings)
    _setup(plant, grasp, frozen)
    return plant


def _published_plant(hand_name: str, grasp):
    """The published Shadow Hand at ``grasp`` on the frozen sphere, settled; None without the
    extra or for another hand."""
    import importlib.util

    from handctl.sim.published import PACKAGE, PublishedShadowPlant

    if hand_name != "shadow" or importlib.util.find_spec(PACKAGE) is None:
        return None
    hand = mounted_hand("shadow", coupled=True)
    plant = PublishedShadowPlant(hand)
    q = hand.full_q(hand.actuated_q(grasp.q))
    plant.reset(q, seed=0)
    plant.apply(Command(q))
    for _ in range(40):
        plant.step()
    return plant
