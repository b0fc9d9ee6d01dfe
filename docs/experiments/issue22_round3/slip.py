"""Over a time window of a run's log.npz: the object's true and target rotation about the hand
axis, and each finger's contact drift in the true object frame (slip; simulator truth, judging)."""

import sys

import numpy as np
import pinocchio as pin

d = np.load(sys.argv[1], allow_pickle=True)
t0, t1 = float(sys.argv[2]), float(sys.argv[3])
t, T, Tt, P, ph = d["t"], d["T_true"], d["T_target"], d["p_world_contact"], d["phase"]
F = d["true_contact_force"]
ks = np.flatnonzero((t > t0) & (t < t1))
k0 = ks[0]
ref = {}
for k in ks[:: max(1, len(ks) // 12)]:
    rot = pin.log3(T[k0][:3, :3].T @ T[k][:3, :3])
    tgt = pin.log3(T[k0][:3, :3].T @ Tt[k][:3, :3])
    slips = []
    for i in range(4):
        if not np.all(np.isfinite(P[k, i])):
            slips.append("  -- ")
            continue
        po = T[k][:3, :3].T @ (P[k, i] - T[k][:3, 3])
        ref.setdefault(i, po)
        slips.append(f"{np.linalg.norm(po - ref[i]) * 1000:5.1f}")
    fn = np.linalg.norm(F[k, :4], axis=1)
    print(
        f"{t[k]:6.2f} {ph[k]:10s} rot {np.round(np.rad2deg(rot), 2)} tgt {np.round(np.rad2deg(tgt), 2)}"
        f" pos {np.round((T[k][:3, 3] - T[k0][:3, 3]) * 1000, 1)} slip(mm) {' '.join(slips)}"
        f" |f| {np.round(fn, 2)}"
    )
