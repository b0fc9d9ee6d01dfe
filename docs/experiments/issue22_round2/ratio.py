import sys

import numpy as np

d = np.load(sys.argv[1], allow_pickle=True)
t = d["t"]
ph = d["phase"]
F = d["true_contact_force"]
N = d["n_world_contact"]
T = d["T_true"]
t0, t1 = float(sys.argv[2]), float(sys.argv[3])
for k in range(len(t)):
    if t0 < t[k] < t1 and k % 6 == 0:
        out = []
        c = T[k][:3, 3]
        P = d["p_world_contact"][k]
        for i in range(4):
            f = F[k, i]
            if np.linalg.norm(f) > 1e-6 and np.all(np.isfinite(P[i])):
                n = (P[i] - c) / np.linalg.norm(
                    P[i] - c
                )  # true sphere normal (outward) from the true centre
                fn = -f @ n
                out.append(f"{i}:{fn:.2f}/{np.linalg.norm(f + fn * n) / max(fn, 1e-9):.2f}")
            else:
                out.append(f"{i}:--  ")
        print(f"{t[k]:.2f} {ph[k]:12s}", " ".join(out), "sum", np.round(F[k, :4].sum(0), 2))
