"""``handctl demo``: the whole mission in one run, the finger gait rotating the object (Fig. 7).

The Shadow Hand, hanging fingers down, grasps the object while it is frozen, releases it, then
cycles the paper's finger gait R, M, F, T (:mod:`handctl.planning.gait`): in each state S_X the
three
passive fingers rotate the object a step about the hand's x axis (in S_T they hold it still)
while finger X explores the unknown surface for a regrasp point that anticipates the coming
steps; a guard enters a state only when its holding group is predicted to hold. Headless on
MuJoCo, with a progress bar; writes a run folder with ``summary.json`` (explorations, joint
margins per regrasp, the gait's decisions and events), ``fig7a_contacts.png`` (contact points in
the object frame, with the fitted shape), ``fig7b_quality.png`` (quality criteria per state),
``fig7c_rotation.png``, ``fig7d_margins.png`` (joint margins per regrasp),
``fig7e_cycles.png`` (the periodic invariant per cycle, :mod:`handctl.planning.cycles`) and
``log.npz``.

``handctl demo --help`` lists the options. ``--video FILE.gif`` renders offscreen
(``MUJOCO_GL=egl``, Mesa's software EGL, or ``MUJOCO_GL=osmesa``); ``--viewer`` needs a display.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import pinocchio as pin

from handctl.benchmarks.harness import (
    COUPLED_HELP,
    GRASP_ROLES,
    HANDS,
    MOUNTS,
    Setup,
    add_object_options,
    add_plant_option,
    build,
    grasp_record,
    hand_setup,
)
from handctl.cli.args import (
    add_rerun,
    finger_list,
    gif_path,
    noise,
    number,
    run_dir,
    seed,
    standalone,
)
from handctl.controller.control import ControlParams
from handctl.controller.estimation import EstimatorParams
from handctl.controller.slip import SlipParams
from handctl.errors import ExperimentError
from handctl.model.grasp import _grasp_matrix_unchecked, stability
from handctl.model.shape import fit_quadric, fit_sphere
from handctl.planning.gait import FingerGait, GaitParams
from handctl.run.episode import Episode, run_folder, write_summary
from handctl.run.scenarios import pose_errors

#: the Shadow demo's mount (its ``SimHandSpec.gait_mount``; each hand's is in its spec): the
#: hand hangs fingers down, so F, M and R can carry the object while the thumb explores (palm
#: down, no grasp of F, M and R within their reach holds a 5 cm sphere:
#: :func:`handctl.planning.prediction.hold_margin` of the synthesised grasp; README "Finger gait")
DEMO_MOUNT = "fingers-down"


#: the gait's controller: the passive fingers' forces along the estimated contact normals (on
#: the sphere they meet at its centre, where gravity acts; the paper's directions towards the
#: contacts' centroid push F, M and R, all on one side of the sphere while the thumb explores,
#: along its surface), and the local controller as it was before the Fig. 5 accuracy tuning
#: (kp 16, no feedforward lead, the low-pass pose filter, IK without the joint-limit rule):
#: on the tuning seeds 0-19 at 90 deg that tuning dropped the sphere in 10 of 20 gaits, these
#: settings in 3 (README "Finger gait"). The Kalman filter's prediction from the holding
#: fingertips follows fingers that slide over the object, where the gait needs the camera.
GAIT_CONTROL = ControlParams(
    force_direction="normal",
    kp_position=16.0,
    feedforward_lead=0.0,
    feedforward_active=False,
    ik_joint_limits=False,
    estimator=EstimatorParams(pose_filter="lowpass"),
    slip=SlipParams(enabled=False),  # the gait's holds were tuned without it (issue 16)
)


def demo_setup(**changes) -> Setup:
    """The demo's Setup of ``changes["hand"]`` (``"shadow"`` by default): the hand's gait mount
    and gait grasp margin (``SimHandSpec.gait_mount``, ``gait_grasp_margin``), its object
    (:func:`hand_setup`) and :data:`GAIT_CONTROL` unless ``changes`` say otherwise."""
    from handctl.sim.scene import sim_hand_spec

    hand = changes.pop("hand", "shadow")
    spec = sim_hand_spec(hand)
    changes.setdefault("mount", spec.gait_mount)
    changes.setdefault("control", GAIT_CONTROL)
    if spec.gait_grasp_margin is not None:
        changes.setdefault("grasp_margin", spec.gait_grasp_margin)
    changes.setdefault("rough_size", False)  # the gait's grasp: the object's smallest radius
    return hand_setup(hand, **changes)


#: the gait's exploring order by role (the paper's R, M, F, T)
ORDER_ROLES = ("ring", "middle", "index", "thumb")


def hand_gait_params(hand: str = "shadow", **changes) -> GaitParams:
    """:class:`GaitParams` on a shipped hand, its fingers chosen by role: the thumb, index,
    middle and ring fingers grasp and explore ring first; the thumb's turn holds still and it
    explores with 0.3 N (``GaitParams``' defaults, which name the Shadow's fingers)."""
    from handctl.model.hand import fingers_by_role, load_hand

    description = load_hand(hand).description
    thumb, index, middle, ring = fingers_by_role(description, GRASP_ROLES)
    changes.setdefault("grasp_fingers", (thumb, index, middle, ring))
    changes.setdefault("order", fingers_by_role(description, ORDER_ROLES))
    changes.setdefault("still", (thumb,))
    changes.setdefault("touch_forces", ((thumb, 0.3),))
    return GaitParams(**changes)


def step_time(gp: GaitParams) -> float:
    """Longest time of one state S_X plus the hold in S_none [s]."""
    work = max(gp.move_time, gp.explore_time) if gp.overlap else gp.move_time + gp.explore_time
    return gp.release_time + work + gp.regrasp_time + gp.hold_time


def run_demo(
    seed: int = 0,
    degrees: float = 360.0,
    setup: Setup | None = None,
    gait_params: GaitParams | None = None,
    out=None,
    progress: bool = False,
    video: str | None = None,
    viewer: bool = False,
    turns: int | None = None,
) -> dict:
    setup = setup or demo_setup()
    gp = gait_params or hand_gait_params(setup.hand)
    wall0 = time.perf_counter()
    hand, grasp, plant, ctrl = build(setup, seed)
    gait = FingerGait(plant, hand, gp, np.random.default_rng(seed))
    gait.angle_goal = np.deg2rad(degrees) * np.sign(gp.step_angle)
    gait.turns_goal = turns
    steps = int(np.ceil(abs(np.deg2rad(degrees) / gp.step_angle)))
    # a guard's skip costs a state without a step: allow half as many states again
    duration = gp.grasp_time + gp.stabilise_time + 1.5 * steps * step_time(gp) + 2.0
    episode = Episode(plant, ctrl, gait)
    hooks = _Hooks(plant, duration, progress, video, viewer)
    log = _run_until_done(episode, gait, duration, hooks)
    hooks.close()
    summary = summarise(log, episode, gait, setup, seed, degrees)
    summary["grasp"] = grasp_record(grasp, setup)
    summary["wall_time_s"] = time.perf_counter() - wall0
    summary["realtime_factor"] = summary["sim_time_s"] / max(episode.wall_time_s, 1e-9)
    # the gait's budget (issue 22): its planner (the schedule) and the controller against the
    # plant, measured in place in this run
    summary["timing"] = episode.timing()
    if out is not None:
        with run_folder(out) as folder:
            write_summary(folder, summary)
            log.save(folder / "log.npz")
            cloud, fingers = gait.contact_cloud()
            np.savez_compressed(folder / "contacts.npz", points=cloud, fingers=fingers)
            plot_demo(log, gait, summary, folder)
            if video:
                hooks.save_video(folder / os.path.basename(video))
    return summary


def _run_until_done(episode, gait, duration, hooks):
    chunk = 0.5
    t = 0.0
    while t < duration:
        episode.run(min(chunk, duration - t), progress=hooks.on_cycle)
        t += chunk
        if episode.dropped_at is not None or gait.state in ("done", "failed", "stopped"):
            episode.run(0.3)  # a short hold after the end, to show it stays held
            break
    return episode.log


class _Hooks:
    """Progress bar, viewer and offscreen frames, called once per control cycle."""

    def __init__(self, plant, duration, progress, video, viewer):
        if (video or viewer) and not hasattr(plant, "data"):
            raise ExperimentError(
                "--video and --viewer show MuJoCo scenes: use --plant mujoco or published"
            )
        self.plant = plant
        self.bar = None
        if progress:
            from tqdm import tqdm

            # in tenths of a simulated second: integer counts, no float noise in the bar
            self.bar = tqdm(total=int(round(duration * 10)), unit="ds sim", desc="demo")
        self.last = 0
        self.frames = []
        self.renderer = None
        if video:
            import mujoco

            try:
                self.renderer = mujoco.Renderer(plant.model, 480, 640)
            except Exception as exc:  # noqa: BLE001 - re-raised as ours, with the backend's text
                raise ExperimentError(
                    f"offscreen rendering failed ({exc}); set MUJOCO_GL=egl (Mesa's EGL) or "
                    "MUJOCO_GL=osmesa (Debian's libosmesa6)"
                ) from exc
        self.viewer = None
        if viewer:
            import mujoco.viewer

            if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
                raise ExperimentError("--viewer needs a display; use --video FILE.gif headless")
            self.viewer = mujoco.viewer.launch_passive(plant.model, plant.data)
        self._k = 0

    def on_cycle(self, t):
        self._k += 1
        if self.bar is not None:
            tenths = int(t * 10)
            if tenths > self.last:
                self.bar.update(tenths - self.last)
                self.last = tenths
        if self.renderer is not None and self._k % 20 == 0:
            self.renderer.update_scene(self.plant.data)
            self.frames.append(self.renderer.render().copy())
        if self.viewer is not None:
            self.viewer.sync()

    def save_video(self, path):
        from PIL import Image

        images = [Image.fromarray(f) for f in self.frames]
        if images:
            images[0].save(path, save_all=True, append_images=images[1:], duration=100, loop=0)

    def close(self):
        if self.bar is not None:
            self.bar.close()
        if self.viewer is not None:
            self.viewer.close()


def true_rotation(log, gait) -> np.ndarray:
    """True rotation [rad] about the gait's axis since the gait started (NaN before), unwrapped:
    the axis components of the cycle-to-cycle rotations, summed (a relative rotation's log wraps
    at 180 deg)."""
    T = log["T_true"]
    out = np.full(len(T), np.nan)
    if gait.T_ref is None:
        return out
    started = np.flatnonzero([str(p).startswith("S_") for p in log["phase"]])
    if not len(started):
        return out
    k0 = int(started[0])
    axis = gait.axis_world
    R0 = gait.T_ref[:3, :3]
    out[k0] = pin.log3(R0.T @ T[k0][:3, :3]) @ (R0.T @ axis)
    for k in range(k0 + 1, len(T)):
        out[k] = out[k - 1] + pin.log3(T[k][:3, :3] @ T[k - 1][:3, :3].T) @ axis
    return out


def summarise(log, episode, gait, setup, seed, degrees) -> dict:
    phase = log["phase"]
    in_gait = np.array([p.startswith("S_") for p in phase])
    rot = true_rotation(log, gait)
    final_rotation = float(rot[-1]) if np.isfinite(rot[-1]) else 0.0
    t_gait = log["t"][in_gait]
    gait_time = float(t_gait[-1] - t_gait[0]) if len(t_gait) > 1 else 0.0
    dp, dr = (
        pose_errors(log["T_true"][in_gait], log["T_target"][in_gait])
        if in_gait.any()
        else (
            np.array([np.nan]),
            np.array([np.nan]),
        )
    )
    cloud, _ = gait.contact_cloud()
    shape = {"points": len(cloud)}
    if len(cloud) >= 10:
        sphere = fit_sphere(cloud)
        true_r = setup.diameter / 2
        shape.update(
            sphere_radius_m=sphere.radius,
            true_radius_m=true_r if setup.shape == "sphere" else None,
            radius_error_m=sphere.radius - true_r if setup.shape == "sphere" else None,
            sphere_rms_m=sphere.rms,
            sphere_centre_object_m=sphere.centre,
        )
        q = fit_quadric(cloud)
        shape.update(quadric_is_ellipsoid=q.is_ellipsoid, quadric_semi_axes_m=q.semi_axes)
    return {
        "seed": seed,
        "hand": setup.hand,
        "object": {
            "shape": setup.shape,
            "diameter_m": setup.diameter,
            "length_m": setup.length if setup.shape != "sphere" else None,
            "mass_kg": setup.mass,
        },
        "mount": setup.mount,
        "noise": setup.noise,
        "coupled": setup.coupled,
        "plant": setup.plant,
        "plant_files": getattr(episode.plant, "assets", None),
        "uncoupled_targets": int(episode.plant.stats.get("uncoupled_targets", 0)),
        "goal_rotation_rad": float(np.deg2rad(degrees)),
        "commanded_rotation_rad": float(gait.angle),
        "rotation_rad": final_rotation,
        "rotation_rate_rad_s": final_rotation / gait_time if gait_time > 0 else 0.0,
        "dropped": episode.dropped_at is not None,
        "dropped_at_s": episode.dropped_at,
        "gait_end": gait.state,
        "gait_failure": gait.failure,
        "gait_end_reason": _end_reason(gait, episode),
        "regrasps": gait.regrasps,
        "order": list(gait.params.order),
        "position_error_max_m": float(np.nanmax(dp)),
        "orientation_error_max_rad": float(np.nanmax(dr)),
        "contacts_lost": int(episode.controller.stats["lost_contacts"]),
        "other_link_contacts_max": int(np.max(log["other_contacts"])),
        "drop_detected_at_s": gait.drop_detected_at,
        "contact_pauses": gait.contact_pauses,
        "reanchors": gait.reanchors,
        "aborts": gait.aborts,
        "explorations_per_finger": {
            f: sum(1 for e in gait.explorations if e["finger"] == f) for f in gait.params.order
        },
        "explorations": gait.explorations,
        "joint_margins_per_regrasp": gait.margins,
        "decisions": gait.decisions,
        "regrasp_plans": gait.plans,
        "regrasp_plan_wall_median_s": (
            float(np.median([p["wall_s"] for p in gait.plans])) if gait.plans else None
        ),
        "slides": gait.slides,
        "lifts": gait.lifts,
        "cycles": gait.cycle_log.records(),
        "periodic": gait.cycle_log.summary(),
        "events": [e.__dict__ for e in gait.events],
        "shape_fit": shape,
        "sim_time_s": episode.sim_time_s,
    }


def _end_reason(gait, episode) -> str:
    """Why the gait ended where it did, in a few words (the note of the event that entered its
    last state; the simulator's drop where that ended the run)."""
    if episode.dropped_at is not None and gait.state not in ("failed", "stopped", "done"):
        return f"the object dropped at {episode.dropped_at:.2f} s (simulator truth)"
    ends = [e for e in gait.events if e.state == gait.state and e.step == ""]
    if gait.state in ("done", "stopped", "failed") and ends:
        return ends[-1].note
    return f"the run's time ran out in {gait.state}"


def quality_per_cycle(log, hand) -> tuple[np.ndarray, np.ndarray]:
    """Manipulability of every finger at its contact (k, nf) and stability of the passive grasp."""
    cfg = hand.configuration()
    m = np.full((len(log), len(hand.finger_names)), np.nan)
    s = np.full(len(log), np.nan)
    for k, (q, p, roles) in enumerate(
        zip(log["q"], log["p_world_contact"], log["roles"], strict=True)
    ):
        if k % 5:
            continue
        cfg.update(q)
        ok = np.all(np.isfinite(p), axis=1)
        rows = np.flatnonzero(ok)
        if len(rows):
            m[k, rows] = cfg.manipulabilities(p[rows], rows)
        passive = np.flatnonzero(ok & (roles == 1))
        if len(passive) >= 2:
            pp = p[passive]
            s[k] = stability(_grasp_matrix_unchecked(pp, pp.mean(axis=0)), check=False)
    return m, s


def plot_demo(log, gait, summary, folder) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from handctl.benchmarks.plots import FINGER_LABELS

    hand = gait.hand
    cloud, fingers = gait.contact_cloud()
    fig = plt.figure(figsize=(6, 5))
    ax = fig.add_subplot(projection="3d")
    for i, name in enumerate(hand.finger_names):
        sel = fingers == i
        if sel.any():
            pts = cloud[sel][::3] * 1e3
            ax.scatter(pts[:, 0], pts[:, 1], pts[:, 2], s=2, label=FINGER_LABELS[name])
    fit = summary["shape_fit"]
    if "sphere_radius_m" in fit:
        u, v = np.mgrid[0 : 2 * np.pi : 30j, 0 : np.pi : 15j]
        c, r = np.asarray(fit["sphere_centre_object_m"]) * 1e3, fit["sphere_radius_m"] * 1e3
        ax.plot_wireframe(
            c[0] + r * np.cos(u) * np.sin(v),
            c[1] + r * np.sin(u) * np.sin(v),
            c[2] + r * np.cos(v),
            color="0.8",
            lw=0.3,
        )
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_zlabel("z [mm]")
    ax.legend(fontsize=7)
    title = "Fig. 7a: contact points in the object frame"
    if fit.get("radius_error_m") is not None:
        title += f"\nsphere fit r = {fit['sphere_radius_m'] * 1e3:.1f} mm"
        title += f" (error {fit['radius_error_m'] * 1e3:+.1f} mm)"
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(folder / "fig7a_contacts.png", dpi=110)
    plt.close(fig)

    t, phase = log["t"], log["phase"]
    m, s = quality_per_cycle(log, hand)
    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    roles = log["roles"]
    for i, name in enumerate(hand.finger_names):
        if name not in gait.params.grasp_fingers:
            continue
        active = roles[:, i] == 2
        y = np.where(active, m[:, i], np.nan)
        ok = np.isfinite(y)
        axes[0].plot(t[ok], y[ok] * 1e6, ".", ms=2, label=f"{FINGER_LABELS[name]} exploring")
    axes[0].set_ylabel("manipulability of the\nexploring finger [1e-6 m^3]")
    ok = np.isfinite(s)
    axes[1].plot(t[ok], s[ok], "k.", ms=2)
    axes[1].set_yscale("log")
    axes[1].set_ylabel("stability of the\npassive grasp (eq. 2)")
    axes[1].set_xlabel("time [s]")
    axes[0].legend(fontsize=7, markerscale=4)
    for ax in axes:
        changes = np.flatnonzero(phase[1:] != phase[:-1]) + 1
        for k in changes:
            if phase[k].endswith("/release"):
                ax.axvline(t[k], color="0.7", lw=0.6)
    fig.suptitle("Fig. 7b: quality criteria per state (lines: a finger starts its turn)")
    fig.tight_layout()
    fig.savefig(folder / "fig7b_quality.png", dpi=110)
    plt.close(fig)

    rot = true_rotation(log, gait)
    target = np.array(
        [
            pin.log3(gait.T_ref[:3, :3].T @ T[:3, :3]) @ (gait.T_ref[:3, :3].T @ gait.axis_world)
            if gait.T_ref is not None
            else np.nan
            for T in log["T_target"]
        ]
    )
    fig, ax = plt.subplots(figsize=(8, 3))
    ax.plot(t, np.rad2deg(target), "r-", label="target")
    ax.plot(t, np.rad2deg(rot), "b:", label="actual (simulator truth)")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("rotation about\nhand x [deg]")
    ax.legend(fontsize=8)
    ax.set_title(
        f"rotation {np.rad2deg(summary['rotation_rad']):.1f} deg, "
        f"{summary['regrasps']} regrasps, dropped: {summary['dropped']}",
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(folder / "fig7c_rotation.png", dpi=110)
    plt.close(fig)
    plot_margins(gait, summary, folder / "fig7d_margins.png")
    plot_cycles(gait, summary, folder / "fig7e_cycles.png")


def plot_margins(gait, summary, path) -> None:
    """Each finger's joint margin at every regrasp over the run (a steady gait stays level)."""
    import matplotlib.pyplot as plt

    from handctl.benchmarks.plots import FINGER_LABELS

    rows = gait.margins
    if not rows:
        return
    fig, ax = plt.subplots(figsize=(8, 3))
    t = np.array([r["t"] for r in rows])
    for name in gait.params.grasp_fingers:
        ax.plot(t, [r[name] for r in rows], ".-", ms=4, lw=0.8, label=FINGER_LABELS[name])
    ax.axhline(gait.params.guard_margin, color="0.6", lw=0.6, ls="--")
    ax.set_ylim(0, 0.5)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("joint margin at\nregrasp [-]")
    ax.legend(fontsize=7, ncol=4)
    ax.set_title(
        "smallest distance of each finger's joints to a limit (fraction of the range) "
        f"after each regrasp; rotation {np.rad2deg(summary['rotation_rad']):.0f} deg",
        fontsize=8,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_cycles(gait, summary, path) -> None:
    """The periodic invariant per cycle (:mod:`handctl.planning.cycles`): each finger's hand-frame
    contact drift since the cycle before, its joint margin and each holding group's friction
    need at the cycle's start. A gait that can go on stays level in all three."""
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    from handctl.benchmarks.plots import FINGER_LABELS

    rows = summary["cycles"]
    if len(rows) < 2:
        return
    k = np.array([r["cycle"] for r in rows])
    fig, axes = plt.subplots(3, 1, figsize=(8, 6.5), sharex=True)
    for name in gait.params.grasp_fingers:
        drift = [np.nan] + [r["drift_m"].get(name, np.nan) * 1e3 for r in rows[1:]]
        axes[0].plot(k, drift, ".-", ms=4, lw=0.8, label=FINGER_LABELS[name])
        axes[1].plot(k, [r["joint_margin"][name] for r in rows], ".-", ms=4, lw=0.8)
    axes[0].axhline(2.0, color="0.6", lw=0.6, ls="--")
    axes[0].set_ylabel("contact drift since\nthe cycle before [mm]")
    axes[0].legend(fontsize=7, ncol=4)
    axes[1].axhline(gait.params.guard_margin, color="0.6", lw=0.6, ls="--")
    axes[1].set_ylabel("joint margin at\nthe cycle start [-]")
    for group in rows[0]["groups"]:
        need = [r["groups"][group]["friction_need"] for r in rows]
        axes[2].plot(k, need, ".-", ms=4, lw=0.8, label=group)
    axes[2].axhline(gait.params.assumed_mu, color="0.6", lw=0.6, ls="--")
    axes[2].set_ylabel("friction the holding\ngroup needs [-]")
    axes[2].set_xlabel("cycle (one visit of every S_X)")
    axes[2].xaxis.set_major_locator(MaxNLocator(integer=True))
    axes[2].legend(fontsize=7, ncol=4)
    p = summary["periodic"]
    med = p["drift_after_first_median_m"]
    fig.suptitle(
        f"Fig. 7e: the grasp at each cycle start ({p['cycles_completed']} cycles; median drift "
        f"after the first {'-' if med is None else f'{med * 1e3:.1f} mm'}; dashed: 2 mm, the "
        "guard's margin, the assumed mu)",
        fontsize=8,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def add_arguments(
    ap: argparse.ArgumentParser, order=None, mount=None, out="runs/demo", degrees=True
):
    """The options of ``handctl demo`` (and, with other defaults, ``experiment fig7``).

    mount: the default mount (None: the hand's gait mount, ``SimHandSpec.gait_mount``).
    """
    grasp = GaitParams().grasp_fingers
    ap.add_argument(
        "--hand",
        default="shadow",
        choices=HANDS,
        help="the hand: its object, mount and grasp margin are the defaults (sim/scene.py)",
    )
    if degrees:
        ap.add_argument(
            "--degrees",
            type=number(0, 3600, "deg", True),
            default=360.0,
            help="goal rotation [deg] (up to 10 turns; the mission is continuous rotation)",
        )
    add_object_options(ap)
    ap.add_argument("--seed", type=seed, default=0, help="seed of the sensor noise and the gait")
    ap.add_argument(
        "--noise",
        type=noise,
        default="paper",
        help="sensor noise: paper, none or a factor on the paper's",
    )
    ap.add_argument(
        "--order",
        type=finger_list(grasp),
        default=",".join(order or GaitParams().order),
        help=f"exploring fingers in turn, comma-separated, of {','.join(grasp)}",
    )
    ap.add_argument(
        "--mount",
        default=mount,
        choices=MOUNTS,
        help="how the hand is mounted (default: the hand's gait mount, fingers-down for both)",
    )
    ap.add_argument(
        "--axis", default="x", choices=("x", "y", "z"), help="rotation axis in the hand frame"
    )
    ap.add_argument(
        "--step",
        type=number(0.5, 15, "deg"),
        default=round(float(np.rad2deg(GaitParams().step_angle)), 9),
        help="object rotation per gait state [deg]",
    )
    ap.add_argument("--coupled", action="store_true", help=COUPLED_HELP)
    ap.add_argument(
        "--grasp-support",
        type=number(0, 49.9, "mm"),
        metavar="MM",
        help="start from a grasp that keeps the object's centre this far [mm] inside the index, "
        "middle and ring fingers' contact triangle seen along gravity, so they can carry it "
        "while the thumb explores (issue 22; 4 is shipped for the 5 cm sphere, another value "
        "is searched at the start, minutes)",
    )
    add_plant_option(ap)
    ap.add_argument("--out", type=run_dir, default=out, help="run folder to write")
    ap.add_argument("--viewer", action="store_true", help="MuJoCo's viewer (needs a display)")
    ap.add_argument(
        "--video",
        type=gif_path,
        metavar="FILE.gif",
        help="render offscreen to FILE.gif in the run folder (MUJOCO_GL=egl or osmesa)",
    )
    add_rerun(ap)


def setup_of(args: argparse.Namespace, make_setup=demo_setup) -> tuple[Setup, GaitParams]:
    """The experiment's Setup (``make_setup``: the demo's by default) and GaitParams from the
    parsed options."""
    options = {"diameter": args.diameter, "mount": args.mount}
    if getattr(args, "grasp_support", None) is not None:
        from handctl.benchmarks.trials import GAIT_SUPPORT_STARTS

        options.update(grasp_support=args.grasp_support / 1000.0, grasp_starts=GAIT_SUPPORT_STARTS)
    setup = make_setup(
        hand=args.hand,
        shape=args.object,
        length=args.length,
        noise=args.noise,
        coupled=args.coupled,
        plant=args.plant,
        **{k: v for k, v in options.items() if v is not None},
    )
    gait = hand_gait_params(
        args.hand, order=tuple(args.order), step_angle=float(np.deg2rad(args.step)), axis=args.axis
    )
    return setup, gait


def run(argv: list[str] | None = None) -> dict:
    """``handctl demo`` with the options ``argv``."""
    return main(standalone("handctl demo", __doc__, add_arguments).parse_args(argv))


def main(args: argparse.Namespace) -> dict:
    setup, gp = setup_of(args)
    s = run_demo(args.seed, args.degrees, setup, gp, args.out, True, args.video, args.viewer)
    if args.rerun:
        from handctl.run.replay import save_into

        save_into(args.out)
    fit = s["shape_fit"]
    print(
        f"rotation {np.rad2deg(s['rotation_rad']):.1f} deg of {args.degrees:.0f} "
        f"({s['rotation_rate_rad_s']:.3f} rad/s), regrasps {s['regrasps']}, "
        f"dropped {s['dropped']}, gait {s['gait_end']}"
        + (f" ({s['gait_failure']})" if s["gait_failure"] else "")
        + f", position error max {s['position_error_max_m'] * 1e3:.2f} mm, "
        f"orientation error max {s['orientation_error_max_rad']:.3f} rad, "
        f"real-time factor {s['realtime_factor']:.1f} (gait + controller "
        f"{s['timing']['schedule_and_controller_per_plant']:.2f}x the plant's time)"
    )
    if fit.get("radius_error_m") is not None:
        print(
            f"shape: sphere fit r = {fit['sphere_radius_m'] * 1e3:.1f} mm "
            f"(error {fit['radius_error_m'] * 1e3:+.1f} mm) from {fit['points']} contact samples"
        )
    turned = np.rad2deg(s["rotation_rad"])
    dropped = " The object was dropped." if s["dropped"] else ""
    if s["gait_end"] == "done" and not s["dropped"]:
        print(f"Turned {turned:.1f} deg of {args.degrees:.0f}: the goal was reached.")
    else:
        print(
            f"Turned {turned:.1f} deg of {args.degrees:.0f}; it stopped: "
            f"{s['gait_end_reason']}.{dropped}"
        )
    print(f"-> {args.out}")
    return s


if __name__ == "__main__":
    run()
