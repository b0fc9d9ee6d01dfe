"""Initial grasp synthesis: a hand configuration with fingertip pads on a sphere.

The paper assumes "the object is located in a suitable pose relative to the hand and desired grasp
points are known". We compute them once, before control starts, for a sphere of a given radius
(this is the only place that knows the object's size; the controller never sees it).

Decision variables: the joints of the grasping fingers and the sphere centre ``c`` (the object's
start pose follows from the grasp). Constraints (SLSQP): every grasping pad sphere touches the
object, ``|p_tip_i - c| = R + r_i``, and the contact lies on the pad: the direction from the pad
centre to ``c``, in the tip frame, is within ``pad_cone`` of the pad's outward normal. Objective:
keep the contact centroids close to the object's centre (for all four contacts and for every
three-finger subset the gait will hold with), which spreads the contacts as widely as the hand
allows and keeps the centroid planner's force directions close to the contact normals; plus a
penalty that keeps the joints away from their limits. Multi-start from seeded random q; each
feasible answer is polished, answers that agree are one local optimum (:func:`grasp_optima`), and
the choice among the optima is the best objective, the joint margin breaking near-ties.

The search is not well posed across machines: nearly every start ends in a local optimum of its
own, and which one hinges on the last bits of the arithmetic (another BLAS kernel, another CPU).
The grasps of the shipped hands' experiments are therefore searched once and shipped
(``handctl/data/grasps.json``, :mod:`handctl.benchmarks.grasp_table`);
:func:`synthesize_sphere_grasp` returns a shipped grasp when its arguments name one.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
from scipy.optimize import minimize

from handctl.errors import InputError
from handctl.model.hand import HandModel
from handctl.resources import cache_dir

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class GraspSynthesisParams:
    """Parameters of :func:`synthesize_sphere_grasp`.

    pad_cone: largest angle between the contact direction and the pad normal [rad].
    limit_weight: weight of the joint-limit margin penalty [1/m^2-equivalent, dimensionless].
    limit_margin: fraction of each joint's range kept free at both ends [-].
    starts: number of random starts.
    max_iter: SLSQP iterations per start.
    feasibility_tol: largest contact-constraint violation accepted [m].
    clearance: smallest gap kept between the object and every hand link but the pads [m].
    polish_ftol, polish_iter: each feasible answer is solved again from itself to this SLSQP
        tolerance [m^2] in at most this many iterations (its answer then no longer hinges on
        where the first solve stopped).
    same_optimum: answers within this distance (largest coordinate difference, [rad] and [m])
        are one local optimum.
    choice_band: optima within this fraction of the best objective count as equally good; the
        one with the largest joint-limit margin among them is chosen [-].
    finger_gap: smallest distance kept between the links of different fingers [m] (Pinocchio's
        distances between the URDF's collision primitives); None: not constrained, the search
        of the shipped grasps, which put the Shadow's M and R through each other (issue 23).
    support: three of the grasp's fingers on which the object must be able to rest without
        the others (the finger gait's group that holds while the thumb explores): the sphere's
        centre stands over their contacts' triangle, seen along gravity (world -z, the shipped
        plants'), at least ``support_margin`` inside each edge; empty: not constrained.
    support_margin: that distance [m]. A group that holds while the object turns by an angle
        a needs about ``radius * sin(a)`` more (its contacts swing under the centre).
    support_turn, support_axis: the margin is kept also with the contacts turned by
        ``-support_turn`` and ``+support_turn`` [rad] about ``support_axis`` (the hand's base
        frame) through the centre: the triangle as it swings while the object turns (0: at the
        grasp only).
    """

    pad_cone: float = np.deg2rad(35.0)
    limit_weight: float = 2e-4
    limit_margin: float = 0.05
    starts: int = 12
    max_iter: int = 200
    feasibility_tol: float = 1e-5
    clearance: float = 0.002
    polish_ftol: float = 1e-15
    polish_iter: int = 500
    same_optimum: float = 1e-3
    choice_band: float = 0.02
    # not in the repr: a search without it keeps the name it had before the field existed
    # (:func:`grasp_search_key` adds it when set)
    finger_gap: float | None = dataclasses.field(default=None, repr=False)
    support: tuple[str, ...] = dataclasses.field(default=(), repr=False)
    support_margin: float = dataclasses.field(default=0.0, repr=False)
    support_turn: float = dataclasses.field(default=0.0, repr=False)
    support_axis: tuple[float, float, float] = dataclasses.field(
        default=(1.0, 0.0, 0.0), repr=False
    )

    def __post_init__(self):
        for name, low, high in (
            ("pad_cone", 0.0, np.pi / 2),
            ("limit_weight", 0.0, np.inf),
            ("limit_margin", 0.0, 0.5),
            ("feasibility_tol", 0.0, np.inf),
            ("clearance", 0.0, np.inf),
            ("polish_ftol", 0.0, np.inf),
            ("same_optimum", 0.0, np.inf),
            ("choice_band", 0.0, np.inf),
        ):
            value = getattr(self, name)
            if not (_is_real(value) and np.isfinite(value) and low <= value < high):
                raise InputError(
                    f"GraspSynthesisParams.{name} must be a finite number in [{low}, {high}), "
                    f"got {value!r}"
                )
        gap = self.finger_gap
        if gap is not None and not (_is_real(gap) and np.isfinite(gap) and 0.0 <= gap < 0.05):
            raise InputError(
                f"GraspSynthesisParams.finger_gap must be None or a finite number in [0, 0.05) "
                f"[m], got {gap!r}"
            )
        support = self.support
        if (
            not isinstance(support, tuple)
            or len(support) not in (0, 3)
            or not all(isinstance(f, str) for f in support)
        ):
            raise InputError(
                f"GraspSynthesisParams.support must be () or a tuple of three finger names, "
                f"got {self.support!r}"
            )
        m = self.support_margin
        if not (_is_real(m) and np.isfinite(m) and 0.0 <= m < 0.05):
            raise InputError(
                f"GraspSynthesisParams.support_margin must be a finite number in [0, 0.05) [m], "
                f"got {m!r}"
            )
        turn = self.support_turn
        if not (_is_real(turn) and np.isfinite(turn) and 0.0 <= turn < np.pi / 2):
            raise InputError(
                f"GraspSynthesisParams.support_turn must be in [0, pi/2) [rad], got {turn!r}"
            )
        try:
            axis = np.asarray(self.support_axis, dtype=float)
        except (TypeError, ValueError):
            axis = np.full(0, np.nan)
        if axis.shape != (3,) or not np.all(np.isfinite(axis)) or np.linalg.norm(axis) < 1e-9:
            raise InputError(
                f"GraspSynthesisParams.support_axis must be a nonzero (3,) vector, "
                f"got {self.support_axis!r}"
            )
        for name in ("starts", "max_iter", "polish_iter"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise InputError(
                    f"GraspSynthesisParams.{name} must be an integer >= 1, got {value!r}"
                )


def _is_real(value) -> bool:
    return not isinstance(value, bool) and isinstance(value, (int, float, np.integer, np.floating))


@dataclass(frozen=True)
class SphereGrasp:
    """A grasp of a sphere.

    q: hand configuration (nq,) [rad].
    center_world: sphere centre (3,) [m].
    radius: sphere radius [m].
    fingers: grasping fingers.
    p_world_contact: contact points (nf, 3) [m] on the sphere surface.
    n_world_contact: contact normals (nf, 3), object to finger.
    centroid_offset: distance of the contacts' centroid from the centre [m].
    limit_margin: smallest distance of a grasping joint to its limit, fraction of its range [-].
    source: where it came from: ``"shipped"`` (handctl's table), ``"cache"`` or ``"search"``.
    key: the name of the search that made it (:func:`synthesize_sphere_grasp`).
    objective: the search's objective at it (NaN when not searched in this process) [m^2].
    """

    q: np.ndarray
    center_world: np.ndarray
    radius: float
    fingers: tuple[str, ...]
    p_world_contact: np.ndarray
    n_world_contact: np.ndarray
    centroid_offset: float
    limit_margin: float
    source: str = "search"
    key: str = ""
    objective: float = float("nan")

    def T_world_object(self) -> np.ndarray:
        """The object's start pose (4, 4): at the centre, axes aligned with the world."""
        T = np.eye(4)
        T[:3, 3] = self.center_world
        return T


def grasp_search_key(
    hand: HandModel, radius, fingers, params=None, q_rest=None, seed: int = 0
) -> str:
    """The name of a search: a digest of everything its answer depends on (the arguments of
    :func:`synthesize_sphere_grasp`; ``params`` None: the defaults).

    The URDF by its content, not by where it is installed (one name for every install); the
    mount and ``q_rest`` rounded to 1e-9 so that the last bits of how a caller computed them
    (another BLAS kernel) do not change the name.
    """
    params = GraspSynthesisParams() if params is None else params
    digest = hashlib.sha256()
    digest.update(Path(hand.description.urdf_path).read_bytes())
    described = dataclasses.replace(
        hand.description, urdf_path=Path(hand.description.urdf_path).name
    )
    digest.update(repr(described).encode())
    digest.update(repr(_rounded(hand.T_world_base.homogeneous)).encode())
    q_key = None if q_rest is None else _rounded(hand.check_q(q_rest, "q_rest"))
    digest.update(repr((float(radius), tuple(fingers), q_key, params, seed)).encode())
    if params.finger_gap is not None:
        digest.update(repr(("finger_gap", float(params.finger_gap))).encode())
    if params.support:
        digest.update(repr(("support", params.support, float(params.support_margin))).encode())
        if params.support_turn:
            turn = (float(params.support_turn), _rounded(np.asarray(params.support_axis, float)))
            digest.update(repr(("support_turn", turn)).encode())
    return f"{hand.name}-{digest.hexdigest()[:20]}"


def _rounded(a: np.ndarray) -> list:
    return (np.round(np.asarray(a, dtype=float), 9) + 0.0).tolist()  # + 0.0: no -0.0


def _cache_path(key: str) -> Path:
    """The user cache file of a search's optima (:func:`grasp_optima`)."""
    return cache_dir("grasps", f"{key}-optima.npz")


def _shipped() -> dict:
    """The shipped grasp table (``handctl/data/grasps.json``, :mod:`handctl.benchmarks.grasp_table`
    writes it): search name -> entry with ``q`` and ``c``."""
    global _SHIPPED
    if _SHIPPED is None:
        from importlib import resources

        text = resources.files("handctl").joinpath("data", SHIPPED_GRASPS).read_text()
        _SHIPPED = json.loads(text)["grasps"]
    return _SHIPPED


#: the file of the shipped grasp table in ``handctl/data``
SHIPPED_GRASPS = "grasps.json"
_SHIPPED: dict | None = None


def synthesize_sphere_grasp(
    hand: HandModel,
    radius: float,
    fingers: tuple[str, ...] = ("th", "ff", "mf", "rf"),
    q_rest: np.ndarray | None = None,
    params: GraspSynthesisParams | None = None,
    seed: int = 0,
    cache: bool = True,
    shipped: bool = True,
) -> SphereGrasp:
    """Find a configuration with the pads of ``fingers`` on a sphere of ``radius`` [m].

    The answer is the first of :func:`grasp_optima` (the search). The grasps of the shipped
    hands' experiments are shipped with handctl, made by that search (``shipped``: take a
    shipped grasp when the search's arguments name one): a search's local optimum depends on
    the floating-point order of the machine it runs on (SLSQP from random starts), and every
    figure starts from its grasp, so the figures would be properties of one CPU otherwise.

    q_rest: posture (nq,) of the joints that do not grasp (default: the neutral posture).
    cache: reuse a solution computed before for the same URDF, hand, mount and arguments
        (kept in the user cache folder of :func:`handctl.resources.cache_dir`); the search
        takes seconds.
    The grasp's ``source`` says where it came from: ``"shipped"``, ``"cache"`` or ``"search"``.
    """
    return grasp_optima(hand, radius, fingers, q_rest, params, seed, cache, shipped)[0]


def _check_arguments(hand, radius, fingers, q_rest, params, seed) -> GraspSynthesisParams:
    params = GraspSynthesisParams() if params is None else params
    if not isinstance(params, GraspSynthesisParams):
        raise InputError(f"params must be a GraspSynthesisParams, got {type(params).__name__}")
    if not (_is_real(radius) and np.isfinite(radius) and radius > 0):
        raise InputError(f"radius must be a positive length [m], got {radius!r}")
    if isinstance(fingers, str) or not isinstance(fingers, (tuple, list)):
        raise InputError(f"fingers must be a tuple of finger names, got {fingers!r}")
    hand.finger_indices(fingers)  # HandModelError for an unknown name, listing the fingers
    if len(set(fingers)) != len(fingers) or len(fingers) < 3:
        raise InputError(f"fingers must be at least 3 distinct fingers, got {fingers!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InputError(f"seed must be an integer >= 0, got {seed!r}")
    if q_rest is not None:
        hand.check_q(q_rest, "q_rest")
    return params


def grasp_optima(
    hand: HandModel,
    radius: float,
    fingers: tuple[str, ...] = ("th", "ff", "mf", "rf"),
    q_rest: np.ndarray | None = None,
    params: GraspSynthesisParams | None = None,
    seed: int = 0,
    cache: bool = True,
    shipped: bool = True,
) -> list[SphereGrasp]:
    """The distinct feasible local optima of the grasp search, the chosen one first.

    SLSQP from ``params.starts`` seeded random starts; each feasible answer is polished (SLSQP
    again from it, to ``params.polish_ftol``) and answers within ``params.same_optimum`` of
    each other are one optimum. The choice is margin-aware: among the optima whose objective is
    within ``params.choice_band`` (relative) of the best, the one with the largest joint-limit
    margin; the others follow by objective. Which optima a start ends in depends on the
    machine's round-off (:mod:`handctl.benchmarks.grasp_table`); ``shipped``: the optima of a
    search in the shipped table are the table's, the same on every machine. ``cache``: a search
    run before on this machine is read from the user cache folder.
    Raises InputError when no start gives a feasible grasp.
    """
    params = _check_arguments(hand, radius, fingers, q_rest, params, seed)
    key = grasp_search_key(hand, radius, fingers, params, q_rest, seed)
    radius, fingers = float(radius), tuple(fingers)
    if shipped and key in _shipped():
        _log.info("initial grasp %s shipped with handctl", key)
        return [
            dataclasses.replace(
                _grasp_from(
                    hand, np.array(o["q"]), np.array(o["c"]), radius, fingers, "shipped", key
                ),
                objective=float(o["objective"]),
            )
            for o in _shipped()[key]["optima"]
        ]
    path = _cache_path(key)
    if cache and path.is_file():
        _log.info("initial grasp from the cache %s", path)
        with np.load(path) as data:
            return [
                dataclasses.replace(
                    _grasp_from(hand, q, c, radius, fingers, "cache", key), objective=float(f)
                )
                for q, c, f in zip(data["q"], data["c"], data["f"], strict=True)
            ]
    problem = _GraspProblem(hand, radius, fingers, q_rest, params)
    rng = np.random.default_rng(seed)
    found: list[tuple[float, np.ndarray]] = []
    for _ in range(params.starts):
        x = problem.solve(problem.start(rng), params.max_iter, 1e-12)
        if problem.violation(x) > params.feasibility_tol:
            continue
        x = problem.solve(x, params.polish_iter, params.polish_ftol)
        if problem.violation(x) > params.feasibility_tol:
            continue
        found.append((float(problem.objective(x)), x))
    if not found:
        raise InputError(
            f"no grasp of a sphere of radius {radius} m found for fingers {fingers} on "
            f"the {hand.name} hand in {params.starts} starts"
        )
    optima: list[tuple[float, np.ndarray]] = []
    for f, x in sorted(found, key=lambda item: item[0]):
        if all(np.max(np.abs(x - y)) > params.same_optimum for _, y in optima):
            optima.append((f, x))
    grasps = []
    for f, x in optima:
        q, c = problem.unpack(x)
        grasp = _grasp_from(hand, q, c, radius, fingers, "search", key)
        grasps.append(dataclasses.replace(grasp, objective=f))
    best = grasps[0].objective
    band = [g for g in grasps if g.objective <= best + params.choice_band * abs(best)]
    chosen = max(band, key=lambda g: g.limit_margin)
    grasps = [chosen] + [g for g in grasps if g is not chosen]
    if cache:
        _log.info("initial grasp searched, cached in %s", path)
        _save(
            path,
            q=[g.q for g in grasps],
            c=[g.center_world for g in grasps],
            f=[g.objective for g in grasps],
        )
    return grasps


def _save(path: Path, **arrays) -> None:
    """``np.savez`` to ``path`` by way of a temporary name (a reader never sees half a file)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp.npz")
    np.savez(tmp, **arrays)
    tmp.replace(path)


def perturbed_grasp(
    hand: HandModel,
    grasp: SphereGrasp,
    sigma: float,
    seed: int,
    params: GraspSynthesisParams | None = None,
) -> SphereGrasp:
    """``grasp`` with its grasping joints moved by seeded Gaussian noise of ``sigma`` [rad],
    then projected back onto the search's constraints (the pads on the sphere, the contacts on
    the pads, the clearance; within the joint bounds): the feasible grasp nearest the moved
    joints, the sphere's centre free. Raises InputError if the projection is infeasible."""
    params = GraspSynthesisParams() if params is None else params
    if not (_is_real(sigma) and np.isfinite(sigma) and sigma >= 0):
        raise InputError(f"sigma must be a finite angle >= 0 [rad], got {sigma!r}")
    problem = _GraspProblem(hand, grasp.radius, grasp.fingers, grasp.q, params)
    x0 = problem.pack(grasp.q, grasp.center_world)
    rng = np.random.default_rng(seed)
    target = x0.copy()
    target[:-3] = np.clip(x0[:-3] + rng.normal(0.0, sigma, len(x0) - 3), problem.x_lo, problem.x_hi)
    x = problem.project(target)
    if problem.violation(x) > params.feasibility_tol:
        raise InputError(
            f"no feasible grasp near the perturbed one (sigma {sigma} rad, seed {seed})"
        )
    q, c = problem.unpack(x)
    return _grasp_from(
        hand, q, c, grasp.radius, grasp.fingers, f"{grasp.source}+perturbed", grasp.key
    )


class _GraspProblem:
    """The search's decision variables (the grasping fingers' actuated joints and the sphere
    centre), objective, constraints and SLSQP solve."""

    def __init__(self, hand, radius, fingers, q_rest, params):
        self.hand, self.radius, self.params = hand, radius, params
        self.rows = rows = hand.finger_indices(fingers)
        self.pads = [np.asarray(hand.fingers[i].pad_normal, dtype=float) for i in rows]
        q_base = hand.neutral() if q_rest is None else hand.check_q(q_rest, "q_rest").copy()
        # the search runs over the actuated coordinates (the joints themselves without couplings)
        self.joints = np.concatenate([hand.finger_actuated_indices(f) for f in fingers])
        if hand.coupled:
            q_base = hand.actuated_q(hand.coupled_clamp(q_base))
            lo, hi = hand.lower_a[self.joints], hand.upper_a[self.joints]
        else:
            lo, hi = hand.lower[self.joints], hand.upper[self.joints]
        self.q_base, self.lo, self.hi, self.span = q_base, lo, hi, hi - lo
        self.cfg = hand.configuration(hand.full_q(q_base) if hand.coupled else q_base)
        self.r_tip = hand.tip_radii[rows]
        self.subsets = [list(s) for s in itertools.combinations(range(len(rows)), 3)]
        self.cos_cone = np.cos(params.pad_cone)
        self.clearance = _Clearance(hand, rows, radius, params.clearance)
        gap = params.finger_gap
        self.finger_gaps = None if gap is None else _FingerGaps(hand, gap)
        margin = params.limit_margin * self.span
        self.x_lo, self.x_hi = lo + margin, hi - margin
        self.bounds = list(zip(self.x_lo, self.x_hi, strict=True)) + [(None, None)] * 3
        self.constraints = [
            {"type": "eq", "fun": self.contact_gaps},
            {"type": "ineq", "fun": self.pad_angles},
            {"type": "ineq", "fun": self.clearances},
        ]
        if self.finger_gaps is not None:
            self.constraints.append({"type": "ineq", "fun": self.finger_gap_margins})
        self.support = None
        if params.support:
            if any(f not in fingers for f in params.support):
                raise InputError(
                    f"GraspSynthesisParams.support {params.support} must name fingers of the "
                    f"grasp {tuple(fingers)}"
                )
            self.support = [list(fingers).index(f) for f in params.support]
            axis = hand.T_world_base.rotation @ np.asarray(params.support_axis, dtype=float)
            axis /= np.linalg.norm(axis)
            turns = [0.0] + (
                [-params.support_turn, params.support_turn] if params.support_turn else []
            )
            self.support_turns = [pin.exp3(axis * a) for a in turns]
            self.constraints.append({"type": "ineq", "fun": self.support_margins})

    def pack(self, q, c) -> np.ndarray:
        q_a = self.hand.actuated_q(q) if self.hand.coupled else q
        return np.concatenate([np.asarray(q_a, dtype=float)[self.joints], c])

    def unpack(self, x):
        q = self.q_base.copy()
        q[self.joints] = x[:-3]
        return (self.hand.full_q(q) if self.hand.coupled else q), x[-3:]

    def geometry(self, x):
        q, c = self.unpack(x)
        self.cfg.update(q)
        return q, c, self.cfg.tip_positions()[self.rows]

    def start(self, rng) -> np.ndarray:
        x0_q = rng.uniform(self.x_lo, self.x_hi)
        q0 = self.q_base.copy()
        q0[self.joints] = x0_q
        self.cfg.update(self.hand.full_q(q0) if self.hand.coupled else q0)
        return np.concatenate([x0_q, self.cfg.tip_positions()[self.rows].mean(axis=0)])

    def contacts(self, c, tips) -> np.ndarray:
        """The contact points (nf, 3) [m]: each tip sphere's point nearest the centre ``c``."""
        u = c - tips
        return tips + (u / np.linalg.norm(u, axis=1)[:, None]) * self.r_tip[:, None]

    def objective(self, x) -> float:
        _, c, tips = self.geometry(x)
        p = self.contacts(c, tips)
        cost = np.sum((p.mean(axis=0) - c) ** 2)
        cost += sum(np.sum((p[s].mean(axis=0) - c) ** 2) for s in self.subsets) / len(self.subsets)
        z = (x[:-3] - 0.5 * (self.lo + self.hi)) / (0.5 * self.span)
        return cost + self.params.limit_weight * np.mean(z**8) * self.radius**2

    def contact_gaps(self, x) -> np.ndarray:
        _, c, tips = self.geometry(x)
        return np.linalg.norm(c - tips, axis=1) - (self.radius + self.r_tip)

    def pad_angles(self, x) -> np.ndarray:
        _, c, tips = self.geometry(x)
        self.cfg._frames()
        out = np.empty(len(self.rows))
        for k, i in enumerate(self.rows):
            R = self.cfg.data.oMf[int(self.hand.tip_frame_ids[i])].rotation
            u = R.T @ (c - tips[k])
            out[k] = u @ self.pads[k] / np.linalg.norm(u) - self.cos_cone
        return out

    def clearances(self, x) -> np.ndarray:
        _, c, _ = self.geometry(x)
        return self.clearance(self.cfg, c)

    def finger_gap_margins(self, x) -> np.ndarray:
        self.geometry(x)
        return self.finger_gaps(self.cfg)

    def support_margins(self, x) -> np.ndarray:
        """Per edge of the support fingers' contact triangle seen along gravity (world -z),
        at each of the support turns, the centre's distance inside it minus
        ``support_margin`` [m] (3 per turn)."""
        _, c, tips = self.geometry(x)
        q = self.contacts(c, tips)[self.support] - c
        inside = [support_margins(c + q @ R.T, c) for R in self.support_turns]
        return np.concatenate(inside) - self.params.support_margin

    def violation(self, x) -> float:
        worst = max(
            np.abs(self.contact_gaps(x)).max(),
            max(0.0, -self.pad_angles(x).min()),
            max(0.0, -self.clearances(x).min()),
        )
        if self.finger_gaps is not None:
            worst = max(worst, max(0.0, -self.finger_gap_margins(x).min()))
        if self.support is not None:
            worst = max(worst, max(0.0, -self.support_margins(x).min()))
        return worst

    def project(self, target) -> np.ndarray:
        """The feasible point nearest ``target`` (joints in [rad] against the centre in units
        of the radius)."""
        scale = np.concatenate([np.ones(len(target) - 3), np.full(3, 1.0 / self.radius)])

        def distance(x):
            return float(np.sum(((x - target) * scale) ** 2))

        return self.solve(target, self.params.max_iter, 1e-14, distance)

    def solve(self, x0, max_iter: int, ftol: float, objective=None) -> np.ndarray:
        """SLSQP from ``x0`` on ``objective`` (default: the search's) under the constraints."""
        res = minimize(
            self.objective if objective is None else objective,
            x0,
            method="SLSQP",
            bounds=self.bounds,
            constraints=self.constraints,
            options={"maxiter": max_iter, "ftol": ftol},
        )
        return res.x


def _grasp_from(hand, q, c, radius, fingers, source="search", key="") -> SphereGrasp:
    rows = hand.finger_indices(fingers)
    joints = np.concatenate([hand.finger_joint_indices(f) for f in fingers])
    lo, hi = hand.lower[joints], hand.upper[joints]
    tips = hand.configuration(q).tip_positions()[rows]
    n = (tips - c) / np.linalg.norm(tips - c, axis=1)[:, None]
    p = tips - n * hand.tip_radii[rows][:, None]
    rel = (q[joints] - lo) / (hi - lo)
    return SphereGrasp(
        q=q,
        center_world=c,
        radius=float(radius),
        fingers=tuple(fingers),
        p_world_contact=p,
        n_world_contact=n,
        centroid_offset=float(np.linalg.norm(p.mean(axis=0) - c)),
        limit_margin=float(np.min(np.minimum(rel, 1 - rel))),
        source=source,
        key=key,
    )


class _Clearance:
    """Signed gaps [m] between a sphere and the hand's collision primitives, minus the clearance.

    The grasping fingers' pad spheres are left out (they touch by the equality constraint); their
    distal capsules may touch (gap >= 0) but not cut into the object.
    """

    def __init__(self, hand: HandModel, rows: np.ndarray, radius: float, clearance: float):
        self.hand = hand
        self.geom = hand.collision_model()
        self.gdata = pin.GeometryData(self.geom)
        tip_joints = {hand.model.frames[int(hand.tip_frame_ids[i])].parentJoint for i in rows}
        self.items = []
        for k, obj in enumerate(self.geom.geometryObjects):
            shape = obj.geometry
            kind = type(shape).__name__
            on_grasping_distal = obj.parentJoint in tip_joints
            if kind == "Sphere" and on_grasping_distal:
                continue
            margin = radius + (0.0 if on_grasping_distal else clearance)
            if kind == "Capsule":
                self.items.append((k, "capsule", (shape.radius, shape.halfLength), margin))
            elif kind == "Sphere":
                self.items.append((k, "sphere", (shape.radius,), margin))
            elif kind == "Box":
                self.items.append((k, "box", (np.array(shape.halfSide),), margin))

    def __call__(self, cfg, c: np.ndarray) -> np.ndarray:
        pin.updateGeometryPlacements(self.hand.model, cfg.data, self.geom, self.gdata)
        out = np.empty(len(self.items))
        for j, (k, kind, dims, margin) in enumerate(self.items):
            M = self.gdata.oMg[k]
            local = M.rotation.T @ (c - M.translation)
            if kind == "capsule":
                r, h = dims
                axis_point = np.array([0.0, 0.0, min(max(local[2], -h), h)])
                gap = np.linalg.norm(local - axis_point) - r
            elif kind == "sphere":
                gap = np.linalg.norm(local) - dims[0]
            else:
                outside = np.maximum(np.abs(local) - dims[0], 0.0)
                gap = np.linalg.norm(outside) if outside.any() else np.max(np.abs(local) - dims[0])
            out[j] = gap - margin
        return out


def support_margins(p_world_contact: np.ndarray, center_world: np.ndarray) -> np.ndarray:
    """How far [m] the point ``center_world`` (3,) stands inside each edge of the triangle of
    three contacts ``p_world_contact`` (3, 3), all seen along world z (gravity's direction in
    the shipped plants); edge k is the one opposite contact k, negative: outside it. An object
    whose centre of mass stands inside every edge can rest on the three contacts alone."""
    p = np.asarray(p_world_contact, float)[:, :2]
    c = np.asarray(center_world, float)[:2]
    out = np.empty(3)
    for k in range(3):
        a, b, far = p[(k + 1) % 3], p[(k + 2) % 3], p[k]
        e = b - a
        n = np.array([-e[1], e[0]]) / max(np.linalg.norm(e), 1e-12)
        if n @ (far - a) < 0:
            n = -n
        out[k] = n @ (c - a)
    return out


def finger_clearance(hand: HandModel, q) -> float:
    """The smallest distance [m] between the links of two different fingers of ``hand`` at
    ``q`` (nq,) (negative: they overlap by that much): what ``GraspSynthesisParams.finger_gap``
    keeps at least."""
    gaps = _FingerGaps(hand, 0.0)
    return float(gaps.distances(hand.configuration(hand.check_q(q, "q"))).min())


class _FingerGaps:
    """Distances [m] between the collision primitives of different fingers, minus the gap.

    Every pair of geometry objects whose parent joints belong to two different fingers of the
    hand (the palm's and the forearm's are nobody's), from Pinocchio's distance queries on a
    copy of the hand's collision model.
    """

    def __init__(self, hand: HandModel, gap: float):
        self.hand = hand
        self.gap = float(gap)
        self.geom = hand.collision_model().copy()
        owner = {}
        for finger in hand.finger_names:
            for iq in hand.finger_joint_indices(finger):
                owner[int(iq)] = finger

        def finger_of(obj) -> str | None:
            j = obj.parentJoint
            return owner.get(int(hand.model.joints[j].idx_q)) if j > 0 else None

        objects = self.geom.geometryObjects
        for a in range(len(objects)):
            for b in range(a + 1, len(objects)):
                fa, fb = finger_of(objects[a]), finger_of(objects[b])
                if fa is not None and fb is not None and fa != fb:
                    self.geom.addCollisionPair(pin.CollisionPair(a, b))
        self.gdata = pin.GeometryData(self.geom)
        self.pairs = len(self.geom.collisionPairs)

    def distances(self, cfg) -> np.ndarray:
        """The pairs' distances [m] at ``cfg``'s configuration (negative: penetration)."""
        pin.updateGeometryPlacements(self.hand.model, cfg.data, self.geom, self.gdata)
        pin.computeDistances(self.geom, self.gdata)
        return np.array([r.min_distance for r in self.gdata.distanceResults])

    def __call__(self, cfg) -> np.ndarray:
        return self.distances(cfg) - self.gap
