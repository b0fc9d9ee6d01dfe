"""Surface exploration: Algorithm 1 of the paper and a faster gradient estimator (section IV).

While the passive fingers hold the object, the active finger slides over the unknown surface.
It never knows the gradient of the objective φ it climbs: it estimates it from the values of φ
it measures along its own path, and follows the estimate in the contact's tangent plane.

Units. φ is normalised by its value when the exploration starts (φ/φ₀, dimensionless), and
lengths in gradients are in ``length_scale`` units (1 cm by default), so a gradient of 0.2 reads
"20 % better per centimetre". This makes the paper's dimensionless constants (σ = 0.15 of the
random initial gradient, ∇max, ε) meaningful on a 5 cm object; the paper does not state its units.

Frames. The contact frame ``c`` has z along the contact normal (object → finger) and x, y in the
tangent plane; ``T_c^r`` (here a rotation ``R_world_contact``, translation irrelevant for
directions) maps it to the world (the paper's time-constant reference frame ``r``), where the
estimate ∇̃φ lives. ``P = diag(1, 1, 0)`` projects onto the tangent plane.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from handctl import validation as check
from handctl.errors import ParameterError
from handctl.model.grasp import _grasp_matrix_unchecked, sigma_min, stability

P_TANGENT = np.diag([1.0, 1.0, 0.0])


@dataclass(frozen=True)
class ExplorationParams:
    """Parameters of Algorithm 1 (defaults from the paper where it gives them).

    sigma_init: std. dev. of the random initial gradient (paper: 0.15) [1/length_scale].
    smoothing: λ of the sliding average of line 8 (paper: 0.9) [-].
    update_every: n, cycles between gradient updates (not given in the paper; ours) [-].
    gain: η, contact speed per unit gradient [m/s] (ours).
    grad_max: ∇max, the norm limit of line 7 (ours) [1/length_scale].
    epsilon: ε, the convergence threshold on the projected gradient (ours) [1/length_scale].
    max_cycles: N_max (ours) [-].
    min_cycles: the ε test of line 3 starts only after this many cycles (ours: the random
        initial gradient of line 2 can be below ε before any slope was measured) [-].
    length_scale: length unit of gradients [m] (ours: 1 cm).
    min_step: a displacement component below this does not give a slope (avoids 0/0) [m].
    limit_aware: the commanded motion (line 11) is restricted to what the finger can do: where
        joints of the active finger sit at a limit and the motion would drive them past it, it
        is projected onto the tangent directions the other joints give without moving the
        contact along the normal (:func:`feasible_tangent_velocity`), and the ε test of line 3
        is on that projection (beyond the paper: at a maximum on the edge of the finger's reach
        the gradient does not vanish, the finger slides along the edge instead of pressing into
        it). False, the default, is the paper's line 11.
    limit_margin: a joint this close to its limit counts as at it [rad].
    slope_point: the position the slopes are taken over: ``"contact"`` (the paper's c, the
        estimated contact point, as noisy as the tactile reading it is fused from) or ``"pad"``
        (the pad sphere's centre from the joint encoders and the kinematics: it travels with
        the contact, by R / (R + r) on a sphere of radius R, and carries no tactile noise, so the
        slopes' regressor is clean; beyond the paper).
    return_to_best: when the exploration ends (ε or N_max), the finger first slides back to
        where the estimator's own smoothed φ (the windowed fit's value at the contact, for
        ``lsq``) was highest on its path, at ``return_gain`` [1/s] times the tangential
        distance, for at most ``return_cycles`` cycles or until within ``return_tolerance`` [m]
        (beyond the paper: near a maximum the noisy estimate wanders, and the finger should
        regrasp at the best point it found, not where the wandering left it). The point is in
        the frame of ``slope_point``.
    best_points: the point ``return_to_best`` returns to is the mean position of the
        ``best_points`` points of the path where the smoothed φ was highest [-] (1, the
        default: the single best one). Near the maximum the finger wanders over a plateau on
        which the smoothed φ differs by its noise; the maximum of those values is the noisiest
        pick, the centroid of the highest ones is not (beyond the paper).
    max_speed: the commanded contact speed of line 11 is at most this [m/s] (0, the default:
        no cap, line 11's ``η`` times the gradient). With a cap, ``gain`` can be raised so that
        the shallow last part of the climb (the slope falls to a few per cent per centimetre
        near a maximum on the edge of the reach) goes at a useful speed, while the steep start
        goes no faster than the cap (beyond the paper).
    value_delay: φ is paired with the finger's configuration this many control cycles ago
        [cycles] (0, the default: the current one). The contact estimator low-passes the
        contact's direction on the pad (in the tip frame, time constant
        ``EstimatorParams.contact_tau``, 0.1 s = 20 cycles of 5 ms), so while the finger slides
        and rolls the estimate trails the contact by about that time constant (~0.6 mm at
        8 mm/s on the 5 cm sphere, which moves the manipulability by ~2 %: the measured φ
        rises where the finger slows down, whichever way it goes, and the fit takes that for
        a slope). With a delay d > 0 the active finger's φ is evaluated at the joints of d
        cycles ago and at the estimated direction on the pad now, placed on the pad of d cycles
        ago, and the slope point of the fit (and the path points of ``return_to_best``) is that
        of d cycles ago: a reading matched with where the finger was when the contact was
        there (beyond the paper). The other fingers' contacts stay the current estimates.

    Line 6 as printed divides one change of φ by each displacement component. Moving along a
    unit direction u it returns ``(g·u) (1/u_x, 1/u_y)``: its component along the motion has the
    sign of the true slope g·u (so the finger climbs), but it is parallel to u only at 45° to
    the contact frame's axes, so the estimate does not settle on the true gradient's direction.
    Any estimator fed by one path sees only the slope along that path; the
    :class:`WindowedLeastSquares` estimator adds a transverse dither to observe both.
    """

    sigma_init: float = 0.15
    smoothing: float = 0.9
    update_every: int = 10
    gain: float = 0.02
    grad_max: float = 1.0
    epsilon: float = 0.01
    max_cycles: int = 800
    min_cycles: int = 300
    length_scale: float = 0.01
    min_step: float = 1e-5
    limit_aware: bool = False
    limit_margin: float = 0.01
    slope_point: str = "contact"
    return_to_best: bool = False
    return_gain: float = 5.0
    return_cycles: int = 100
    return_tolerance: float = 0.0002
    best_points: int = 1
    max_speed: float = 0.0
    value_delay: int = 0

    def __post_init__(self):
        owner = "ExplorationParams"
        if check.number(owner, "smoothing", self.smoothing) >= 1.0:
            raise ParameterError(f"smoothing λ must be in [0, 1), got {self.smoothing!r}")
        for name in ("update_every", "max_cycles"):
            check.integer(owner, name, getattr(self, name), minimum=1)
        check.integer(owner, "min_cycles", self.min_cycles)
        for name in (
            "sigma_init",
            "gain",
            "grad_max",
            "epsilon",
            "min_step",
            "limit_margin",
            "max_speed",
        ):
            check.number(owner, name, getattr(self, name))
        check.flag(owner, "limit_aware", self.limit_aware)
        check.flag(owner, "return_to_best", self.return_to_best)
        check.number(owner, "return_gain", self.return_gain, strict=True)
        check.integer(owner, "return_cycles", self.return_cycles)
        check.number(owner, "return_tolerance", self.return_tolerance)
        check.integer(owner, "best_points", self.best_points, minimum=1)
        check.integer(owner, "value_delay", self.value_delay)
        if self.slope_point not in ("contact", "pad"):
            raise ParameterError(
                f"slope_point must be 'contact' or 'pad', got {self.slope_point!r}"
            )
        check.number(owner, "length_scale", self.length_scale, strict=True)


def contact_rotation(n_world: np.ndarray, hint: np.ndarray | None = None) -> np.ndarray:
    """``R_world_contact`` (3, 3): z along the normal n (3,), x as close to ``hint`` as possible.

    A stable x axis (the previous one, projected) keeps the contact frame from spinning between
    cycles; it does not matter for the algorithm, which works in the world frame.
    """
    z = n_world / np.linalg.norm(n_world)
    if hint is None or abs(hint @ z) > 0.99 * np.linalg.norm(hint):
        hint = np.eye(3)[np.argmin(np.abs(z))]
    x = hint - (hint @ z) * z
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def feasible_tangent_velocity(
    state: ExplorationState, v_world: np.ndarray, margin: float = 0.01
) -> np.ndarray:
    """The part of a tangential contact velocity (3,) [m/s] the active finger can realise.

    The joints of the finger within ``margin`` [rad] of a limit that the minimum-norm joint
    motion of ``v_world`` drives past it are held; the others give the contact velocities
    ``J_f x`` (J_f their columns of the contact Jacobian), of which those without a normal
    component (``n · J_f x = 0``: the contact stays on the surface) span a subspace of the
    tangent plane; ``v_world`` is projected onto it. Reads only the hand's kinematics, its
    joint angles and limits, and the estimated contact (what the controller knows).
    """
    cfg = state.cfg
    hand = cfg.hand
    i = state.active
    finger = hand.finger_names[i]
    idx = hand.finger_joint_indices(finger)
    q, lo, hi = cfg.q[idx], hand.lower[idx], hand.upper[idx]
    at_lo, at_hi = q <= lo + margin, q >= hi - margin
    if not (at_lo.any() or at_hi.any()):
        return v_world
    J = cfg.finger_jacobian(finger, state.p_world_contact[i])  # (3, n_i)
    free = np.ones(len(idx), dtype=bool)
    for _ in range(len(idx)):
        Jf = J[:, free]
        dq = np.zeros(len(idx))
        dq[free] = np.linalg.lstsq(Jf, v_world, rcond=None)[0]
        out = free & ((at_lo & (dq < 0)) | (at_hi & (dq > 0)))
        if not out.any():
            break
        free &= ~out
    if free.all():
        return v_world
    Jf = J[:, free]
    if Jf.shape[1] == 0:
        return np.zeros(3)
    n = state.n_world_contact[i]
    # x with n . Jf x = 0: the null space of the row n^T Jf
    _, s, Vt = np.linalg.svd((n @ Jf)[None, :])
    rank = int(s[0] > 1e-12)
    Z = Vt[rank:].T
    if Z.shape[1] == 0:
        return np.zeros(3)
    U, sv, _ = np.linalg.svd(Jf @ Z, full_matrices=False)
    B = U[:, sv > 1e-9 * max(sv.max(), 1e-30)]
    return B @ (B.T @ v_world)


# -- objectives ----------------------------------------------------------------------------


@dataclass
class ExplorationState:
    """What an objective may look at: the controller's estimates (never the simulator's truth).

    cfg: the hand configuration at the measured q.
    p_world_contact: estimated contact points (nf, 3) [m] (NaN where none).
    n_world_contact: estimated normals (nf, 3), object to finger.
    valid: (nf,) contact believed to exist.
    active: index of the exploring finger.
    next_passive: indices of the fingers that will hold in the next phase.
    T_world_object: the tracked object pose (4, 4), None where not known.
    """

    cfg: object
    p_world_contact: np.ndarray
    n_world_contact: np.ndarray
    valid: np.ndarray
    active: int
    next_passive: np.ndarray
    T_world_object: np.ndarray | None = None

    @classmethod
    def of_controller(cls, ctrl, active: int, next_passive: np.ndarray) -> ExplorationState:
        """The state from a LocalManipulationController's configuration and contact estimates."""
        est = ctrl.estimator
        return cls(
            ctrl.cfg, est.p_world, est.n_world, est.valid, active, next_passive, ctrl.T_object
        )


def manipulability_value(state: ExplorationState) -> float:
    """Eq. (3): ``sqrt(det(J_i J_i^T))`` of the active finger at its contact [m^3/rad^... ]."""
    i = state.active
    rows = np.array([i])
    return float(state.cfg.manipulabilities(state.p_world_contact[rows], rows)[0])


def joint_limit_factor(state: ExplorationState, exponent: float) -> float:
    """Joint-range penalty of the active finger, ``Π_j [4 (q_j - lo)(hi - q_j) / (hi - lo)²]^a``.

    1 in the middle of every range, 0 at a limit; ``exponent`` a (0 switches it off). It turns
    the manipulability into a joint-limit-aware one (beyond the paper), which keeps a finger
    gait from walking the fingers into their limits.
    """
    if exponent <= 0:
        return 1.0
    hand = state.cfg.hand
    idx = hand.finger_joint_indices(hand.finger_names[state.active])
    q, lo, hi = state.cfg.q[idx], hand.lower[idx], hand.upper[idx]
    x = np.clip(4.0 * (q - lo) * (hi - q) / (hi - lo) ** 2, 0.0, 1.0)
    return float(np.prod(x) ** exponent)


def stability_value(state: ExplorationState) -> float:
    """Eq. (2): ``sqrt(det(G G^T))`` of the next passive grasp, about its contact centroid."""
    p = state.p_world_contact[state.next_passive]
    if not np.all(np.isfinite(p)):
        return 0.0
    G = _grasp_matrix_unchecked(p, p.mean(axis=0))
    return stability(G, check=False)


def sigma_min_value(state: ExplorationState) -> float:
    """Smallest singular value of the next passive grasp's G (the worst-case measure)."""
    p = state.p_world_contact[state.next_passive]
    if not np.all(np.isfinite(p)):
        return 0.0
    return sigma_min(_grasp_matrix_unchecked(p, p.mean(axis=0)), check=False)


class Objective:
    """An objective φ ≥ 0 to maximise; ``mode`` names which criterion is being followed."""

    name = "objective"

    def value(self, state: ExplorationState) -> tuple[float, str]:
        raise NotImplementedError


class ManipulabilityObjective(Objective):
    """The exploring finger's manipulability at its contact (eq. 3 of the paper)."""

    name = "manipulability"

    def value(self, state):
        return manipulability_value(state), "manipulability"


class StabilityObjective(Objective):
    """The stability (eq. 2) of the next passive grasp, the fingers that hold next."""

    name = "stability"

    def value(self, state):
        return stability_value(state), "stability"


class HierarchicalObjective(Objective):
    """The paper's switch: manipulability while the next grasp's stability ≥ ``threshold``,
    otherwise the stability gradient first.

    threshold: stability level [same unit as eq. (2)]; ``relative=True`` reads it as a fraction
        of the stability at the exploration's start (the paper gives no value).
    limit_exponent: weight of the joint-range penalty on the manipulability
        (:func:`joint_limit_factor`; 0, the default, is the paper's objective).
    primary: an objective to follow instead of the manipulability while the grasp is stable
        (e.g. :class:`HomeObjective`).
    """

    name = "hierarchical"

    def __init__(
        self,
        threshold: float,
        relative: bool = False,
        limit_exponent: float = 0.0,
        primary: Objective | None = None,
    ):
        self.threshold = float(threshold)
        self.relative = relative
        self.limit_exponent = float(limit_exponent)
        self.primary = primary
        self._ref: float | None = None

    def reset(self):
        self._ref = None

    def value(self, state):
        s = stability_value(state)
        if self._ref is None:
            self._ref = s
        level = self.threshold * self._ref if self.relative else self.threshold
        if s >= level:
            if self.primary is not None:
                return self.primary.value(state)
            m = manipulability_value(state) * joint_limit_factor(state, self.limit_exponent)
            return m, "manipulability"
        return s, "stability"


class HomeObjective(Objective):
    """Closeness of the active finger's contact to a home point fixed in the hand (beyond the
    paper): ``exp(-|c - c_home|² / (2 s²))``.

    The paper's earlier work regrasped rotating objects at precomputed contact points; a home
    point per finger (where it touched in the initial grasp, in the world frame of the fixed
    hand) is that idea without an object model: the explored surface point nearest to it gives
    the finger back its initial posture, so the finger gait does not walk the joints into their
    limits. The gradient is still estimated online from the measured values, like any objective.

    home_world: home point per finger (nf, 3) [m]. spread: s [m].
    """

    name = "home"

    def __init__(self, home_world: np.ndarray, spread: float = 0.01):
        self.home = np.asarray(home_world, dtype=float)
        self.spread = check.number("HomeObjective", "spread", spread, strict=True)

    def value(self, state):
        d = state.p_world_contact[state.active] - self.home[state.active]
        return float(np.exp(-(d @ d) / (2 * self.spread**2))), "home"


class AnticipatingObjective(Objective):
    """The hierarchical switch with a primary objective that looks ahead (beyond the paper).

    A finger that regrasps at contact point c holds through the next steps of the gait while c
    travels rigidly with the object along the rotation the gait will command. The primary
    objective is the joint-range-aware manipulability of the finger *over that predicted hold*:
    the worst over the predicted contact points ``R(θ_k) (c - o) + o`` (o the tracked object
    origin, θ_k in ``angles``) of eq. (3) times the smooth joint-range penalty
    :func:`handctl.planning.prediction.range_factor`
    (:class:`handctl.planning.prediction.HoldPredictor` predicts
    the finger's joints there by IK). A
    point that is good now but walks a joint into its limit during the hold scores low, so the
    finger comes back to the same region of its workspace every cycle.

    The switch is the paper's: below ``threshold`` of the next passive grasp's stability (eq. 2)
    the stability is followed first. Beyond the paper, ``friction_need`` (a callable of the
    state: the friction the next holding group needs to carry the object's weight, e.g. the
    gait's :class:`handctl.planning.prediction.FrictionNeed` of that group) comes before both: while
    it
    exceeds ``mu`` the finger climbs ``1 / (0.1 + need)`` (mode ``"hold"``), to a grasp that
    group can hold, and goes on until the need is below ``hysteresis * mu``.

    threshold: stability level [unit of eq. (2)]. axis_world: rotation axis (3,). angles: the
    predicted rotations [rad] (K,). predictor: a HoldPredictor. knee, width: of the penalty
    (relative joint margins [-]). mu: the friction coefficient assumed [-]. hysteresis: [-].
    """

    name = "anticipating"

    def __init__(
        self,
        threshold: float,
        axis_world: np.ndarray,
        angles,
        predictor,
        knee: float = 0.05,
        width: float = 0.02,
        friction_need=None,
        mu: float = 0.5,
        hysteresis: float = 0.7,
    ):
        self.threshold = float(threshold)
        self.axis = np.asarray(axis_world, dtype=float)
        self.angles = tuple(float(a) for a in angles)
        if not self.angles:
            raise ParameterError("AnticipatingObjective needs at least one predicted angle")
        self.predictor = predictor
        self.knee = check.number("AnticipatingObjective", "knee", knee)
        self.width = check.number("AnticipatingObjective", "width", width, strict=True)
        self.friction_need = friction_need
        self.mu = check.number("AnticipatingObjective", "mu", mu, strict=True)
        self.hysteresis = check.number("AnticipatingObjective", "hysteresis", hysteresis)
        self._holding = False
        self.last_prediction = None

    def value(self, state):
        if self.friction_need is not None:
            need = self.friction_need(state)
            # hysteresis: once climbing, go on until the group holds with some friction to spare
            limit = self.mu * (self.hysteresis if self._holding else 1.0)
            self._holding = need > limit
            if self._holding:
                return 1.0 / (0.1 + need), "hold"
        s = stability_value(state)
        if s < self.threshold:
            return s, "stability"
        if state.T_world_object is None:
            return manipulability_value(state), "manipulability"
        from handctl.planning.prediction import travelled_contacts

        i = state.active
        finger = state.cfg.hand.finger_names[i]
        p = state.p_world_contact[i]
        targets = travelled_contacts(p, state.T_world_object, self.axis, self.angles)
        pred = self.predictor.predict(finger, state.cfg.q, p, targets, self.knee, self.width)
        self.last_prediction = pred
        return float(np.min(pred.manipulability)), "anticipating"


class SuperpositionObjective(Objective):
    """½ manipulability/m₀ + ½ stability/s₀ (the linear superposition the paper argues against)."""

    name = "superposition"

    def __init__(self, weights=(0.5, 0.5)):
        self.weights = tuple(float(w) for w in weights)
        self._ref: tuple[float, float] | None = None

    def reset(self):
        self._ref = None

    def value(self, state):
        m, s = manipulability_value(state), stability_value(state)
        if self._ref is None:
            self._ref = (max(m, 1e-12), max(s, 1e-12))
        return self.weights[0] * m / self._ref[0] + self.weights[1] * s / self._ref[
            1
        ], "superposition"


OBJECTIVES = {
    "manipulability": ManipulabilityObjective,
    "stability": StabilityObjective,
    "hierarchical": HierarchicalObjective,
    "superposition": SuperpositionObjective,
}


# -- gradient estimators ----------------------------------------------------------------------


class Algorithm1:
    """Algorithm 1 exactly as written: a slope per tangent axis every n cycles, clipped, averaged.

    All state in the world frame; lengths in ``length_scale`` units, φ normalised by φ₀.
    """

    name = "algorithm1"

    def __init__(self, params: ExplorationParams, rng: np.random.Generator):
        self.params = params
        self.grad = rng.normal(0.0, params.sigma_init, size=3)  # line 2
        self.i = 0
        self.phi_prev: float | None = None
        self.c_prev: np.ndarray | None = None

    def restart_slope(self, c_world: np.ndarray, phi: float) -> None:
        """Forget the last sample (after the objective switched criterion)."""
        self.phi_prev, self.c_prev = phi, c_world.copy()

    def update(self, c_world: np.ndarray, phi: float, R_world_contact: np.ndarray) -> None:
        """One cycle of lines 4-10 at contact ``c_world`` (3,) [m] with value ``phi``."""
        p = self.params
        self.i += 1
        if self.phi_prev is None:
            self.restart_slope(c_world, phi)
            return
        if self.i % p.update_every:
            return
        # line 5: Δc_c = P T_r^c (c' - c), in length_scale units
        dc = P_TANGENT @ (R_world_contact.T @ (self.c_prev - c_world)) / p.length_scale
        grad_c = self.slope(dc, self.phi_prev - phi)  # line 6
        norm = np.linalg.norm(grad_c)  # line 7
        if norm > p.grad_max:
            grad_c *= p.grad_max / norm
        lam = p.smoothing  # line 8
        self.grad = lam * self.grad + (1.0 - lam) * (R_world_contact @ grad_c)
        self.restart_slope(c_world, phi)  # line 9

    def slope(self, dc: np.ndarray, dphi: float) -> np.ndarray:
        """Line 6 as printed: ``[(φ' - φ) / Δc_x, (φ' - φ) / Δc_y, 0]`` (contact frame)."""
        grad_c = np.zeros(3)
        small = self.params.min_step / self.params.length_scale
        for axis in (0, 1):
            if abs(dc[axis]) > small:
                grad_c[axis] = dphi / dc[axis]
        return grad_c

    def tangent_gradient(self, R_world_contact: np.ndarray) -> np.ndarray:
        """``T P T^-1 ∇̃φ`` (3,), world frame [1/length_scale]."""
        return R_world_contact @ (P_TANGENT @ (R_world_contact.T @ self.grad))


def transverse_dither(
    g: np.ndarray, n_world: np.ndarray, amplitude: float, period: int, i: int
) -> np.ndarray:
    """``g`` (3,) plus ``amplitude sin(2 pi i / period) (n x g)``: a sideways excitation in the
    tangent plane (normal ``n_world``), in proportion to the speed, so that a path driven by
    ``g`` also moves across it and both tangent directions are observed."""
    if amplitude <= 0:
        return g
    side = np.cross(n_world, g)  # |side| = |g| for g in the tangent plane
    return g + amplitude * np.sin(2 * np.pi * i / period) * side


class Algorithm1Corrected(Algorithm1):
    """Algorithm 1 with line 6 made consistent, the smallest change (beyond the paper).

    Line 6 as printed divides the one change of φ by each displacement component. The slope a
    displacement Δc measures is that of φ along Δc, so line 6 here returns the gradient's part
    along Δc: ``(φ' - φ) Δc / |Δc|²`` (the minimum-norm gradient that explains the one
    measured change; for φ linear it is ``(∇φ·u) u``, u = Δc/|Δc|). Averaged by line 8 over
    displacements u it gives ``E[u uᵀ] ∇φ``, parallel to ∇φ as soon as the displacements span
    the tangent plane; a path that follows the estimate alone does not (it is straight), so the
    commanded motion (line 11) gets a small transverse dither, ``dither`` times the speed
    across it with a period of ``dither_period`` cycles. Everything else is line by line the
    printed algorithm (n, clipping, λ, ε).

    dither: amplitude of the transverse dither as a fraction of the speed [-].
    dither_period: its period [cycles].
    """

    name = "algorithm1-corrected"

    def __init__(
        self,
        params: ExplorationParams,
        rng: np.random.Generator,
        dither: float = 0.5,
        dither_period: int = 40,
    ):
        super().__init__(params, rng)
        self.dither = float(dither)
        self.dither_period = int(dither_period)

    def slope(self, dc: np.ndarray, dphi: float) -> np.ndarray:
        """Corrected line 6: ``(φ' - φ) Δc / |Δc|²`` (contact frame; 0 for a null Δc)."""
        d2 = float(dc @ dc)
        small = self.params.min_step / self.params.length_scale
        if d2 <= small * small:
            return np.zeros(3)
        return dphi * dc / d2

    def tangent_gradient(self, R_world_contact: np.ndarray) -> np.ndarray:
        g = super().tangent_gradient(R_world_contact)
        return transverse_dither(g, R_world_contact[:, 2], self.dither, self.dither_period, self.i)


class WindowedLeastSquares:
    """Faster estimator: a least-squares plane fit of φ over the recent path, every cycle.

    Fits ``φ ≈ a + ∇φ·(c - c_now)`` to the last ``window`` samples (contact positions in
    ``length_scale`` units, world frame), with a ridge term that keeps the gradient near its
    previous value in directions the path did not explore (the surface normal, and the
    transverse direction of a straight path). Compared with Algorithm 1 (one slope per
    tangent axis every n cycles, a λ = 0.9 sliding average) every sample informs both tangent
    components at once and old samples leave the window instead of decaying geometrically.
    A small dither across the direction of travel keeps both tangent directions observable.

    window: samples in the fit [cycles].
    ridge: weight of the previous gradient in the fit [-] (relative to one sample at 1 unit).
    dither: amplitude of the transverse dither as a fraction of the speed [-].
    dither_period: period of the dither [cycles].
    shrink: z of the motion's shrinkage (0: off). The gradient's standard error along its own
        direction, σ, comes from the fit's residuals; the motion (and the ε test) use the
        gradient times ``max(0, 1 - z² σ² / |∇φ|²)``: a gradient the window cannot tell from
        zero moves the finger little, so at a maximum the finger stops instead of following
        the noise (beyond the paper).
    """

    name = "lsq"

    def __init__(
        self,
        params: ExplorationParams,
        rng: np.random.Generator,
        window: int = 60,
        ridge: float = 0.05,
        dither: float = 0.5,
        dither_period: int = 40,
        shrink: float = 0.0,
    ):
        self.params = params
        self.grad = rng.normal(0.0, params.sigma_init, size=3)  # the same random start
        self.shrink = check.number("WindowedLeastSquares", "shrink", shrink)
        self.k = 1.0  # the shrinkage factor of the motion
        self.window = int(window)
        self.ridge = float(ridge)
        self.dither = dither
        self.dither_period = dither_period
        self.i = 0
        self._c = np.zeros((self.window, 3))
        self._phi = np.zeros(self.window)
        self._n = 0
        self.value: float | None = None

    def restart_slope(self, c_world: np.ndarray, phi: float) -> None:
        self._n = 0
        self.value = None

    def update(self, c_world: np.ndarray, phi: float, R_world_contact: np.ndarray) -> None:
        self.i += 1
        k = self._n % self.window
        self._c[k] = c_world
        self._phi[k] = phi
        self._n += 1
        m = min(self._n, self.window)
        if m < 10:
            return
        X = np.ones((m, 4))
        X[:, 1:] = (self._c[:m] - c_world) / self.params.length_scale
        # ridge towards the previous gradient, not towards zero: unexplored directions keep it
        A = X.T @ X
        b = X.T @ self._phi[:m]
        A[1:, 1:] += self.ridge * np.eye(3)
        b[1:] += self.ridge * self.grad
        theta = np.linalg.solve(A, b)
        self.value = float(theta[0])  # the fit's φ at c_world (smoothed over the window)
        g = theta[1:]
        norm = np.linalg.norm(g)
        if self.shrink > 0 and norm > 0 and m > 4:
            r = self._phi[:m] - X @ theta
            s2 = float(r @ r) / (m - 4)
            u = np.concatenate(([0.0], g / norm))
            var = s2 * float(u @ np.linalg.solve(A, u))
            self.k = max(0.0, 1.0 - self.shrink**2 * var / norm**2)
        if norm > self.params.grad_max:
            g = g * (self.params.grad_max / norm)
        self.grad = g

    def tangent_gradient(self, R_world_contact: np.ndarray) -> np.ndarray:
        g = R_world_contact @ (P_TANGENT @ (R_world_contact.T @ (self.k * self.grad)))
        return transverse_dither(g, R_world_contact[:, 2], self.dither, self.dither_period, self.i)


ESTIMATORS = {
    "algorithm1": Algorithm1,
    "algorithm1-corrected": Algorithm1Corrected,
    "lsq": WindowedLeastSquares,
}


class SurfaceExplorer:
    """Drives the active finger: estimate ∇φ, command ``ċ = η T P T⁻¹ ∇̃φ`` (line 11).

    objective: what to maximise.
    estimator: ``"algorithm1"`` (the reference, as printed), ``"algorithm1-corrected"`` (line 6
        made consistent) or ``"lsq"`` (the windowed least squares).
    estimator_options: keyword arguments of the estimator's class (e.g. ``window`` of ``lsq``).
    """

    def __init__(
        self,
        objective: Objective,
        params: ExplorationParams | None = None,
        estimator: str = "algorithm1",
        rng: np.random.Generator | None = None,
        estimator_options: dict | None = None,
    ):
        if estimator not in ESTIMATORS:
            raise ParameterError(f"unknown estimator {estimator!r}; valid: {', '.join(ESTIMATORS)}")
        self.params = params or ExplorationParams()
        self.objective = objective
        if hasattr(objective, "reset"):
            objective.reset()
        self.rng = rng or np.random.default_rng(0)
        self.estimator = ESTIMATORS[estimator](self.params, self.rng, **(estimator_options or {}))
        self.cycles = 0
        self.phi0: float | None = None
        self.mode: str | None = None
        self.R: np.ndarray | None = None
        self.done = False
        self.reason = ""
        self.history: list[tuple[float, str]] = []
        self.best: tuple[float, np.ndarray] | None = None  # (smoothed φ, where) on the path
        self.returning = 0  # cycles spent returning to the best point (return_to_best)
        self._path: list[tuple[float, np.ndarray]] = []  # (smoothed φ, where) (best_points)
        self._past: list[tuple] = []  # (q, T_world_tip, slope point) of the last cycles
        self._cfg_past = None  # the configuration at the delayed joints (value_delay)

    def step(self, state: ExplorationState) -> np.ndarray:
        """One cycle: returns the commanded tangential contact velocity (3,) [m/s], world frame."""
        p = self.params
        i = state.active
        if self.done or not state.valid[i]:
            return np.zeros(3)
        c = state.p_world_contact[i]
        if p.slope_point == "pad":
            c = state.cfg.tip_positions()[i]
        self.R = contact_rotation(
            state.n_world_contact[i], None if self.R is None else self.R[:, 0]
        )
        if self.returning:
            return self._return(state, c)
        value_state = state
        if p.value_delay > 0:
            value_state, c = self._delayed(state, c)
        raw, mode = self.objective.value(value_state)
        if self.phi0 is None or mode != self.mode:
            self.phi0 = max(raw, 1e-12)
            if self.mode is not None:
                self.estimator.restart_slope(c, 1.0)
                self.best, self._path = None, []
            self.mode = mode
        phi = raw / self.phi0
        self.history.append((raw, mode))
        self.cycles += 1
        self.estimator.update(c, phi, self.R)
        smoothed = getattr(self.estimator, "value", None)
        if smoothed is not None and (self.best is None or smoothed > self.best[0]):
            self.best = (smoothed, c.copy())
        if smoothed is not None and p.best_points > 1:
            self._path.append((smoothed, c.copy()))
        g_t = self.estimator.tangent_gradient(self.R)
        g_eps = P_TANGENT @ (self.R.T @ self.estimator.grad) * getattr(self.estimator, "k", 1.0)
        if p.limit_aware:
            g_t = feasible_tangent_velocity(state, g_t, p.limit_margin)
            g_eps = feasible_tangent_velocity(state, self.R @ g_eps, p.limit_margin)
        if self.cycles >= p.max_cycles:
            self.done, self.reason = True, "max_cycles"
        elif self.cycles >= p.min_cycles and np.linalg.norm(g_eps) <= p.epsilon:
            self.done, self.reason = True, "converged"
        if self.done:
            if p.return_to_best and self.best is not None:
                if p.best_points > 1:
                    self.best = self._best_of_path(p.best_points)
                self.done, self.returning = False, 1
                return self._return(state, c)
            return np.zeros(3)
        v = p.gain * g_t
        if p.max_speed > 0:
            speed = float(np.linalg.norm(v))
            if speed > p.max_speed:
                v = v * (p.max_speed / speed)
        return v

    def _delayed(
        self, state: ExplorationState, c: np.ndarray
    ) -> tuple[ExplorationState, np.ndarray]:
        """The state φ is evaluated on and the slope point, ``value_delay`` cycles back (see
        :class:`ExplorationParams`; fewer while the exploration is younger than that)."""
        p = self.params
        i = state.active
        T = state.cfg.tip_pose(state.cfg.hand.finger_names[i])
        self._past.append((state.cfg.q.copy(), T.copy(), c.copy()))
        if len(self._past) > p.value_delay + 1:
            del self._past[0]
        if len(self._past) == 1:
            return state, c
        q0, T0, c0 = self._past[0]
        on_pad = T[:3, :3].T @ (state.p_world_contact[i] - T[:3, 3])  # tip frame, now
        if self._cfg_past is None:
            self._cfg_past = state.cfg.hand.configuration(q0)
        else:
            self._cfg_past.update(q0)
        contacts = state.p_world_contact.copy()
        contacts[i] = T0[:3, 3] + T0[:3, :3] @ on_pad
        delayed = dataclasses.replace(state, cfg=self._cfg_past, p_world_contact=contacts)
        return delayed, (contacts[i].copy() if p.slope_point == "contact" else c0)

    def _best_of_path(self, k: int) -> tuple[float, np.ndarray]:
        """(the k-th highest smoothed φ, the mean position of the k points of the path where
        it was highest), the point ``return_to_best`` returns to with ``best_points`` k."""
        values = np.array([v for v, _ in self._path])
        top = np.argsort(values, kind="stable")[-k:]
        return float(values[top[0]]), np.mean([self._path[j][1] for j in top], axis=0)

    def _return(self, state: ExplorationState, c: np.ndarray) -> np.ndarray:
        """One cycle of the slide back to the best point (``return_to_best``)."""
        p = self.params
        self.returning += 1
        d = self.R @ (P_TANGENT @ (self.R.T @ (self.best[1] - c)))
        if np.linalg.norm(d) <= p.return_tolerance or self.returning > p.return_cycles:
            self.done = True
            return np.zeros(3)
        v = p.return_gain * d
        if p.limit_aware:
            v = feasible_tangent_velocity(state, v, p.limit_margin)
        return v
