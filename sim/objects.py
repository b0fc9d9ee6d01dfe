"""The manipulated object: its parameters (:class:`ObjectSpec`) and its analytic surface.

One place states the object's defaults (the paper's 5 cm sphere); both plants and the grasp
finder read them from here. The surface queries (:func:`surface_query`) are exact for every shape
and serve the geometric plant, the grasp finder and the tests that check MuJoCo's contacts.

Shapes and their ``size`` (MuJoCo's convention, object frame: the symmetry axis is z):

| shape       | size                              |
|-------------|-----------------------------------|
| sphere      | (radius,)                         |
| ellipsoid   | (a, b, c) semi-axes along x, y, z |
| cylinder    | (radius, half_length)             |
| capsule     | (radius, half_length) of the straight part |
| superquadric | (a, b, c, e): ``|x/a|^e + |y/b|^e + |z/c|^e = 1``, e >= 2 (convex) |

(A superquadric of exponent 2 is the ellipsoid; 4 is a rounded cube.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from handctl.errors import PlantError


def is_number(value) -> bool:
    """True for a real, finite number (bools and numeric strings are not numbers here)."""
    return (
        not isinstance(value, bool)
        and isinstance(value, (int, float, np.integer, np.floating))
        and math.isfinite(value)
    )


def check_length(name: str, value, allow_zero: bool = False) -> float:
    """``value`` as a float if it is a finite number > 0 (>= 0 with ``allow_zero``) [m], else
    a :class:`PlantError` naming ``name``."""
    if not is_number(value) or not (value >= 0 if allow_zero else value > 0):
        bound = ">= 0" if allow_zero else "> 0"
        raise PlantError(f"{name} must be a finite number {bound}, got {value!r}")
    return float(value)


#: Valid object shapes and the number of ``size`` entries each takes.
SHAPES = {"sphere": 1, "ellipsoid": 3, "cylinder": 2, "capsule": 2, "superquadric": 4}


@dataclass(frozen=True)
class ObjectSpec:
    """The object the hand holds (a free body). Defaults: the paper's sphere of 5 cm diameter.

    shape: one of :data:`SHAPES` (``"sphere"``, ``"ellipsoid"``, ``"cylinder"``, ``"capsule"``).
    size: shape parameters [m], see the module docstring; (0.025,) = 5 cm diameter sphere.
    mass: [kg]; 0.05 kg is a light plastic ball of 5 cm (density ~760 kg/m^3), well within
        the Shadow fingers' force range (4 fingertips at ~0.5 N each hold it with friction 1).
    friction: sliding friction coefficient [-] of the object's surface. 1.0 (rubber-like pad on
        plastic): with palm-down holding the fingers carry the weight by friction, and 1.0
        leaves a margin of ~2 over the ~0.5 tangential/normal ratio a 4-finger grasp needs.
        MuJoCo combines it with the hand's (1.0) by taking the maximum.
    torsional_friction: torsional friction [m] (torque per unit normal force), used with
        condim 4: resists spinning about the contact normal, which soft fingertip pads have.
    condim: MuJoCo contact dimensionality of the object's contacts (3: sliding friction only,
        4: plus torsional, 6: plus rolling). 4 by default, see sim/README.md.
    """

    shape: str = "sphere"
    size: tuple[float, ...] = (0.025,)
    mass: float = 0.05
    friction: float = 1.0
    torsional_friction: float = 0.005
    condim: int = 4

    def __post_init__(self):
        if not isinstance(self.shape, str) or self.shape not in SHAPES:
            raise PlantError(f"unknown object shape {self.shape!r}; valid: {', '.join(SHAPES)}")
        size = self.size
        if is_number(size):
            size = (size,)
        sequence = isinstance(size, (tuple, list)) or (
            isinstance(size, np.ndarray) and size.ndim == 1
        )
        if not sequence or not all(map(is_number, size)):
            raise PlantError(
                f"object size must be a tuple of positive, finite numbers [m], got {size!r}"
            )
        size = tuple(float(s) for s in size)
        object.__setattr__(self, "size", size)
        if len(size) != SHAPES[self.shape]:
            raise PlantError(
                f"a {self.shape} takes {SHAPES[self.shape]} size value(s), got {len(size)}: {size}"
            )
        if not all(s > 0 for s in size):
            raise PlantError(f"object size must be positive and finite, got {size}")
        if self.shape == "superquadric" and not 2.0 <= size[3] <= 20.0:
            raise PlantError(
                f"a superquadric's exponent (size[3]) must be in [2, 20] (convex), got {size[3]}"
            )
        if not (is_number(self.mass) and self.mass > 0):
            raise PlantError(f"object mass must be positive and finite [kg], got {self.mass!r}")
        if not (is_number(self.friction) and self.friction > 0):
            raise PlantError(f"object friction must be positive and finite, got {self.friction!r}")
        if not (is_number(self.torsional_friction) and self.torsional_friction >= 0):
            raise PlantError(
                f"object torsional_friction must be >= 0 [m], got {self.torsional_friction!r}"
            )
        if isinstance(self.condim, bool) or self.condim not in (1, 3, 4, 6):
            raise PlantError(f"object condim must be one of 1, 3, 4, 6, got {self.condim!r}")

    @property
    def bounding_radius(self) -> float:
        """Radius [m] of the smallest sphere about the object's origin that holds it."""
        s = self.size
        if self.shape == "sphere":
            return s[0]
        if self.shape == "ellipsoid":
            return max(s)
        if self.shape == "capsule":
            return s[0] + s[1]
        if self.shape == "superquadric":
            # a grid of directions and the corners' (the farthest points of a cube-like one)
            a, e = np.asarray(s[:3]), s[3]
            corners = _sq_radial(np.array([[1.0, 1.0, 1.0]]) * a, a, e)
            grid = superquadric_points(self, 24)
            return float(max(np.linalg.norm(grid, axis=1).max(), np.linalg.norm(corners)))
        return math.hypot(s[0], s[1])

    def inertia(self) -> np.ndarray:
        """Principal moments of inertia (3,) [kg m^2] of the uniform solid, about x, y, z."""
        m, s = self.mass, self.size
        if self.shape == "sphere":
            return np.full(3, 0.4 * m * s[0] ** 2)
        if self.shape == "ellipsoid":
            a, b, c = s
            return 0.2 * m * np.array([b * b + c * c, a * a + c * c, a * a + b * b])
        if self.shape == "superquadric":
            return _superquadric_inertia(m, np.asarray(s[:3]), s[3])
        r, h = s  # h: half-length of the straight part
        if self.shape == "cylinder":
            perp = m * (3 * r * r + (2 * h) ** 2) / 12
            return np.array([perp, perp, 0.5 * m * r * r])
        # capsule: a cylinder of length 2h plus two hemispheres (one sphere of radius r)
        v_cyl, v_sph = math.pi * r * r * 2 * h, 4.0 / 3.0 * math.pi * r**3
        m_cyl = m * v_cyl / (v_cyl + v_sph)
        m_sph = m - m_cyl
        L = 2 * h
        axial = 0.5 * m_cyl * r * r + 0.4 * m_sph * r * r
        perp = m_cyl * (L * L / 12 + r * r / 4) + m_sph * (0.4 * r * r + L * L / 4 + 3 * L * r / 8)
        return np.array([perp, perp, axial])


# --------------------------------------------------------------------------------------------
# Analytic surface
# --------------------------------------------------------------------------------------------


def surface_query(spec: ObjectSpec, p_object: np.ndarray):
    """Signed distance, closest surface point and outward normal of points, in the object frame.

    p_object: (k, 3) [m] points in the object frame.
    Returns (distance (k,) [m], negative inside; closest surface point (k, 3) [m]; unit outward
    normal (k, 3) at that point).
    """
    p = np.atleast_2d(np.asarray(p_object, dtype=float))
    if spec.shape == "sphere":
        return _sphere(p, spec.size[0], np.zeros_like(p))
    if spec.shape == "capsule":
        r, h = spec.size
        axis_point = np.zeros_like(p)
        axis_point[:, 2] = np.clip(p[:, 2], -h, h)
        return _sphere(p, r, axis_point)
    if spec.shape == "cylinder":
        return _cylinder(p, *spec.size)
    if spec.shape == "superquadric":
        return _superquadric(p, np.asarray(spec.size[:3], dtype=float), spec.size[3])
    return _ellipsoid(p, np.asarray(spec.size, dtype=float))


def _unit(v: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=1, keepdims=True)
    safe = n[:, 0] > 1e-15
    out = np.where(safe[:, None], v / np.where(n > 1e-15, n, 1.0), fallback)
    return out


def _sphere(p: np.ndarray, r: float, centre: np.ndarray):
    """A sphere of radius r about per-point centres (a capsule is a sphere about its segment)."""
    d = p - centre
    n = _unit(d, np.array([0.0, 0.0, 1.0]))
    dist = np.linalg.norm(d, axis=1) - r
    return dist, centre + r * n, n


def _cylinder(p: np.ndarray, r: float, h: float):
    rho = np.hypot(p[:, 0], p[:, 1])
    radial = _unit(np.c_[p[:, 0], p[:, 1], np.zeros(len(p))], np.array([1.0, 0.0, 0.0]))
    z = p[:, 2]
    dr, dz = rho - r, np.abs(z) - h  # > 0 outside the side / outside the caps
    sz = np.where(z >= 0, 1.0, -1.0)
    cap_n = np.c_[np.zeros(len(p)), np.zeros(len(p)), sz]
    # Closest point: clamp into the solid, then (inside only) push onto the nearest face.
    q = np.c_[radial[:, :2] * np.minimum(rho, r)[:, None], np.clip(z, -h, h)]
    inside = (dr <= 0) & (dz <= 0)
    to_side = inside & (dr >= dz)
    to_cap = inside & ~to_side
    q[to_side, :2] = radial[to_side, :2] * r
    q[to_cap, 2] = sz[to_cap] * h
    outside_dist = np.hypot(np.maximum(dr, 0), np.maximum(dz, 0))
    dist = np.where(inside, np.maximum(dr, dz), outside_dist)
    n = np.where(to_side[:, None], radial, cap_n)
    outside = ~inside
    if np.any(outside):
        n_out = _unit(p[outside] - q[outside], radial[outside])
        # on the rim or off the side/cap: the direction from the closest point to p is normal
        n[outside] = n_out
    return dist, q, n


def _ellipsoid(p: np.ndarray, a: np.ndarray, iters: int = 60):
    """Closest point on an ellipsoid: x_i = a_i^2 p_i / (a_i^2 + t), Newton on t (Eberly)."""
    a2 = a * a
    level = np.sum((p / a) ** 2, axis=1)
    outside = level >= 1.0
    i_min = int(np.argmin(a))
    # Start left of the root, where f(t) = sum(a^2 p^2 / (a^2 + t)^2) - 1 >= 0 (f is convex and
    # decreasing there, so Newton's iterates increase monotonically to the root).
    t = np.where(outside, 0.0, -a2[i_min] + a[i_min] * np.abs(p[:, i_min]))
    with np.errstate(divide="ignore", invalid="ignore"):
        x = _ellipsoid_newton(p, a2, t, iters)
    # Points on the medial disc of an inside query (p_min = 0) may not converge: project them
    # radially instead (any such point is a valid, if not the unique, nearest point).
    bad = ~np.all(np.isfinite(x), axis=1)
    if np.any(bad):
        x[bad] = p[bad] / np.sqrt(np.maximum(level[bad], 1e-300))[:, None]
    n = _unit(x / a2, np.array([0.0, 0.0, 1.0]))
    dist = np.linalg.norm(p - x, axis=1) * np.where(outside, 1.0, -1.0)
    return dist, x, n


def _ellipsoid_newton(p, a2, t, iters):
    for _ in range(iters):
        den = a2 + t[:, None]
        f = np.sum(a2 * p * p / den**2, axis=1) - 1.0  # sum((x_i / a_i)^2) - 1
        df = -2.0 * np.sum(a2 * p * p / den**3, axis=1)
        step = f / np.where(df < -1e-300, df, -1e-300)
        t = t - step
        if not np.any(np.abs(step) > 1e-16 + 1e-13 * np.abs(t)):
            break
    return a2 * p / (a2 + t[:, None])


# --------------------------------------------------------------------------------------------
# Superquadric (a rounded box)
# --------------------------------------------------------------------------------------------


def _sq_level(p: np.ndarray, a: np.ndarray, e: float) -> np.ndarray:
    """``(sum |p_i / a_i|^e)^(1/e)``: 1 on the surface, homogeneous of degree 1 in p."""
    return np.sum(np.abs(p / a) ** e, axis=1) ** (1.0 / e)


def _sq_normal(x: np.ndarray, a: np.ndarray, e: float) -> np.ndarray:
    g = np.sign(x) * np.abs(x / a) ** (e - 1.0) / a
    return _unit(g, np.array([0.0, 0.0, 1.0]))


def _sq_radial(p: np.ndarray, a: np.ndarray, e: float) -> np.ndarray:
    """The surface point on the ray from the centre through p (p != 0)."""
    level = _sq_level(p, a, e)
    return p / np.maximum(level, 1e-300)[:, None]


def _superquadric(p: np.ndarray, a: np.ndarray, e: float, iters: int = 300):
    """Closest point on a convex superquadric: from the radial projection, steps along the
    tangent component of ``p - x`` projected radially back onto the surface, each point's
    step length halved where it would not bring the point closer and grown where it does (the
    rounded edges curve sharply, a full step overshoots there); stops where ``p - x`` is along
    the normal."""
    safe = np.where(np.linalg.norm(p, axis=1, keepdims=True) > 1e-12, p, [[0.0, 0.0, 1e-9]])
    x = _sq_radial(safe, a, e)
    dist2 = np.sum((p - x) ** 2, axis=1)
    beta = np.ones(len(p))
    for _ in range(iters):
        n = _sq_normal(x, a, e)
        r = p - x
        t = r - np.sum(r * n, axis=1, keepdims=True) * n
        if np.max(np.linalg.norm(t, axis=1)) < 1e-10:
            break
        y = x + beta[:, None] * t
        y = np.where(np.linalg.norm(y, axis=1, keepdims=True) > 1e-12, y, x)
        x_new = _sq_radial(y, a, e)
        d_new = np.sum((p - x_new) ** 2, axis=1)
        better = d_new <= dist2
        x = np.where(better[:, None], x_new, x)
        dist2 = np.where(better, d_new, dist2)
        beta = np.where(better, np.minimum(beta * 1.5, 1.0), beta * 0.5)
    n = _sq_normal(x, a, e)
    outside = _sq_level(safe, a, e) >= 1.0
    dist = np.linalg.norm(p - x, axis=1) * np.where(outside, 1.0, -1.0)
    return dist, x, n


def superquadric_points(spec: ObjectSpec, n: int = 32) -> np.ndarray:
    """Surface points (k, 3) [m] of a superquadric: a latitude/longitude grid of directions
    (n latitudes), projected radially onto the surface (the MuJoCo plant's mesh vertices)."""
    a, e = np.asarray(spec.size[:3], dtype=float), spec.size[3]
    theta = np.linspace(0.0, np.pi, n + 1)[1:-1]
    phi = np.linspace(0.0, 2 * np.pi, 2 * n, endpoint=False)
    T, P = np.meshgrid(theta, phi, indexing="ij")
    d = np.c_[(np.sin(T) * np.cos(P)).ravel(), (np.sin(T) * np.sin(P)).ravel(), np.cos(T).ravel()]
    d = np.vstack([d, [[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]])
    return _sq_radial(d, a, e)


def _superquadric_inertia(m: float, a: np.ndarray, e: float, k: int = 40) -> np.ndarray:
    """Principal moments (3,) [kg m^2] of a uniform solid superquadric, by a midpoint grid over
    its bounding box (k^3 cells; symmetric, so the products of inertia vanish)."""
    u = (np.arange(k) + 0.5) / k * 2.0 - 1.0
    X, Y, Z = np.meshgrid(u * a[0], u * a[1], u * a[2], indexing="ij")
    pts = np.c_[X.ravel(), Y.ravel(), Z.ravel()]
    inside = _sq_level(pts, a, e) <= 1.0
    q = pts[inside] ** 2
    second = q.mean(axis=0)  # E[x^2], E[y^2], E[z^2] over the solid
    return m * np.array([second[1] + second[2], second[0] + second[2], second[0] + second[1]])
