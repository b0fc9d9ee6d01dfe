"""Force planners: timing of the solver paths on a replayed closed loop, and the comparison.

Timing (all rows measured in this run, side by side): the centroid and the friction-cone planner
on a sequence of planner inputs recorded from the MuJoCo Fig. 5 closed loop
(``handctl.benchmarks.harness.build(Setup(), seed)``, :class:`handctl.run.scenarios.Fig5Schedule`,
paper
noise, ~900 plans: grasp, stabilise, relax with the handoff's second plan, rotate), replayed in
order as the controller plans them (its main planner and its handoff planner, each with its own
workspace), so that each warm start sees the previous cycle's problem. The cone planner gets the
same contacts, the estimator's inward normals and the weight estimate acting at the tracked
object centre (wrench about the passive centroid). Rows by passive contact count (3c, 4c):

* ``osqp-persistent``: the planner's persistent OSQP workspace (values pushed, warm start),
  input checks skipped (``check=False``) as on the hot path; ``+checks`` rows keep them;
* ``closed-form`` (centroid): the compiled closed form with an exact active set over the force
  bounds, OSQP only where that does not apply;
* ``daqp-direct``: dense DAQP called directly on kept arrays, warm-started with the last active set;
* ``proxqp-direct``: proxsuite's dense ProxQP, one ``proxqp.dense.QP`` per problem size built
  once, the new matrices pushed with ``update`` each call, warm-started from the previous
  solution (``eps_abs`` 1e-9); skipped, with a note, without proxsuite (``handctl[bench]``);
* ``qpsolvers-<solver>``: the same QP rebuilt and solved by ``qpsolvers.solve_problem`` each call,
  for every installed solver among osqp, daqp, quadprog, proxqp.

Each call is timed on its own (``perf_counter_ns``) over ``--replays`` replays of the sequence
after one untimed replay; the report's ``details`` hold per row the iterations per solve (mean,
p50, p95, max), the OSQP refinements and continuations, the statuses and the largest deviation
of the forces from quadprog's (``qpsolvers-quadprog``, exact: a dual active-set method) over the
plans both call optimal or residual, and whether it is within :data:`EQUAL_ACCURACY_N`
(relaxed plans are left out: their first stage is nearly flat, see docs/forces.md).

Comparison (``--compare N``, on by default): N random hand-like grasps of a 5 cm sphere (thumb
opposite three fingers in a band about the equator, the whole grasp tilted up to 45 deg against
gravity), 4 contacts and the 3 passive ones of each finger-gait state (one finger exploring).
Object weight 0.05 kg * 9.81 m/s^2 at the sphere centre. Per planner: status counts, total grip
force, force and torque residuals (about the sphere centre), the fraction of contacts whose
force would slip out of the circular friction cone at mu = 0.3 / 0.5 / 1.0, and the median of the
smallest cone margin ``mu - |f_t| / f_n`` at mu = 0.5.

    handctl bench forces [--json FILE] [--replays N] [--compare N] [--seed S]
    python -m handctl.benchmarks.bench_forces --json forces.json
"""

from __future__ import annotations

import gc
import sys
import time
from collections import Counter

import numpy as np
import qpsolvers

from handctl import forces as F
from handctl.benchmarks.common import Timing, print_table, report, write_json
from handctl.benchmarks.harness import HANDS
from handctl.cli.args import file_path, integer, seed, standalone

RADIUS = 0.025  # [m] the paper's sphere of 5 cm diameter
MASS = 0.05  # [kg]
GRAVITY = np.array([0.0, 0.0, -9.81])  # [m/s^2]
QP_SOLVERS = [s for s in ("osqp", "daqp", "quadprog", "proxqp") if s in qpsolvers.available_solvers]
#: "equal accuracy" of a row: its largest force deviation from quadprog's [N] (the solvers'
#: tolerances are 1e-9; OSQP's polished and the active-set answers are exact to ~1e-12)
EQUAL_ACCURACY_N = 1e-6
MUS = (0.3, 0.5, 1.0)
#: the targets of issue 12 (median / p95 [us] on the replayed closed loop)
TARGETS = {
    "friction-cone/4c/osqp-persistent": (30.0, 100.0),
    "centroid/4c/osqp-persistent": (15.0, None),
}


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


# --------------------------------------------------------------------------------------------
# the closed-loop sequence


class _Recorder:
    """Stands in for a controller's planner: records each plan's inputs, then plans."""

    def __init__(self, inner, controller, log: list, tag: str):
        self.inner, self.controller, self.log, self.tag = inner, controller, log, tag

    def plan(self, p_world_contact, f_ext, passive=None, *, check=True):
        est = self.controller.estimator
        # the contacts are rows of the estimator's arrays: their normals are the same rows
        rows = [int(np.flatnonzero((est.p_world == q).all(axis=1))[0]) for q in p_world_contact]
        centre = self.controller.pose_filter.T[:3, 3].copy()
        self.log.append(
            (self.tag, p_world_contact.copy(), -est.n_world[rows], f_ext.copy(), centre)
        )
        return self.inner.plan(p_world_contact, f_ext, passive, check=check)


def record_closed_loop(seed: int, hand_name: str = "shadow") -> list[tuple]:
    """The planner inputs of one MuJoCo Fig. 5 episode, in order:
    ``(planner, p (m, 3), n_inward (m, 3), f_ext (3,), w_ext (6,))``; ``planner`` is
    ``"main"`` or ``"handoff"`` (the controller's second plan while a finger hands its load
    over), ``w_ext`` the weight estimate at the tracked object centre, about the passive
    centroid."""
    from handctl.benchmarks.harness import build, fig5_params, hand_setup
    from handctl.run.episode import Episode
    from handctl.run.scenarios import Fig5Schedule

    hand, _, plant, ctrl = build(hand_setup(hand_name), seed)
    log: list[tuple] = []
    ctrl.planner = _Recorder(ctrl.planner, ctrl, log, "main")
    ctrl._handoff_planner = _Recorder(ctrl._handoff_planner, ctrl, log, "handoff")
    params = fig5_params(hand)
    Episode(plant, ctrl, Fig5Schedule(plant, hand, params)).run(params.duration)
    out = []
    for tag, p, n, f, c in log:
        torque = np.cross(c - p.mean(axis=0), f)
        out.append((tag, p, n, f, np.concatenate((f, torque))))
    return out


# --------------------------------------------------------------------------------------------
# timing


def _planner(kind: str, solver: str):
    if kind == "centroid":
        return F.CentroidForcePlanner(solver=solver)
    return F.FrictionConePlanner(solver=solver)


def _workspaces(planner) -> list:
    return [entry[0] for entry in planner._ws._main.values()]


def replay(kind: str, solver: str, sequence: list, replays: int, check: bool = False) -> dict:
    """Replay the sequence through fresh planners (one per controller planner) ``replays``
    times after one untimed replay; per call: time [us], contacts, iterations, status, and the
    forces of the first timed replay."""
    planners = {"main": _planner(kind, solver), "handoff": _planner(kind, solver)}
    clock = time.perf_counter_ns
    n = len(sequence)
    times = np.empty((replays, n))
    iters = np.full((replays, n), -1)
    statuses: list[str] = []
    forces = []
    first_statuses: list[str] = []
    for r in range(-1, replays):
        gc.collect()
        for k, (tag, p, nrm, f, w) in enumerate(sequence):
            planner = planners[tag]
            if kind == "centroid":
                t0 = clock()
                plan = planner.plan(p, f, check=check)
                t1 = clock()
            else:
                t0 = clock()
                plan = planner.plan(p, nrm, w, check=check)
                t1 = clock()
            if r < 0:
                continue
            times[r, k] = (t1 - t0) * 1e-3
            iters[r, k] = -1 if plan.iterations is None else plan.iterations
            statuses.append(plan.status)
            if r == 0:
                forces.append(plan.forces)
                first_statuses.append(plan.status)
    out = {
        "times_us": times,
        "iterations": iters,
        "statuses": statuses,
        "forces": forces,
        "first_statuses": first_statuses,
    }
    if solver == F.ACTIVE_SET:  # plans the active set left to OSQP, all replays
        out["osqp_fallbacks"] = int(sum(pl.active_set_fallbacks for pl in planners.values()))
    if solver in (F.PERSISTENT, F.CLOSED_FORM, F.ACTIVE_SET):
        wss = [ws for pl in planners.values() for ws in _workspaces(pl)]
        out["refinements"] = int(sum(ws.refinements for ws in wss))
        out["continuations"] = int(sum(ws.continuations for ws in wss))
    return out


def _deviation(run: dict, reference: dict, idx: np.ndarray) -> tuple[float, int]:
    """(largest force deviation [N] from ``reference``'s over the plans of ``idx`` that neither
    relaxed, how many were left out as relaxed)."""
    dev, left_out = 0.0, 0
    for k in idx:
        if F.STATUS_RELAXED in (run["first_statuses"][k], reference["first_statuses"][k]):
            left_out += 1
            continue
        dev = max(dev, float(np.abs(run["forces"][k] - reference["forces"][k]).max()))
    return dev, left_out


def _details(run: dict, mask: np.ndarray, reference: dict | None, exact: dict | None) -> dict:
    its = run["iterations"][:, mask].ravel()
    its = its[its >= 0]
    statuses = np.array(run["statuses"]).reshape(run["times_us"].shape)[:, mask].ravel()
    out: dict = {
        "status": dict(sorted(Counter(statuses.tolist()).items())),
    }
    if its.size:
        out["iterations"] = {
            "mean": float(its.mean()),
            "p50": float(np.median(its)),
            "p95": float(np.percentile(its, 95)),
            "max": int(its.max()),
        }
    for key in ("refinements", "continuations", "osqp_fallbacks"):
        if key in run:
            out[key + "_all_contact_counts"] = run[key]
    idx = np.flatnonzero(mask)
    if exact is not None:
        dev, left_out = _deviation(run, exact, idx)
        out["max_force_deviation_from_quadprog_N"] = dev
        out["relaxed_plans_left_out"] = left_out
        out["equal_accuracy"] = bool(dev <= EQUAL_ACCURACY_N)
    if reference is not None:
        dev = max(float(np.abs(run["forces"][k] - reference["forces"][k]).max()) for k in idx)
        out["max_force_deviation_from_daqp_N"] = dev
    return out


def timing_rows(sequence: list, replays: int) -> tuple[list[Timing], dict, dict]:
    counts = np.array([len(entry[1]) for entry in sequence])
    slow_replays = 1
    have_daqp = "daqp" in qpsolvers.available_solvers
    have_proxqp = "proxqp" in qpsolvers.available_solvers
    if not have_proxqp:
        print(
            "note: proxsuite is not installed: no proxqp-direct or qpsolvers-proxqp rows "
            "(pip install 'handctl[bench]')"
        )
    rows: list[Timing] = []
    details: dict[str, dict] = {}
    for kind in ("centroid", "friction-cone"):
        paths = [
            ("osqp-persistent", F.PERSISTENT, False, replays),
            ("osqp-persistent+checks", F.PERSISTENT, True, replays),
        ]
        if kind == "centroid":
            paths.append(("closed-form", F.CLOSED_FORM, False, replays))
        else:
            paths.append(("active-set", F.ACTIVE_SET, False, replays))
        if have_proxqp:
            paths.insert(0, ("proxqp-direct", F.PROXQP_DIRECT, False, replays))
        if have_daqp:
            paths.insert(0, ("daqp-direct", F.DAQP_DIRECT, False, replays))
        paths += [(f"qpsolvers-{q}", q, False, slow_replays) for q in QP_SOLVERS]
        runs = {label: replay(kind, solver, sequence, count, check) for label, solver, check,
                count in paths}  # fmt: skip
        reference = runs.get("daqp-direct")
        exact = runs.get("qpsolvers-quadprog")
        for nc in (3, 4):
            mask = counts == nc
            if not mask.any():
                continue
            for label, *_ in paths:
                name = f"{kind}/{nc}c/{label}"
                t = runs[label]["times_us"][:, mask].ravel()
                rows.append(Timing(name, float(np.median(t)), float(np.percentile(t, 95)), t.size))
                details[name] = _details(runs[label], mask, reference, exact)
    return rows, _ratios(rows), details


def _ratios(rows: list[Timing]) -> dict[str, float]:
    med = {r.name: r.median_us for r in rows}
    ratios: dict[str, float] = {}
    for planner in ("centroid", "friction-cone"):
        for nc in (3, 4):
            base = med.get(f"{planner}/{nc}c/osqp-persistent")
            if base is None:
                continue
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
            prox = med.get(f"{planner}/{nc}c/proxqp-direct")
            if prox is not None:
                ratios[f"{planner}/{nc}c: osqp-persistent / proxqp-direct"] = base / prox
                if direct is not None:
                    ratios[f"{planner}/{nc}c: proxqp-direct / daqp-direct"] = prox / direct
    for (planner, nc), (ours, peer, median, p95) in fastest_peers(rows).items():
        ratios[f"{planner}/{nc}c: {ours} / fastest peer ({peer}), median"] = median
        ratios[f"{planner}/{nc}c: {ours} / fastest peer ({peer}), p95"] = p95
    return ratios


#: the path each planner takes by default: the controller's centroid planner plans with the
#: closed form, the friction-cone planner's default solver is its compiled active set
DEFAULT_PATH = {"centroid": "closed-form", "friction-cone": "active-set"}
#: the other solvers' rows (our own paths and the +checks rows are not peers)
PEER_PREFIXES = ("daqp-direct", "proxqp-direct", "qpsolvers-")


def fastest_peers(rows: list[Timing]) -> dict[tuple[str, int], tuple[str, str, float, float]]:
    """Per (planner, contacts): (our default path, the peer with the lowest median, our median /
    its median, our p95 / its p95), all from rows of this run."""
    by_name = {r.name: r for r in rows}
    out = {}
    for planner, ours in DEFAULT_PATH.items():
        for nc in (3, 4):
            own = by_name.get(f"{planner}/{nc}c/{ours}")
            prefix = f"{planner}/{nc}c/"
            peers = [
                r for r in rows
                if r.name.startswith(prefix) and r.name[len(prefix):].startswith(PEER_PREFIXES)
            ]  # fmt: skip
            if own is None or not peers:
                continue
            best = min(peers, key=lambda r: r.median_us)
            label = best.name[len(prefix) :]
            out[(planner, nc)] = (ours, label, own.median_us / best.median_us,
                                  own.p95_us / best.p95_us)  # fmt: skip
    return out


def print_iterations(details: dict) -> None:
    print()
    print(
        "| row | iterations mean | p50 | p95 | max | refinements | statuses "
        f"| max force deviation from quadprog [N] (equal: <= {EQUAL_ACCURACY_N:g}) |"
    )
    print("|---|--:|--:|--:|--:|--:|---|--:|")
    for name, d in details.items():
        it = d.get("iterations")
        its = (
            "| | | |"
            if it is None
            else f"{it['mean']:.1f} | {it['p50']:.0f} | {it['p95']:.0f} | {it['max']}"
        )
        status = ", ".join(f"{k} {v}" for k, v in d["status"].items())
        ref = d.get("refinements_all_contact_counts", "")
        dev = d.get("max_force_deviation_from_quadprog_N")
        dev_text = ""
        if dev is not None:
            dev_text = f"{dev:.1e} ({'equal' if d['equal_accuracy'] else 'NOT equal'})"
        print(f"| {name} | {its} | {ref} | {status} | {dev_text} |")


def check_targets(rows: list[Timing]) -> dict[str, dict]:
    by_name = {r.name: r for r in rows}
    out = {}
    # issue 24: each planner's default path at least as fast as the fastest peer (median, p95)
    for (planner, nc), (ours, peer, median, p95) in fastest_peers(rows).items():
        name = f"{planner}/{nc}c/{ours} <= fastest peer"
        met = median <= 1.0 and p95 <= 1.0
        out[name] = {"peer": peer, "median_ratio": median, "p95_ratio": p95, "met": bool(met)}
        print(
            f"target {name} ({peer}): median {median:.2f}x, p95 {p95:.2f}x: "
            f"{'met' if met else 'NOT met'}"
        )
    for name, (median, p95) in TARGETS.items():
        r = by_name.get(name)
        if r is None:
            continue
        met = r.median_us <= median and (p95 is None or r.p95_us <= p95)
        out[name] = {"median_us": median, "p95_us": p95, "met": bool(met)}
        p95_text = "" if p95 is None else f", p95 {r.p95_us:.1f} us (<= {p95:.0f})"
        print(
            f"target {name}: median {r.median_us:.1f} us (<= {median:.0f}){p95_text}: "
            f"{'met' if met else 'NOT met'}"
        )
    return out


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


def add_arguments(parser) -> None:
    """The options of ``handctl bench forces``."""
    parser.add_argument("--json", type=file_path, metavar="FILE", help="write the report to FILE")
    parser.add_argument(
        "--replays", type=integer(1, 10000), default=5, help="timed replays of the sequence"
    )
    parser.add_argument(
        "--compare",
        type=integer(0, 100000),
        default=200,
        metavar="N",
        help="grasps in the planner comparison (0: skip it)",
    )
    parser.add_argument("--seed", type=seed, default=0, help="seed of the Fig. 5 episode")
    parser.add_argument(
        "--hand", default="shadow", choices=HANDS, help="the hand of the Fig. 5 episode"
    )


def run(argv: list[str] | None = None) -> dict:
    """``handctl bench forces`` with the options ``argv``."""
    return main(standalone("handctl bench forces", __doc__, add_arguments).parse_args(argv))


def main(args) -> dict:
    t0 = time.perf_counter()
    sequence = record_closed_loop(args.seed, args.hand)
    record_s = time.perf_counter() - t0
    counts = np.array([len(entry[1]) for entry in sequence])
    print(
        f"recorded {len(sequence)} plans of a {args.hand} Fig. 5 closed loop (seed {args.seed}) in "
        f"{record_s:.1f} s: {int((counts == 3).sum())} with 3 contacts, "
        f"{int((counts == 4).sum())} with 4"
    )
    rows, ratios, details = timing_rows(sequence, max(1, args.replays))
    print_table(rows, ratios)
    print_iterations(details)
    targets = check_targets(rows)
    comparison = compare(args.compare, args.seed + 1) if args.compare > 0 else []
    if comparison:
        print_comparison(comparison)
    out = report(
        "forces",
        rows,
        ratios,
        details=details,
        targets=targets,
        comparison=comparison,
        sequence={
            "source": "MuJoCo Fig. 5 closed loop (benchmarks.harness.build(hand_setup(hand), "
            "seed))",
            "hand": args.hand,
            "seed": args.seed,
            "plans": len(sequence),
            "plans_by_contacts": {str(k): int((counts == k).sum()) for k in np.unique(counts)},
        },
        settings={
            "osqp": F.OSQPSettings().as_kwargs(),
            "replays": args.replays,
            "seed": args.seed,
        },
    )
    if args.json:
        write_json(out, args.json)
        print(f"wrote {args.json}")
    return out


if __name__ == "__main__":
    run(sys.argv[1:])
