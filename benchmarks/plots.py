"""The figures of the experiments (matplotlib, headless Agg backend)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin

FINGER_LABELS = {
    "th": "thumb (T)",
    "ff": "fore (F)",
    "mf": "middle (M)",
    "rf": "ring (R)",
    "lf": "little",
}


def _pyplot():
    """matplotlib.pyplot on the headless Agg backend, imported when a figure is drawn (not when
    an experiment's module is imported: ``handctl experiment NAME --help`` stays quick)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _phase_edges(ax, t, phase):
    changes = np.flatnonzero(phase[1:] != phase[:-1]) + 1
    for k in changes:
        ax.axvline(t[k], color="0.6", lw=0.7, ls=":")


def plot_fig5(log, schedule, folder: Path) -> None:
    """Fig. 5a (force magnitudes per finger) and 5b (object x, y, z and rotation about x)."""
    plt = _pyplot()
    t, phase = log["t"], log["phase"]
    hand = schedule.hand
    fingers = schedule.params.grasp_fingers
    fig, axes = plt.subplots(len(fingers), 1, figsize=(7, 1.8 * len(fingers)), sharex=True)
    for ax, finger in zip(axes, fingers, strict=True):
        i = hand.finger_index(finger)
        ax.plot(
            t, log["f_measured_raw"][:, i], color="tab:blue", lw=0.5, alpha=0.5, label="measured"
        )
        ax.plot(t, log["f_measured"][:, i], "b:", lw=1.2, label="filtered")
        ax.plot(t, log["f_desired"][:, i], "r-", lw=1.2, label="planned")
        ax.set_ylabel(f"{FINGER_LABELS[finger]}\n[N]")
        _phase_edges(ax, t, phase)
    axes[0].legend(loc="upper right", fontsize=7, ncol=3)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle("Fig. 5a: contact force magnitudes along the contact normals")
    fig.tight_layout()
    fig.savefig(folder / "fig5a_forces.png", dpi=110)
    plt.close(fig)

    T_true, T_target = log["T_true"], log["T_target"]
    T0 = T_true[0]
    axis = schedule.axis_world
    fig, axes = plt.subplots(4, 1, figsize=(7, 7), sharex=True)
    for k, name in enumerate("xyz"):
        axes[k].plot(t, T_target[:, k, 3] * 1e3, "r-", lw=1.2, label="target")
        axes[k].plot(t, T_true[:, k, 3] * 1e3, "b:", lw=1.4, label="actual")
        axes[k].set_ylabel(f"{name} [mm]")
    rot = [pin.log3(T0[:3, :3].T @ T[:3, :3]) @ (T0[:3, :3].T @ axis) for T in T_true]
    rot_target = [pin.log3(T0[:3, :3].T @ T[:3, :3]) @ (T0[:3, :3].T @ axis) for T in T_target]
    axes[3].plot(t, np.rad2deg(rot_target), "r-", lw=1.2, label="target")
    axes[3].plot(t, np.rad2deg(rot), "b:", lw=1.4, label="actual")
    axes[3].set_ylabel("rotation about\nhand x [deg]")
    axes[3].set_xlabel("time [s]")
    axes[0].legend(loc="upper right", fontsize=7)
    for ax in axes:
        _phase_edges(ax, t, phase)
    fig.suptitle("Fig. 5b: object position and rotation (target vs. simulator truth)")
    fig.tight_layout()
    fig.savefig(folder / "fig5b_pose.png", dpi=110)
    plt.close(fig)
