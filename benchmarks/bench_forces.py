"""Force planners: timing of the solver paths, and the centroid vs friction-cone comparison.

Timing (all rows measured in this run, side by side): the centroid and the friction-cone planner
with 3 and 4 contacts, through

* ``osqp-persistent``: the planner's persistent OSQP workspace, warm-started, inputs changing
  slightly on every call like a control loop (contacts +-0.1 mm, normals +-0.3 deg, load +-2 %),
  input checks skipped (``check=False``) as on the hot path; ``+checks`` rows keep them;
* ``closed-form`` (centroid): the KKT solution in Python floats, OSQP fallback if a bound is active;
* ``daqp-direct``: dense DAQP called directly on kept arrays, warm-started with the last active set;
* ``qpsolvers-<solver>``: the same QP rebuilt and solved by ``qpsolvers.solve_problem`` each call,
  for every installed solver among osqp, daqp, quadprog.

Comparison (``--compare N``, on by default): N random hand-like grasps of a 5 cm sphere (thumb
opposite three fingers in a band about the equator, the whole grasp tilted up to 45 deg against
gravity), 4 contacts and the 3 passive ones of each finger-gait state (one finger exploring).
Object weight 0.05 kg * 9.81 m/s^2 at the sphere centre. Per planner: status counts, total grip
force, force and torque residuals (about the sphere centre), the fraction of contacts whose
force would slip out of the circular friction cone at mu = 0.3 / 0.5 / 1.0, and the median of the
smallest cone margin ``mu - |f_t| / f_n`` at mu = 0.5.

    handctl bench forces [--json FILE] [--n N] [--compare N]
    python -m benchmarks.bench_forces --json forces.json
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
import qpsolvers

from benchmarks.common import Timing, print_table, report, time_call, write_json
from handctl import forces as F

RADIUS = 0.025  # [m] the paper's sphere of 5 cm diameter
MASS = 0.05  # [kg]
GRAVITY = np.array([0.0, 0.0, -9.81])  # [m/s^2]
QP_SOLVERS = [s for s in ("osqp", "daqp", "quadprog") if s in qpsolvers.available_solvers]
MUS = (0.3, 0.5, 1.0)


# --------------------------------------------------------------------------------------------
# grasps


def _rotation(rng: np.random.Generator, max_angle: float) -> np.ndarray:
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angle = rng.uniform(0.0, max_angle)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * K @ K


def hand_grasp(rng: np.random.Generator, tilt_deg: float = 45.0):
    """A plausible 4-finger grasp of the sphere (centre at the origin): contacts (4, 3) [m] in
    the order thumb, fore, middle, ring, and inward normals (4, 3)."""
    az = np.radians([180.0, -35.0, 0.0, 35.0]) + np.radians(rng.uniform(-12, 12, 4))
    el = np.radians(rng.uniform(-25, 25, 4))
    u = np.stack((np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)), axis=1)
    u = u @ _rotation(rng, np.radians(tilt_deg)).T
    return RADIUS * u, -u


class _Stream:
    """Pre-computed inputs changing slightly call by call, cycled (a control loop's view)."""

    def __init__(self, rng, p, n, f_ext, count: int = 500):
        self.p = [p + rng.normal(scale=1e-4, size=p.shape) for _ in range(count)]
        normals = []
        for _ in range(count):
            m = n + rng.normal(scale=5e-3, size=n.shape)
            normals.append(m / np.linalg.norm(m, axis=1)[:, None])
        self.n = normals
        self.f = [f_ext * (1.0 + rng.normal(scale=0.02)) for _ in range(count)]
        self.w = [np.concatenate((f, np.zeros(3))) for f in self.f]
        self.k = 0
        self.count = count

    def next(self) -> int:
        self.k = (self.k + 1) % self.count
        return self.k


# --------------------------------------------------------------------------------------------
# timing


def _centroid_call(planner, s: _Stream, check: bool):
    def call():
        k = s.next()
        return planner.plan(s.p[k], s.f[k], check=check)

    return call


def _cone_call(planner, s: _Stream, check: bool):
    def call():
        k = s.next()
        return planner.plan(s.p[k], s.n[k], s.w[k], check=check)

    return call


def _stats(planner, call, n: int) -> dict:
    plans = [call() for _ in range(n)]
    iters = [p.iterations for p in plans if p.iterations is not None]
    out = {
        "optimal_fraction": float(np.mean([p.status in ("optimal", "residual") for p in plans])),
        "max_residual_N": float(max(p.equilibrium_residual for p in plans)),
        "mean_iterations": float(np.mean(iters)) if iters else None,
    }
    if planner.solver == F.PERSISTENT:
        wss = [entry[0] for entry in planner._ws._main.values()]
        out["refinements"] = int(sum(ws.refinements for ws in wss))
    return out


def timing_rows(n: int, seed: int) -> tuple[list[Timing], dict, dict]:
    rng = np.random.default_rng(seed)
    p4, n4 = hand_grasp(rng)
    f_ext = MASS * GRAVITY
    streams = {4: _Stream(rng, p4, n4, f_ext), 3: _Stream(rng, p4[:3], n4[:3], f_ext)}
    n_slow = max(200, n // 5)
    rows: list[Timing] = []
    details: dict[str, dict] = {}
    ratios: dict[str, float] = {}
    for nc in (3, 4):
        s = streams[nc]
        paths = [
            ("osqp-persistent", F.PERSISTENT, False, n),
            ("osqp-persistent+checks", F.PERSISTENT, True, n),
            ("closed-form", F.CLOSED_FORM, False, n),
        ]
        if "daqp" in qpsolvers.available_solvers:
            paths.append(("daqp-direct", F.DAQP_DIRECT, False, n))
        paths += [(f"qpsolvers-{q}", q, False, n_slow) for q in QP_SOLVERS]
        for label, solver, check, count in paths:
            planner = F.CentroidForcePlanner(solver=solver)
            call = _centroid_call(planner, s, check)
            name = f"centroid/{nc}c/{label}"
            rows.append(time_call(name, call, n=count, warmup=min(200, count)))
            details[name] = _stats(planner, call, 200)
        for label, solver, check, count in paths:
            if solver == F.CLOSED_FORM:
                continue
            planner = F.FrictionConePlanner(solver=solver)
            call = _cone_call(planner, s, check)
            name = f"friction-cone/{nc}c/{label}"
            rows.append(time_call(name, call, n=count, warmup=min(200, count)))
            details[name] = _stats(planner, call, 200)
    med = {r.name: r.median_us for r in rows}
    for planner in ("centroid", "friction-cone"):
        for nc in (3, 4):
            base = med[f"{planner}/{nc}c/osqp-persistent"]
            for q in QP_SOLVERS:
                ratios[f"{planner}/{nc}c: qpsolvers-{q} / osqp-persistent"] = (
                    med[f"{planner}/{nc}c/qpsolvers-{q}"] / base
                )
            if planner == "centroid":
                ratios[f"centroid/{nc}c: osqp-persistent / closed-form"] = (
                    base / med[f"centroid/{nc}c/closed-form"]
                )
            direct = med.get(f"{planner}/{nc}c/daqp-direct")
            if direct is not None:
                ratios[f"{planner}/{nc}c: osqp-persistent / daqp-direct"] = base / direct
                ratios[f"{planner}/{nc}c: qpsolvers-osqp / daqp-direct"] = (
                    med[f"{planner}/{nc}c/qpsolvers-osqp"] / direct
                )
    return rows, ratios, details


# --------------------------------------------------------------------------------------------
# planner comparison


def _circular_slip(forces, n, mu) -> tuple[int, int]:
    """(contacts outside the circular cone of mu by more than 1e-6 per unit normal force,
    contacts with force). Pulling or purely tangential forces count as slipping."""
    active = np.linalg.norm(forces, axis=1) > 0.0
    margins = F.pyramid_margins(forces[active], n[active], mu, None)
    return int((margins < -1e-6).sum()), int(active.sum())


def _min_margin(forces, n, mu) -> float:
    active = np.linalg.norm(forces, axis=1) > 0.0
    return float(F.pyramid_margins(forces[active], n[active], mu, None).min())


def compare(count: int, seed: int) -> list[dict]:
    """Run the planners on ``count`` random grasps; one summary dict per (planner, contacts)."""
    rng = np.random.default_rng(seed)
    f_ext = MASS * GRAVITY
    planners = {
        "centroid (paper)": F.CentroidForcePlanner(),
        "friction-cone min-norm mu=0.5": F.FrictionConePlanner(),
        "friction-cone max-margin mu=0.5": F.FrictionConePlanner(
            F.FrictionConeParams(objective="max-margin")
        ),
    }
    acc: dict[tuple[str, int], dict] = {}
    for g in range(count):
        p, n = hand_grasp(rng)
        masks = [np.ones(4, dtype=bool)]
        explorer = g % 4  # the gait: each finger explores in turn
        masks.append(np.arange(4) != explorer)
        for mask in masks:
            nc = int(mask.sum())
            centroid = p[mask].mean(axis=0)
            # gravity acts at the sphere centre (origin): its torque about the passive centroid
            w_ext = np.concatenate((f_ext, np.cross(-centroid, f_ext)))
            for name, planner in planners.items():
                if isinstance(planner, F.CentroidForcePlanner):
                    plan = planner.plan(p, f_ext, passive=mask)
                else:
                    plan = planner.plan(p, n, w_ext, passive=mask)
                forces = plan.forces
                torque = np.cross(p, forces).sum(axis=0)  # about the centre; gravity has none
                a = acc.setdefault(
                    (name, nc),
                    {
                        "status": {},
                        "total": [],
                        "fres": [],
                        "tres": [],
                        "slip": {mu: [0, 0] for mu in MUS},
                        "margin": [],
                    },
                )
                a["status"][plan.status] = a["status"].get(plan.status, 0) + 1
                a["total"].append(float(np.linalg.norm(forces, axis=1).sum()))
                a["fres"].append(float(np.linalg.norm(forces.sum(axis=0) + f_ext)))
                a["tres"].append(float(np.linalg.norm(torque)))
                for mu in MUS:
                    s, t = _circular_slip(forces[mask], n[mask], mu)
                    a["slip"][mu][0] += s
                    a["slip"][mu][1] += t
                a["margin"].append(_min_margin(forces[mask], n[mask], 0.5))
    rows = []
    for (name, nc), a in acc.items():
        rows.append(
            {
                "planner": name,
                "contacts": nc,
                "grasps": len(a["total"]),
                "status": dict(sorted(a["status"].items())),
                "total_force_N_median": float(np.median(a["total"])),
                "force_residual_N_median": float(np.median(a["fres"])),
                "torque_residual_mNm_median": 1e3 * float(np.median(a["tres"])),
                "slip_fraction": {str(mu): s / max(t, 1) for mu, (s, t) in a["slip"].items()},
                "min_margin_mu0.5_median": float(np.median(a["margin"])),
            }
        )
    rows.sort(key=lambda r: (r["contacts"], r["planner"]))
    return rows


def print_comparison(rows: list[dict]) -> None:
    print()
    print(
        "| planner | contacts | status | total force [N] | force residual [N] "
        "| torque residual [mN m] | slip mu=0.3 | slip mu=0.5 | slip mu=1.0 "
        "| min margin mu=0.5 |"
    )
    print("|---|--:|---|--:|--:|--:|--:|--:|--:|--:|")
    for r in rows:
        status = ", ".join(f"{k} {v}" for k, v in r["status"].items())
        slip = r["slip_fraction"]
        print(
            f"| {r['planner']} | {r['contacts']} | {status} | {r['total_force_N_median']:.2f} "
            f"| {r['force_residual_N_median']:.3f} | {r['torque_residual_mNm_median']:.2f} "
            f"| {100 * slip['0.3']:.0f} % | {100 * slip['0.5']:.0f} % | {100 * slip['1.0']:.0f} % "
            f"| {r['min_margin_mu0.5_median']:+.2f} |"
        )
    print("(medians over the grasps; slip = share of loaded contacts outside the circular cone)")


# --------------------------------------------------------------------------------------------


def run(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(
        prog="handctl bench forces", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--json", metavar="FILE", help="write the report to FILE")
    parser.add_argument(
        "--n", type=int, default=2000, help="timed calls per fast row (default 2000)"
    )
    parser.add_argument(
        "--compare",
        type=int,
        default=200,
        metavar="N",
        help="grasps in the planner comparison (0: skip; default 200)",
    )
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    rows, ratios, details = timing_rows(args.n, args.seed)
    print_table(rows, ratios)
    comparison = compare(args.compare, args.seed + 1) if args.compare > 0 else []
    if comparison:
        print_comparison(comparison)
    out = report(
        "forces",
        rows,
        ratios,
        details=details,
        comparison=comparison,
        settings={"osqp": F.OSQPSettings().as_kwargs(), "n": args.n, "seed": args.seed},
    )
    if args.json:
        write_json(out, args.json)
        print(f"wrote {args.json}")
    return out


if __name__ == "__main__":
    run(sys.argv[1:])
