"""Paper Fig. 5: grasp, release, relax the ring finger, rotate the sphere with three fingers.

``handctl experiment fig5 --seed S --out DIR [--hand shadow|allegro] [--degrees 5] [--axis x]
[--noise paper|none|K] [--object sphere|ellipsoid|cylinder|superquadric] [--diameter 0.05]
[--length 0.06] [--long-axis x|y|z] [--tilt 0] [--mass 0.05] [--mu 1.0]``

The object (shape, size, mass, friction) is the plant's: the controller is given only a rough
size (the bounding sphere, as a camera gives) to synthesise the grasp it closes from. The
diameter's default is the hand's (``SimHandSpec.object_diameter``: Shadow 5 cm, Allegro 6 cm).

Writes the run folder (DESIGN.md): ``summary.json``, ``fig5a_forces.png``, ``fig5b_pose.png``,
``log.npz``. The errors are truth against target in phase 3 (the relaxing finger's handoff, the
rotation and the hold): ``position_error_max_m``, ``orientation_error_max_rad``.
"""

from __future__ import annotations

import time

import numpy as np
import pinocchio as pin

from handctl.benchmarks.harness import (
    COUPLED_HELP,
    HANDS,
    Setup,
    add_object_options,
    add_plant_option,
    build,
    fig5_params,
    grasp_record,
    hand_setup,
)
from handctl.benchmarks.plots import plot_fig5
from handctl.cli.args import add_rerun, integer, noise, number, run_dir, seed, standalone
from handctl.planning.closing import ClosingGrasp
from handctl.run.episode import Episode, run_folder, write_summary
from handctl.run.scenarios import Fig5Params, Fig5Schedule, pose_errors

PHASE3 = ("relax", "rotate", "hold")
#: a passive finger counts as having lost its contact (by the simulator's truth) when it has no
#: contact for longer than this [s]; single-cycle gaps are MuJoCo's contact set flickering.
TRUE_CONTACT_LOSS_S = 0.02


def longest_run(mask: np.ndarray) -> int:
    """Longest run of True along axis 0 of a (k, n) bool array, over all columns."""
    best = 0
    for column in np.asarray(mask, dtype=bool).T:
        run = 0
        for v in column:
            run = run + 1 if v else 0
            best = max(best, run)
    return best


def run_fig5(
    seed: int = 0,
    setup: Setup | None = None,
    params: Fig5Params | None = None,
    out=None,
    **changes,
) -> dict:
    """Run the experiment; returns the summary (and writes the run folder if ``out``).

    params: the schedule; None: :func:`handctl.benchmarks.harness.fig5_params` of the hand
        with ``changes`` (e.g. ``angle``, ``axis``).
    """
    setup = setup or Setup()
    wall0 = time.perf_counter()
    hand, grasp, plant, ctrl = build(setup, seed)
    params = params or fig5_params(hand, **changes)
    schedule = fig5_schedule(hand, grasp, plant, ctrl, setup, params)
    episode = Episode(plant, ctrl, schedule)
    log = episode.run(params.duration)
    if schedule.extension > 0 and episode.dropped_at is None:
        log = episode.run(schedule.extension)  # the phases after the grasp ran that much later
    wall = time.perf_counter() - wall0
    summary = summarise(log, episode, ctrl, schedule, setup, seed)
    summary["grasp"] = grasp_record(grasp, setup)
    summary["wall_time_s"] = wall
    summary["realtime_factor"] = summary["sim_time_s"] / episode.wall_time_s
    if out is not None:
        with run_folder(out) as folder:
            write_summary(folder, summary)
            log.save(folder / "log.npz")
            plot_fig5(log, schedule, folder)
    return summary


def fig5_schedule(hand, grasp, plant, ctrl, setup: Setup, params: Fig5Params) -> Fig5Schedule:
    """The experiment's schedule, with the closing grasp's acceptance if ``setup.closing``
    (call right after :func:`~handctl.benchmarks.harness.build`: the controller's joint
    targets are then the pre-grasp posture the fingers back off to)."""
    closing = None
    if setup.closing is not None:
        holding = tuple(f for f in params.grasp_fingers if f != params.relax_finger)
        closing = ClosingGrasp(
            hand,
            grasp.fingers,
            grasp.p_world_contact,
            grasp.radius,
            (params.grasp_fingers, holding),
            ctrl.q_cmd.copy(),
            setup.closing,
            n_world_planned=grasp.n_world_contact,
        )
    return Fig5Schedule(plant, hand, params, closing)


def rotation_about(T: np.ndarray, T0: np.ndarray, axis_world: np.ndarray) -> np.ndarray:
    """Rotation angle [rad] about ``axis_world`` of poses (k, 4, 4) relative to T0."""
    return np.array([pin.log3(T0[:3, :3].T @ Tk[:3, :3]) @ (T0[:3, :3].T @ axis_world) for Tk in T])


def summarise(log, episode, ctrl, schedule, setup, seed) -> dict:
    phase = log["phase"]
    m = np.isin(phase, PHASE3)
    dp, dr = pose_errors(log["T_true"][m], log["T_target"][m]) if m.any() else (np.nan, np.nan)
    gap = 0.0
    if m.any():
        held = log["roles"][m] == 1  # passive fingers
        gap = longest_run(held & ~log["true_in_contact"][m]) * episode.plant.control_dt
    rotation = 0.0
    rot_phase = np.flatnonzero(phase == "rotate")
    if len(rot_phase):
        T = log["T_true"]
        rotation = float(rotation_about(T[-1:], T[rot_phase[0]], schedule.axis_world)[0])
    return {
        "seed": seed,
        "hand": setup.hand,
        "object": {
            "shape": setup.shape,
            "diameter_m": setup.diameter,
            "length_m": setup.length if setup.shape != "sphere" else None,
            "mass_kg": setup.mass,
        },
        "rotation_rad": rotation,
        "noise": setup.noise,
        "coupled": setup.coupled,
        "plant": setup.plant,
        "plant_files": getattr(episode.plant, "assets", None),
        "uncoupled_targets": int(episode.plant.stats.get("uncoupled_targets", 0)),
        "angle_rad": schedule.params.angle,
        "position_error_max_m": float(np.max(dp)),
        "orientation_error_max_rad": float(np.max(dr)),
        "position_error_final_m": float(dp[-1]) if m.any() else None,
        "orientation_error_final_rad": float(dr[-1]) if m.any() else None,
        "dropped": episode.dropped_at is not None,
        "dropped_at_s": episode.dropped_at,
        "contacts_lost": int(ctrl.stats["lost_contacts"]),
        "true_contact_gap_max_s": gap,
        "true_contact_lost": bool(gap > TRUE_CONTACT_LOSS_S),
        "other_link_contacts_max": int(np.max(log["other_contacts"])),
        "rejected_observations": int(ctrl.stats["rejected_observations"]),
        "force_plan_status": dict(ctrl.stats["plan_status"]),
        "slip_cycles": int(ctrl.slip.events),
        "grip_factor": float(ctrl.slip.grip),
        "slip_speed_max_m_s": float(ctrl.slip.max_speed),
        "slip_common_speed_max_m_s": float(ctrl.slip.max_common_speed),
        "sim_time_s": episode.sim_time_s,
        "grasp_radius_m": float(schedule.closing.length) if schedule.closing else None,
        "grasp_extension_s": float(schedule.extension),
        "grasp_accepted": bool(schedule.closing.accepted) if schedule.closing else None,
        "grasp_adjustments": int(schedule.closing.adjustments) if schedule.closing else 0,
        "grasp_stability_ratios": [float(r) for r in schedule.closing.ratios]
        if schedule.closing
        else [],
        "grasp_lean_excess_rad": [float(r) for r in schedule.closing.lean_excesses]
        if schedule.closing
        else [],
    }


def add_arguments(parser) -> None:
    """The options of ``handctl experiment fig5``."""
    parser.add_argument("--seed", type=seed, default=0, help="seed of the sensor noise")
    parser.add_argument("--out", type=run_dir, default="runs/fig5", help="run folder to write")
    parser.add_argument(
        "--hand",
        default="shadow",
        choices=HANDS,
        help="the hand, with its object (Shadow 5 cm, Allegro 6 cm sphere; sim/scene.py)",
    )
    parser.add_argument(
        "--degrees", type=number(0, 30, "deg", True), default=5.0, help="rotation [deg]"
    )
    parser.add_argument(
        "--axis", default="x", choices=("x", "y", "z"), help="rotation axis in the hand frame"
    )
    parser.add_argument(
        "--noise",
        type=noise,
        default="paper",
        help="sensor noise: paper, none or a factor on the paper's",
    )
    add_object_options(parser)
    parser.add_argument(
        "--long-axis",
        default="x",
        choices=("x", "y", "z"),
        help="hand axis an ellipsoid's or a cylinder's long axis lies along (z: the fingers')",
    )
    parser.add_argument(
        "--tilt",
        type=number(-180, 180, "deg"),
        default=0.0,
        help="the object turned about the hand's x axis [deg] (45: the cube's edge to the palm)",
    )
    parser.add_argument(
        "--mass", type=number(0.005, 0.5, "kg"), default=0.05, help="object mass [kg]"
    )
    parser.add_argument(
        "--mu", type=number(0.05, 2.0, ""), default=1.0, help="object friction coefficient [-]"
    )
    parser.add_argument(
        "--seeds",
        type=integer(1, 1000),
        default=1,
        help="run seeds SEED..SEED+N-1 (run folders OUT/seedK)",
    )
    parser.add_argument("--coupled", action="store_true", help=COUPLED_HELP)
    add_plant_option(parser)
    add_rerun(parser)


def run(argv: list[str] | None = None):
    """``handctl experiment fig5`` with the options ``argv``."""
    return main(standalone("handctl experiment fig5", __doc__, add_arguments).parse_args(argv))


def main(args):
    options = {"diameter": args.diameter}
    setup = hand_setup(
        args.hand,
        noise=args.noise,
        shape=args.object,
        length=args.length,
        mass=args.mass,
        friction=args.mu,
        long_axis=args.long_axis,
        object_rotation=(float(np.deg2rad(args.tilt)), 0.0, 0.0),
        coupled=args.coupled,
        plant=args.plant,
        **{k: v for k, v in options.items() if v is not None},
    )
    rows = []
    for k in range(args.seeds):
        seed = args.seed + k
        out = args.out if args.seeds == 1 else f"{args.out}/seed{seed}"
        # the schedule's fingers by role: the hand's ring finger relaxes (fig5_params)
        s = run_fig5(seed, setup, None, out, angle=np.deg2rad(args.degrees), axis=args.axis)
        rows.append(s)
        if args.rerun:
            from handctl.run.replay import save_into

            save_into(out)
        print(
            f"seed {seed}: position error max {s['position_error_max_m'] * 1e3:.3f} mm, "
            f"orientation error max {s['orientation_error_max_rad']:.4f} rad, "
            f"dropped {s['dropped']}, contacts lost {s['contacts_lost']}, "
            f"real-time factor {s['realtime_factor']:.1f} -> {out}"
        )
    if len(rows) > 1:
        pos = np.array([r["position_error_max_m"] for r in rows]) * 1e3
        rot = np.array([r["orientation_error_max_rad"] for r in rows])
        print(
            f"{len(rows)} seeds: position error max median {np.median(pos):.3f} mm "
            f"(worst {pos.max():.3f}), orientation error max median {np.median(rot):.4f} rad "
            f"(worst {rot.max():.4f}), drops {sum(r['dropped'] for r in rows)}, "
            f"contacts lost {sum(r['contacts_lost'] for r in rows)}"
        )
    return {"runs": rows}


if __name__ == "__main__":
    run()
