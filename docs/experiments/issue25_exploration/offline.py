import pickle
import sys

import numpy as np

d = pickle.load(open(sys.argv[1], "rb"))
res = {}
for _seed, e in sorted(d.items()):
    steps = e["steps"]
    frac = e["frac"]
    row_of = {u: k for k, u in enumerate(steps) if u >= 0}
    c, val = e["c"], np.nan_to_num(e["val"], nan=-np.inf)
    rules = {"fitmax": c[np.argmax(val)]}
    for K in (10, 30, 60, 120):
        top = np.argsort(val)[-K:]
        rules[f"top{K}"] = c[top].mean(0)
    for dl in (0.001, 0.002):
        sel = val >= val.max() - dl
        rules[f"within{dl}"] = c[sel].mean(0)
    for k, p in rules.items():
        j = int(np.argmin(np.linalg.norm(c - p, axis=1)))
        res.setdefault(k, []).append(frac[row_of[j]])
for k, a in res.items():
    a = np.array(a)
    print(
        f"{k:12s} >=0.9 {np.sum(a >= 0.9)}/40 median {np.median(a):.3f} min {a.min():.3f} fails {[i for i in range(40) if a[i] < 0.9]}"
    )
a, b = np.array(res["fitmax"]), np.array(res["top30"])
print(
    "top30 - fitmax: worse by >0.01:",
    [(i, round(a[i], 3), round(b[i], 3)) for i in range(40) if b[i] < a[i] - 0.01],
)
print(
    "better by >0.01:",
    [(i, round(a[i], 3), round(b[i], 3)) for i in range(40) if b[i] > a[i] + 0.01],
)
