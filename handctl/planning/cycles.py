"""The finger gait's periodic invariant: does the grasp come back to itself every cycle?

A gait can go on for ever only if, in the hand frame, the grasp at the start of each cycle
comes back to within a few millimetres of the grasp at the start of the cycle before, with the
same joint margins and holding groups that still hold. A *cycle* is one visit of every state
S_X of the gait's order (the states the guard skipped do not count; a repair turn does): it
starts when the gait enters S_none with every finger of the order visited since the cycle
before began, and the first starts when the gait does.

At each cycle start the gait measures, from its estimates only (never the simulator's truth):

- each grasp finger's estimated contact in the hand frame (the URDF root, ``T_world_base``)
  [m], and its drift since the last cycle start [m];
- each finger's smallest joint margin at the measured joints (fraction of the range to the
  nearer limit [-], :func:`handctl.planning.prediction.joint_margin`);
- each holding group's stability (eq. 2) and the friction it needs to carry the assumed load
  and the exploring finger's touch [-] (:meth:`handctl.planning.gait.FingerGait.group_hold`).

:class:`CycleLog` keeps the bookkeeping (which fingers have had their turn) and the records;
the gait fills in the measures.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from handctl.errors import ParameterError


def hand_frame_points(T_world_base, p_world: np.ndarray) -> np.ndarray:
    """Points (n, 3) [m] in the world -> the hand frame ``T_world_base`` (pin.SE3 or (4, 4))."""
    R, t = (
        (T_world_base.rotation, T_world_base.translation)
        if hasattr(T_world_base, "rotation")
        else (np.asarray(T_world_base)[:3, :3], np.asarray(T_world_base)[:3, 3])
    )
    return (np.atleast_2d(np.asarray(p_world, float)) - t) @ R


@dataclass(frozen=True)
class CycleStart:
    """The grasp at the start of a cycle, as the controller estimates it.

    index: the cycle's number (0: the gait's start). t: time [s]. angle: the commanded
    rotation so far [rad]. turns: states S_X visited so far. p_hand: per grasp finger its
    contact in the hand frame (3,) [m] (NaN where it has none). joint_margin: per finger [-].
    groups: per holding group (named by its fingers' letters) ``(stability (eq. 2), friction
    need [-])``.
    """

    index: int
    t: float
    angle: float
    turns: int
    p_hand: dict
    joint_margin: dict
    groups: dict


class CycleLog:
    """Which fingers have had their turn since the cycle began, and each cycle's start.

    order: the exploring fingers of the gait (each must be visited once for a cycle).
    """

    def __init__(self, order):
        self.fingers = tuple(dict.fromkeys(order))
        if not self.fingers:
            raise ParameterError("CycleLog needs at least one finger in the order")
        self.starts: list[CycleStart] = []
        self._visited: set[str] = set()

    def visited(self, finger: str) -> bool:
        """Note that ``finger``'s state was visited; True once every finger has been since the
        cycle began (the next cycle starts)."""
        if finger not in self.fingers:
            raise ParameterError(f"finger {finger!r} is not in the gait's order {self.fingers}")
        self._visited.add(finger)
        return self._visited >= set(self.fingers)

    def start(self, t, angle, turns, p_hand, joint_margin, groups) -> CycleStart:
        """Record a cycle start (see :class:`CycleStart` for the arguments)."""
        c = CycleStart(
            len(self.starts),
            float(t),
            float(angle),
            int(turns),
            {f: np.asarray(p, float) for f, p in p_hand.items()},
            {f: float(m) for f, m in joint_margin.items()},
            {g: (float(s), float(n)) for g, (s, n) in groups.items()},
        )
        self.starts.append(c)
        self._visited = set()
        return c

    def drift(self, k: int) -> dict[str, float]:
        """Each finger's hand-frame contact drift [m] from cycle start ``k - 1`` to ``k``
        (NaN where either lacks a contact)."""
        if not 1 <= k < len(self.starts):
            raise ParameterError(f"cycle {k} has no cycle before it (0 < k < {len(self.starts)})")
        a, b = self.starts[k - 1].p_hand, self.starts[k].p_hand
        return {f: float(np.linalg.norm(b[f] - a[f])) for f in b if f in a}

    def records(self) -> list[dict]:
        """One dict a cycle start, for ``summary.json``: the measures above, the drift since
        the start before (None for the first), the smallest margin over the fingers."""
        out = []
        for k, c in enumerate(self.starts):
            drift = self.drift(k) if k else None
            out.append(
                {
                    "cycle": c.index,
                    "t": c.t,
                    "angle_rad": c.angle,
                    "turns": c.turns,
                    "p_hand_m": {f: p.tolist() for f, p in c.p_hand.items()},
                    "drift_m": drift,
                    "drift_max_m": None if drift is None else _nanmax(drift.values()),
                    "joint_margin": c.joint_margin,
                    "joint_margin_min": min(c.joint_margin.values()),
                    "groups": {
                        g: {"stability": s, "friction_need": n} for g, (s, n) in c.groups.items()
                    },
                }
            )
        return out

    def summary(self) -> dict:
        """The invariant over the run: cycles completed, the median and largest drift per
        cycle after the first [m] (over fingers and cycles 2, 3, ...), the smallest joint
        margin at a cycle start [-], the most friction a group needed at one [-]."""
        drifts = [d for k in range(2, len(self.starts)) for d in self.drift(k).values()]
        first = list(self.drift(1).values()) if len(self.starts) > 1 else []
        needs = [n for c in self.starts for _, n in c.groups.values()]
        return {
            "cycles_completed": max(len(self.starts) - 1, 0),
            "drift_first_cycle_max_m": _nanmax(first),
            "drift_after_first_median_m": _nanmedian(drifts),
            "drift_after_first_max_m": _nanmax(drifts),
            "joint_margin_min": min(
                (m for c in self.starts for m in c.joint_margin.values()), default=None
            ),
            "friction_need_max": max(needs, default=None),
        }


def _nanmax(values) -> float | None:
    v = np.array(list(values), float)
    v = v[np.isfinite(v)]
    return float(v.max()) if len(v) else None


def _nanmedian(values) -> float | None:
    v = np.array(list(values), float)
    v = v[np.isfinite(v)]
    return float(np.median(v)) if len(v) else None
