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
penalty that keeps the joints away from their limits. Multi-start from seeded random q; the best
feasible solution wins.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
from scipy.optimize import minimize

from handctl.errors import InputError
from handctl.hand import HandModel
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
    """

    pad_cone: float = np.deg2rad(35.0)
    limit_weight: float = 2e-4
    limit_margin: float = 0.05
    starts: int = 12
    max_iter: int = 200
    feasibility_tol: float = 1e-5
    clearance: float = 0.002

    def __post_init__(self):
        for name, low, high in (
            ("pad_cone", 0.0, np.pi / 2),
            ("limit_weight", 0.0, np.inf),
            ("limit_margin", 0.0, 0.5),
            ("feasibility_tol", 0.0, np.inf),
            ("clearance", 0.0, np.inf),
        ):
            value = getattr(self, name)
            if not (_is_real(value) and np.isfinite(value) and low <= value < high):
                raise InputError(
                    f"GraspSynthesisParams.{name} must be a finite number in [{low}, {high}), "
                    f"got {value!r}"
                )
        for name in ("starts", "max_iter"):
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
    """

    q: np.ndarray
    center_world: np.ndarray
    radius: float
    fingers: tuple[str, ...]
    p_world_contact: np.ndarray
    n_world_contact: np.ndarray
    centroid_offset: float
    limit_margin: float

    def T_world_object(self) -> np.ndarray:
        """The object's start pose (4, 4): at the centre, axes aligned with the world."""
        T = np.eye(4)
        T[:3, 3] = self.center_world
        return T


def _cache_path(hand: HandModel, key: str) -> Path:
    digest = hashlib.sha256()
    digest.update(Path(hand.description.urdf_path).read_bytes())
    # the URDF by its content (above), not by where it is installed: one cache for every install
    described = dataclasses.replace(
        hand.description, urdf_path=Path(hand.description.urdf_path).name
    )
    digest.update(repr(described).encode())
    digest.update(hand.T_world_base.homogeneous.tobytes())
    digest.update(key.encode())
    return cache_dir("grasps", f"{hand.name}-{digest.hexdigest()[:20]}.npz")


def synthesize_sphere_grasp(
    hand: HandModel,
    radius: float,
    fingers: tuple[str, ...] = ("th", "ff", "mf", "rf"),
    q_rest: np.ndarray | None = None,
    params: GraspSynthesisParams | None = None,
    seed: int = 0,
    cache: bool = True,
) -> SphereGrasp:
    """Find a configuration with the pads of ``fingers`` on a sphere of ``radius`` [m].

    q_rest: posture (nq,) of the joints that do not grasp (default: the neutral posture).
    cache: reuse a solution computed before for the same URDF, hand, mount and arguments
        (kept in the user cache folder of :func:`handctl.resources.cache_dir`); the search
        takes seconds.
    """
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
    q_key = None if q_rest is None else hand.check_q(q_rest, "q_rest").round(12).tolist()
    path = _cache_path(hand, repr((float(radius), tuple(fingers), q_key, params, seed)))
    if cache and path.is_file():
        _log.info("initial grasp from the cache %s", path)
        with np.load(path) as data:
            return _grasp_from(hand, data["q"], data["c"], float(radius), tuple(fingers))
    grasp = _search(hand, float(radius), tuple(fingers), q_rest, params, seed)
    if cache:
        _log.info("initial grasp searched, cached in %s", path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez(tmp, q=grasp.q, c=grasp.center_world)
        tmp.replace(path)
    return grasp


def _search(hand, radius, fingers, q_rest, params, seed) -> SphereGrasp:
    rows = hand.finger_indices(fingers)
    pads = [np.asarray(hand.fingers[i].pad_normal, dtype=float) for i in rows]
    q_base = hand.neutral() if q_rest is None else hand.check_q(q_rest, "q_rest").copy()
    # the search runs over the actuated coordinates (the joints themselves without couplings)
    joints = np.concatenate([hand.finger_actuated_indices(f) for f in fingers])
    if hand.coupled:
        q_base = hand.actuated_q(hand.coupled_clamp(q_base))
        lo, hi = hand.lower_a[joints], hand.upper_a[joints]
    else:
        lo, hi = hand.lower[joints], hand.upper[joints]
    span = hi - lo
    cfg = hand.configuration(hand.full_q(q_base) if hand.coupled else q_base)
    r_tip = hand.tip_radii[rows]
    subsets = [rows_ for rows_ in itertools.combinations(range(len(rows)), 3)]
    cos_cone = np.cos(params.pad_cone)

    def unpack(x):
        q = q_base.copy()
        q[joints] = x[:-3]
        return (hand.full_q(q) if hand.coupled else q), x[-3:]

    def geometry(x):
        q, c = unpack(x)
        cfg.update(q)
        tips = cfg.tip_positions()[rows]
        return q, c, tips

    def contacts(c, tips):
        u = c - tips
        dist = np.linalg.norm(u, axis=1)
        return tips + (u / dist[:, None]) * r_tip[:, None], dist

    def objective(x):
        q, c, tips = geometry(x)
        p, _ = contacts(c, tips)
        cost = np.sum((p.mean(axis=0) - c) ** 2)
        cost += sum(np.sum((p[list(s)].mean(axis=0) - c) ** 2) for s in subsets) / len(subsets)
        z = (x[:-3] - 0.5 * (lo + hi)) / (0.5 * span)
        return cost + params.limit_weight * np.mean(z**8) * radius**2

    clearance = _Clearance(hand, rows, radius, params.clearance)

    def clearance_constraints(x):
        _, c, _ = geometry(x)
        return clearance(cfg, c)

    def eq_constraints(x):
        _, c, tips = geometry(x)
        return np.linalg.norm(c - tips, axis=1) - (radius + r_tip)

    def pad_constraints(x):
        q, c, tips = geometry(x)
        cfg._frames()
        out = []
        for k, i in enumerate(rows):
            R = cfg.data.oMf[int(hand.tip_frame_ids[i])].rotation
            u = R.T @ (c - tips[k])
            out.append(u @ pads[k] / np.linalg.norm(u) - cos_cone)
        return np.array(out)

    rng = np.random.default_rng(seed)
    margin = params.limit_margin * span
    bounds = list(zip(lo + margin, hi - margin, strict=True)) + [(None, None)] * 3
    best = None
    for _ in range(params.starts):
        x0_q = rng.uniform(lo + margin, hi - margin)
        q0 = q_base.copy()
        q0[joints] = x0_q
        cfg.update(hand.full_q(q0) if hand.coupled else q0)
        tips = cfg.tip_positions()[rows]
        x0 = np.concatenate([x0_q, tips.mean(axis=0)])
        res = minimize(
            objective,
            x0,
            method="SLSQP",
            bounds=bounds,
            constraints=[
                {"type": "eq", "fun": eq_constraints},
                {"type": "ineq", "fun": pad_constraints},
                {"type": "ineq", "fun": clearance_constraints},
            ],
            options={"maxiter": params.max_iter, "ftol": 1e-12},
        )
        violation = max(
            np.abs(eq_constraints(res.x)).max(),
            max(0.0, -pad_constraints(res.x).min()),
            max(0.0, -clearance_constraints(res.x).min()),
        )
        if violation > params.feasibility_tol:
            continue
        if best is None or res.fun < best[0]:
            best = (res.fun, res.x)
    if best is None:
        raise InputError(
            f"no grasp of a sphere of radius {radius} m found for fingers {fingers} on the "
            f"{hand.name} hand in {params.starts} starts"
        )
    q, c = unpack(best[1])
    return _grasp_from(hand, q, c, radius, fingers)


def _grasp_from(hand, q, c, radius, fingers) -> SphereGrasp:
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
