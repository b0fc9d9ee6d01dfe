"""What the finger gait predicts from the controller's estimates, before it commits to a state.

No object model is needed: a contact that holds travels rigidly with the object, and the gait
knows the rotation it is about to command. From the tracked pose, the estimated contacts and
the measured joints this module predicts

- where a holding finger's contact will be after the coming rotation steps
  (:func:`travelled_contacts`), and the finger's joints there (:class:`HoldPredictor`: damped
  least-squares IK of the contact's material point on the distal link);
- how much joint range each finger keeps (:func:`joint_margin`: the smallest distance of its
  joints to a limit, as a fraction of the range, 0 at a limit and 0.5 in the middle);
- how much friction a group of contacts needs to carry the object's weight
  (:class:`FrictionNeed`: linear programs over linearised friction cones about the estimated
  normals, for an *assumed* load along gravity; the true friction and mass stay unknown to the
  controller, which compares the need with an assumed coefficient).

Everything here reads estimates only; the simulator's truth never enters.
"""

from __future__ import annotations

from dataclasses import dataclass

import daqp
import numpy as np
import pinocchio as pin

from handctl import validation as check
from handctl.controller.kernels.chain import hold_path
from handctl.errors import HandModelError
from handctl.model.hand import HandConfiguration, HandModel


def travelled_contacts(
    p_world: np.ndarray, T_world_object: np.ndarray, axis_world: np.ndarray, angles
) -> np.ndarray:
    """Contact points (K, 3) [m] after the object turns by each of ``angles`` [rad] about
    ``axis_world`` through the tracked object origin (the gait's target motion), the contacts
    travelling rigidly with it."""
    c = np.asarray(T_world_object, float)[:3, 3]
    p = np.asarray(p_world, float) - c
    axis = np.asarray(axis_world, float)
    return np.array([c + pin.exp3(axis * float(a)) @ p for a in angles])


def joint_margin(hand: HandModel, finger: str, q: np.ndarray) -> float:
    """Smallest distance of ``finger``'s joints to a limit, as a fraction of the range [-]
    (0 at a limit, 0.5 in the middle of every range; negative beyond a limit)."""
    idx = hand.finger_joint_indices(finger)
    lo, hi = hand.lower[idx], hand.upper[idx]
    rel = (np.asarray(q, float)[idx] - lo) / (hi - lo)
    return float(np.min(np.minimum(rel, 1.0 - rel)))


def range_factor(rel_margins: np.ndarray, knee: float = 0.05, width: float = 0.02) -> float:
    """A smooth joint-range penalty in (0, 1): ``Π_j 1 / (1 + exp(-(r_j - knee) / width))`` of
    the joints' relative margins r_j (fraction of the range to the nearer limit, negative
    beyond it). Unlike Tsai's product it keeps a slope at and beyond a limit, so a finger whose
    predicted hold runs past a limit still sees which way is better."""
    z = (np.asarray(rel_margins, float) - knee) / width
    return float(np.prod(1.0 / (1.0 + np.exp(-np.clip(z, -50.0, 50.0)))))


@dataclass(frozen=True)
class HoldPrediction:
    """A finger's predicted hold: per predicted contact point (K of them) the joints (K, nq)
    [rad], each of the finger's joints' relative margin (K, n_i) [-] (negative beyond a limit),
    the manipulability (K,) and the IK residual (K,) [m]."""

    q: np.ndarray
    joint_margins: np.ndarray
    manipulability: np.ndarray
    residual: np.ndarray

    @property
    def margin(self) -> np.ndarray:
        """The smallest joint margin (K,) [-] per predicted point."""
        return self.joint_margins.min(axis=1)

    @property
    def worst_margin(self) -> float:
        return float(np.min(self.margin))


class HoldPredictor:
    """Predicts a finger's joints while its contact travels to given points.

    The contact's material point is fixed on the distal link at the measured q. The points are
    taken as a path, in the order given (the contact travelling with the object): each is
    reached by ``iterations`` damped least-squares steps over the finger's own joints that
    start from the joints predicted at the point before (the first from the measured q), each
    step linearised at the joints it changes. This is what the controller's IK does while the
    finger holds: the joints at a point are reached from where the finger was, which matters
    for a finger with more joints than the contact has coordinates. A point out of reach shows
    as a residual. The joints are not clamped: a hold that would run a joint past its limit
    shows as a negative margin (the servo would stop there, the contact would be lost or
    dragged), which tells how far past.

    hand: the hand model. iterations: IK steps per point (each one kinematics update) [-].
    damping: of the least squares [m].
    """

    def __init__(self, hand: HandModel, iterations: int = 2, damping: float = 0.005):
        self.hand = hand
        self.iterations = check.integer("HoldPredictor", "iterations", iterations, minimum=1)
        self.damping = check.number("HoldPredictor", "damping", damping, strict=True)
        self.cfg = HandConfiguration(hand)
        self._chains: dict[str, _FingerChain] = {}

    def predict(
        self,
        finger: str,
        q: np.ndarray,
        p_world_contact: np.ndarray,
        p_world_targets: np.ndarray,
        knee: float | None = None,
        width: float = 0.02,
    ) -> HoldPrediction:
        """Predicted hold of ``finger`` from joints ``q`` (nq,) and its contact (3,) [m] at each
        of ``p_world_targets`` (K, 3) [m], a path in that order; the manipulability is eq.
        (3), times the smooth joint-range penalty :func:`range_factor` with ``knee`` and
        ``width`` unless ``knee`` is None.

        The steps run in a compiled kernel over the finger's chain
        (:func:`handctl.controller.kernels.chain.hold_path`; its placements and axes read from the
        Pinocchio model, :class:`_FingerChain`): Pinocchio computes the chain's root and the
        contact's material point at the measured q."""
        hand, cfg = self.hand, self.cfg
        chain = self._chains.get(finger)
        if chain is None:
            chain = self._chains[finger] = _FingerChain(hand, finger)
        idx = chain.idx
        qk = np.array(q, dtype=float)
        cfg.update(qk)  # the root's pose and the contact's material point, from Pinocchio
        T_tip = cfg.tip_pose(finger)
        R_tip, t_tip = T_tip[:3, :3], T_tip[:3, 3]
        root = cfg.data.oMi[chain.root_joint]
        root_R, root_t = np.ascontiguousarray(root.rotation), root.translation.copy()
        p_tip = R_tip.T @ (np.asarray(p_world_contact, float) - t_tip)
        targets = np.ascontiguousarray(np.atleast_2d(np.asarray(p_world_targets, float)))
        K = targets.shape[0]
        if hand.coupled:  # the actuated coordinates nearest q; the joints on the coupling
            q_a = hand.actuated_q(qk)
            qa_start = q_a[chain.idx_a]
            base = hand.full_q(q_a)  # what the other fingers read once the steps project q
        else:
            qa_start = qk[idx]
            base = qk
        q_f, resid, manips = np.empty((K, len(idx))), np.empty(K), np.empty(K)
        hold_path(
            root_R,
            root_t,
            chain.R_plc,
            chain.t_plc,
            chain.axes,
            chain.tip_R,
            chain.tip_t,
            p_tip,
            chain.C,
            chain.q0,
            qk[idx],
            qa_start,
            targets,
            self.iterations,
            self.damping**2,
            q_f,
            resid,
            manips,
        )
        qs = np.repeat(base[None], K, axis=0)
        qs[:, idx] = q_f
        rel = (q_f - chain.lower) / (chain.upper - chain.lower)
        margins = np.minimum(rel, 1.0 - rel)
        if knee is not None:  # range_factor of each row
            z = np.clip((margins - knee) / width, -50.0, 50.0)
            manips = manips * np.prod(1.0 / (1.0 + np.exp(-z)), axis=1)
        return HoldPrediction(qs, margins, manips, resid)


class _FingerChain:
    """A finger's serial chain as the hold kernel reads it, from the Pinocchio model: the
    joint the chain hangs from (``root_joint``, whose pose Pinocchio gives at the measured q),
    each joint's placement in its parent's frame at zero angle (``R_plc`` (n, 3, 3), ``t_plc``
    (n, 3)) and its unit axis in its own frame (n, 3), the tip frame in the last joint's frame
    (``tip_R``, ``tip_t``), the finger's joints'
    coupling ``q_f = C q_a,f + q0_f`` (the identity and zero without couplings) and limits.

    The chain must be the finger's own joints, root first, all revolute, the tip frame on the
    last: true of every hand handctl builds; another raises a HandModelError naming it."""

    def __init__(self, hand: HandModel, finger: str):
        model = hand.model
        self.idx = hand.finger_joint_indices(finger)
        fid = hand._frame_id(hand.finger(finger).tip_frame)
        frame = model.frames[fid]
        chain, j = [], frame.parentJoint
        while j > 0 and len(chain) < len(self.idx):
            chain.append(j)
            j = model.parents[j]
        chain.reverse()
        if [model.joints[c].idx_q for c in chain] != list(self.idx) or any(
            model.joints[c].nq != 1 or not _revolute(model.joints[c].shortname()) for c in chain
        ):
            raise HandModelError(
                f"finger {finger!r} of the {hand.name} hand is not a chain of its own revolute "
                f"joints ending at its tip frame (joints {hand.finger_joint_names(finger)})"
            )
        self.root_joint = int(j)
        data = model.createData()
        q = hand.neutral()
        pin.computeJointJacobians(model, data, q)
        self.R_plc = np.array([model.jointPlacements[c].rotation for c in chain])
        self.t_plc = np.array([model.jointPlacements[c].translation for c in chain])
        self.axes = np.array(
            [data.oMi[c].rotation.T @ data.J[3:, model.joints[c].idx_v] for c in chain]
        )
        self.tip_R = np.ascontiguousarray(frame.placement.rotation)
        self.tip_t = frame.placement.translation.copy()
        if hand.coupled:
            self.idx_a = hand.finger_actuated_indices(finger)
            self.C = np.ascontiguousarray(hand.C[np.ix_(self.idx, self.idx_a)])
            self.q0 = hand.q0[self.idx].copy()
        else:
            self.idx_a = self.idx
            self.C = np.eye(len(self.idx))
            self.q0 = np.zeros(len(self.idx))
        self.lower, self.upper = hand.lower[self.idx], hand.upper[self.idx]


def _revolute(kind: str) -> bool:
    return kind in ("JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned")


class FrictionNeed:
    """The least friction coefficient [-] with which a group of contacts can carry a load.

    Bisection over the coefficient of feasibility problems: is there a set of contact forces
    inside the linearised cones (``n_faces``-sided pyramids) about the estimated normals, with
    normal components in ``[f_min, f_max]``, that balances the load and its moment about the
    tracked object origin? A graded measure (lower is better) that tells an exploring finger
    which way is better while the group cannot hold yet, where a yes/no check is flat. Returns
    ``mu_max`` when even that cannot hold, or for fewer than two contacts.

    Each feasibility problem is a small dense QP (the least-norm forces under those
    constraints) solved by DAQP's active-set method, whose infeasibility verdict is exact up to
    its tolerance: ~25 us a problem here, against ~1.2 ms for the same linear program through
    ``scipy.optimize.linprog`` (HiGHS), whose per-call setup dominated the finger gait's cost
    (issue 22). The verdicts are the LP's: ``tests/test_prediction.py`` checks them against
    ``linprog`` on random groups.

    mu_max: the search's upper end [-]. iterations: bisection steps (resolution mu_max / 2^k).
    f_min, f_max: normal force bounds [N]. n_faces: sides of the linearised cones.
    """

    def __init__(
        self,
        mu_max: float = 2.0,
        iterations: int = 7,
        f_min: float = 0.05,
        f_max: float = 3.0,
        n_faces: int = 6,
    ):
        owner = "FrictionNeed"
        self.mu_max = check.number(owner, "mu_max", mu_max, strict=True)
        self.iterations = check.integer(owner, "iterations", iterations, minimum=1)
        self.f_min = check.number(owner, "f_min", f_min)
        self.f_max = check.number(owner, "f_max", f_max, strict=True)
        self.n_faces = check.integer(owner, "n_faces", n_faces, minimum=3)
        a = 2 * np.pi * np.arange(self.n_faces) / self.n_faces
        self._faces = np.column_stack([np.cos(a), np.sin(a)])
        self._workspaces: dict[int, _NeedWorkspace] = {}

    def __call__(
        self, p_world_contact, n_world_contact, p_world_object, load_world, moment_world=None
    ) -> float:
        """``p_world_contact`` (m, 3) [m], outward normals (object to finger) (m, 3), the load
        (3,) [N] at ``p_world_object`` (3,) [m] and its moment about that point (3,) [N m]
        -> the friction needed [-]."""
        p = np.asarray(p_world_contact, float)
        n = np.asarray(n_world_contact, float)
        m = p.shape[0]
        if m < 2 or not (np.all(np.isfinite(p)) and np.all(np.isfinite(n))):
            return self.mu_max
        ws = self._workspaces.get(m)
        if ws is None:
            ws = self._workspaces[m] = _NeedWorkspace(m, self)
        moment = np.zeros(3) if moment_world is None else np.asarray(moment_world, float)
        load = np.asarray(load_world, float)
        ws.set_group(p, n, np.asarray(p_world_object, float), load, moment)
        if not ws.feasible(self.mu_max):
            return self.mu_max
        lo, hi = 0.0, self.mu_max
        for _ in range(self.iterations):
            mid = 0.5 * (lo + hi)
            if ws.feasible(mid):
                hi = mid
            else:
                lo = mid
        return hi


class _NeedWorkspace:
    """Dense DAQP data of :class:`FrictionNeed`'s feasibility problem for m contacts.

    Variables x = (a_i, b_i1, b_i2) per contact: f_i = a_i nu_i + b_i1 t_i1 + b_i2 t_i2 (nu
    inward). Simple bounds ``f_min <= a_i <= f_max``; rows: the balance of force and moment
    (6, equalities), then the cone faces ``(c, s) . b_i - mu a_i <= 0`` (m k), the only entries
    a new coefficient changes."""

    _FREE = 1e30  # DAQP's "no bound"

    def __init__(self, m: int, need: FrictionNeed):
        k, nv = need.n_faces, 3 * m
        self.H = np.eye(nv)
        self.f = np.zeros(nv)
        self.A = np.zeros((6 + m * k, nv))
        for i in range(m):
            self.A[6 + i * k : 6 + (i + 1) * k, 3 * i + 1 : 3 * i + 3] = need._faces
        self._mu_at = (6 + np.arange(m * k), 3 * np.repeat(np.arange(m), k))
        free = self._FREE
        self.bu = np.concatenate([np.tile([need.f_max, free, free], m), np.zeros(6 + m * k)])
        self.bl = np.concatenate(
            [np.tile([need.f_min, -free, -free], m), np.zeros(6), np.full(m * k, -free)]
        )
        self._sense = np.zeros(nv + 6 + m * k, dtype=np.int32)
        self._sense[nv : nv + 6] = 5  # equality
        self._b = slice(nv, nv + 6)
        self.nv = nv

    def set_group(self, p, n, origin, load, moment) -> None:
        nu = -n / np.linalg.norm(n, axis=1)[:, None]
        t1 = np.cross(nu, np.where(np.abs(nu[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]]))
        t1 /= np.linalg.norm(t1, axis=1)[:, None]
        t2 = np.cross(nu, t1)
        D = np.stack([nu, t1, t2], axis=1).reshape(self.nv, 3)  # row 3i + j: direction j of i
        r = np.repeat(p - origin, 3, axis=0)
        self.A[:3] = D.T
        self.A[3:6] = np.cross(r, D).T
        self.bu[self._b] = self.bl[self._b] = -np.concatenate([load, moment])

    def feasible(self, mu: float) -> bool:
        self.A[self._mu_at] = -mu
        # DAQP writes its working set into sense: a fresh copy keeps every solve cold, so a
        # verdict depends only on the problem (not on the solves before it)
        _, _, flag, _ = daqp.solve(self.H, self.f, self.A, self.bu, self.bl, self._sense.copy())
        return flag == 1
