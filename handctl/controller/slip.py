"""Slip seen from the sensors, and the grip raised where it is seen (issue 16, item 2).

The controller does not know the friction coefficient (the paper's premise). What it can see is
a holding contact that moves over the object: the measured contact point, expressed in the
tracked object's frame, stays put while a fingertip holds (it moves only as slowly as the
contacts roll), and travels when the object slides through the grip. :class:`SlipMonitor`
low-passes each passive contact's position in the object frame and measures how far it moved
over the last ``window``; a contact whose speed over that window exceeds ``speed`` slips.

The answer is grip: while any passive contact slips, the grip factor ``g`` (1 = the planner's
nominal grip) rises at ``grip_rate``; the planned magnitudes get ``(g - 1) f_nominal`` more of
the internal force of the passive directions (the force pattern whose net force is smallest:
none where the directions meet in one point, as the centroid planner's do, so the plan's
balance of the external force is kept), bounded so that no contact exceeds ``f_max``,
the fingers' force limit. The raised grip is kept (a hold that slipped once will slip again
when the grip is lowered), and reset with the controller.

Reads only what the controller reads: its contact estimates (positions on the pads), its roles
and the filtered object pose.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from handctl import validation as check
from handctl.errors import ParameterError
from handctl.resources import numba_cache_to_user_folder

_restore_numba_cache = numba_cache_to_user_folder()


@njit(cache=True, nogil=True, error_model="numpy")
def _track_contacts(T, P, held, age, s, history, k, a, dt, judge_after, span, speed, total):
    """The monitor's per-contact pass, in place: ``age`` (nf,) [s] each contact has been held,
    ``s`` (nf, 3) its low-passed position in the object frame ``T`` (NaN where not held),
    ``history[k] = s``; ``speed`` (nf,) [m/s] of the contacts held for ``judge_after`` over the
    last ``span`` [s] (from ``history``'s oldest row), 0 elsewhere; ``total`` (3,) the sum of
    their motions. Returns how many contacts were judged."""
    nf = P.shape[0]
    rows = history.shape[0]
    old = history[(k + 1) % rows]
    n = 0
    total[:] = 0.0
    for i in range(nf):
        speed[i] = 0.0
        if not held[i]:
            age[i] = 0.0
            for j in range(3):
                s[i, j] = np.nan
                history[k, i, j] = np.nan
            continue
        fresh = age[i] <= 0.0
        age[i] += dt
        m2 = 0.0
        motion = np.empty(3)
        for j in range(3):
            now = (P[i, 0] - T[0, 3]) * T[0, j] + (P[i, 1] - T[1, 3]) * T[1, j]
            now += (P[i, 2] - T[2, 3]) * T[2, j]
            s[i, j] = now if fresh else s[i, j] + a * (now - s[i, j])
            history[k, i, j] = s[i, j]
            motion[j] = (s[i, j] - old[i, j]) / span
            m2 += motion[j] * motion[j]
        if age[i] >= judge_after and np.isfinite(m2):
            speed[i] = np.sqrt(m2)
            for j in range(3):
                total[j] += motion[j]
            n += 1
    return n


@njit(cache=True, nogil=True, error_model="numpy")
def _noise_step(  # pragma: no cover - compiled
    T: np.ndarray,
    P: np.ndarray,
    held: np.ndarray,
    last: np.ndarray,
    streak: np.ndarray,
    a: float,
    clip: float,
    state: np.ndarray,
) -> None:
    """The measured noise of the monitor's input, in place (:meth:`SlipMonitor.update`).

    ``last`` (2, nf, 3): the object-frame positions of the last two cycles; ``streak`` (nf,):
    how many cycles each contact has been held in a row. The second difference
    ``x_k - 2 x_(k-1) + x_(k-2)`` of a contact held three cycles running has nothing of a
    steady motion (rolling, a slide at constant speed) and ``6 sigma^2`` per axis of white
    noise; its mean square per axis over those contacts, each sample clipped at ``clip``
    times the estimate (a slip's onset, a jump), is low-passed with gain ``a`` into
    ``state[0]`` (the mean square [m^2]; ``state[1]`` counts the samples). Returns nothing."""
    nf = P.shape[0]
    total = 0.0
    n = 0
    for i in range(nf):
        if not held[i]:
            streak[i] = 0
            continue
        x = np.empty(3)
        for j in range(3):
            x[j] = (P[i, 0] - T[0, 3]) * T[0, j] + (P[i, 1] - T[1, 3]) * T[1, j]
            x[j] += (P[i, 2] - T[2, 3]) * T[2, j]
        streak[i] += 1
        if streak[i] >= 3:
            d2 = 0.0
            for j in range(3):
                d = x[j] - 2.0 * last[1, i, j] + last[0, i, j]
                d2 += d * d
            total += d2 / 3.0
            n += 1
        for j in range(3):
            last[0, i, j] = last[1, i, j]
            last[1, i, j] = x[j]
    if n == 0:
        return
    sample = total / n
    if state[1] >= 20.0:
        sample = min(sample, clip * clip * state[0])
    gain = max(a, 1.0 / (state[1] + 1.0))  # the plain mean until the low-pass takes over
    state[0] += gain * (sample - state[0])
    state[1] += 1.0


@njit(cache=True, nogil=True, error_model="numpy")
def _monitor_step(
    T, P, held, age, s, history, k, a, dt, span, speed, total, slipping, load, scalars, state
):  # pragma: no cover - compiled
    """One cycle of :meth:`SlipMonitor.update` (the per-contact pass, then the judgement), in
    place. ``scalars``: (speed, common_speed or -1, judge_after, load_rate, load_max,
    grip_rate, grip_max); ``state``: (grip, common_speed, max_common_speed, max_speed,
    events), read and written."""
    n = _track_contacts(T, P, held, age, s, history, k, a, dt, scalars[2], span, speed, total)
    any_slip = False
    for i in range(speed.shape[0]):
        slipping[i] = speed[i] > scalars[0]
        any_slip = any_slip or slipping[i]
    common = 0.0
    if n >= 2:
        common = math.sqrt(total[0] * total[0] + total[1] * total[1] + total[2] * total[2]) / n
    state[1] = common
    if common > state[2]:
        state[2] = common
    if scalars[1] >= 0.0 and common > scalars[1]:
        # the object sliding through the grip moves every contact the same way over it
        # (rolling and the noise do not): their mean motion, on at least two contacts
        for i in range(speed.shape[0]):
            if age[i] >= scalars[2]:
                slipping[i] = True
                any_slip = True
        if scalars[3] > 0.0:
            # the contacts move over the object one way: the object slides the other
            slide = np.empty(3)
            for r in range(3):
                slide[r] = -(T[r, 0] * total[0] + T[r, 1] * total[1] + T[r, 2] * total[2])
            norm = math.sqrt(slide[0] * slide[0] + slide[1] * slide[1] + slide[2] * slide[2])
            for r in range(3):
                load[r] += scalars[3] * dt * slide[r] / norm
            size = math.sqrt(load[0] * load[0] + load[1] * load[1] + load[2] * load[2])
            if size > scalars[4]:
                for r in range(3):
                    load[r] *= scalars[4] / size
    if any_slip:
        state[4] += 1.0
        state[0] = min(state[0] + scalars[5] * dt, scalars[6])
    top = 0.0
    for i in range(speed.shape[0]):
        top = max(top, speed[i])
    if top > state[3]:
        state[3] = top


@dataclass(frozen=True)
class SlipParams:
    """Slip detection and the grip's answer.

    enabled: watch for slip and raise the grip where it is seen (False, the default of
        :class:`~handctl.controller.control.ControlParams`: the planner's grip; the Fig. 5
        experiments'
        controller, ``handctl.benchmarks.harness.FIG5_CONTROL``, turns it on).
    tau: time constant of the low-pass on each contact's position in the object frame [s]
        (the contact estimates carry the tactile noise through their filter).
    window: the displacement of the filtered position is taken over this long [s].
    speed: a contact moving faster than this over the object [m/s] slips (rolling during
        Fig. 5's 5 deg turn moves the contacts ~2 mm in 1 s; a sliding hold 10-30 mm/s).
    common_speed: the contacts slip together when their mean motion over the object exceeds
        this [m/s] (the object sliding through the grip; the mean of independent noise and of
        rolling in different directions is smaller); None: per contact only.
    grip_rate: how fast the grip factor rises while a contact slips [1/s].
    grip_max: the largest grip factor [-] (the force limit ``f_max`` bounds it too).
    settle: slip is not judged in the first ``settle`` after a contact is made [s] (the
        filter converges onto a new contact).
    f_limit: the largest force the raised grip asks of a contact [N] (the fingers' force
        limit); None: the planner's ``f_max``.
    load_rate: while the contacts slip together, the external force the planner balances grows
        along the object's slide over the fingertips (world frame) at this rate [N/s]: the
        object is heavier, or pushed, more than the controller's estimate says (0: off).
    load_max: the largest such load [N].
    force_rate: the force set-points' slew limit [N/s] while a contact slips (None: the
        controller's ``max_force_rate`` always): the raised grip reaches the fingers in time.
    noise_speed: the per-contact threshold follows the measured noise of the readings:
        ``max(speed, noise_speed * sigma / dt)`` with ``sigma`` [m] the noise per axis of the
        contacts' object-frame positions, measured online from their second differences
        (:attr:`SlipMonitor.noise`; the tracked pose's noise is most of it); None: ``speed``
        alone (issue 25: at 3x the paper's noise the fixed thresholds fire on noise in every
        run and the grip rises to its bound). Noise alone reaches ~0.35-0.5 sigma / dt on
        Fig. 5's runs at 1-3x the paper's noise.
    noise_common: the same for ``common_speed``: ``max(common_speed, noise_common * sigma /
        dt)`` (the noise is mostly the pose's, common to every contact; ~0.3-0.4 sigma / dt on
        the same runs); None: ``common_speed`` alone.
    noise_tau: time constant of the noise measurement's low-pass [s].
    normals_meet_at_once: the ``normals_meet`` directions from the first cycle, not only once
        slip has been seen (issue 25: at mu 0.3 the centroid plan's forces lean up to 0.41 off
        the normals and the hold is gone ~0.15 s after slip is first seen).
    normals_meet: once slip has been seen, the passive forces point towards a point this
        fraction [0, 1] of the way from the contacts' centroid to the point where the measured
        contact normals meet best (least squares; with three contacts, their projections onto
        the contacts' plane, where three balanced forces must lie): the lines of action still
        meet in one point (no torque about it), and at 1 each force is as close to its contact
        normal as that allows, so it needs the least friction (:func:`normals_meet_plan`); 0:
        the centroid plan with more grip.
    cone_mu: the passive forces are planned inside friction cones of this coefficient [-]
        about the measured contact normals (issue 25: the centroid plan's directions lean up to
        0.41 off the normals, beyond mu 0.3): the friction-cone QP
        (:class:`~handctl.forces.FrictionConePlanner`, min-norm, 8 faces) balances the
        external force with every normal force at least ``cone_floor`` times the grip factor,
        from the first cycle; the raised grip lifts that floor (not :func:`raise_grip`), the
        magnitudes bounded by ``f_limit`` (:func:`cone_plan`). Replaces ``normals_meet``.
        None: off (the centroid plan).
    cone_floor: the cone plan's least normal force per passive contact at grip factor 1 [N].
    cone_mu_from_slip: the cone's coefficient is estimated online: when a contact is first
        seen to slip, its planned force's tangential-to-normal ratio ``r`` at that moment
        bounds the friction from above, and the cone's coefficient is lowered to this
        fraction (0, 1] of ``r`` if that is lower (never raised again until reset); None: the
        fixed ``cone_mu``. Needs ``cone_mu``.
    cone_mu_min: the least coefficient the online estimate lowers the cone to [-].
    cone_after_slip: the cone plan only once slip has been seen for this long in all [s]
        (the monitor's slip cycles times the period; 0: at the first slip cycle; kept until
        reset), the centroid plan before; None: from the first cycle. A hold that slips
        briefly at high friction (the paper's 0-11 slip cycles a run) keeps the centroid plan.
    kp_position_after_slip, kd_position_after_slip: once slip has been seen (for
        ``cone_after_slip`` if set; kept until reset), eq. (1)'s position gain [1/s] and its
        damping [-] become these (``ControlParams.kp_position`` / ``kd_position`` before;
        None: unchanged). Issue 25:
        with the cone plan at mu 0.3-0.5, the position loop's push in the contacts' tangent
        planes is what saturates their friction (the measured tangential-to-normal ratio of
        every contact sits at mu while the plan asks <= 0.2).
    """

    enabled: bool = False
    tau: float = 0.03
    window: float = 0.1
    speed: float = 0.007
    common_speed: float | None = 0.0045
    grip_rate: float = 10.0
    grip_max: float = 3.0
    settle: float = 0.15
    f_limit: float | None = None
    normals_meet: float = 0.0
    load_rate: float = 2.0
    load_max: float = 2.0
    force_rate: float | None = None
    noise_speed: float | None = None
    noise_common: float | None = None
    noise_tau: float = 0.5
    normals_meet_at_once: bool = False
    cone_mu: float | None = None
    cone_floor: float = 1.0
    cone_mu_from_slip: float | None = None
    cone_mu_min: float = 0.1
    cone_after_slip: float | None = None
    kp_position_after_slip: float | None = None
    kd_position_after_slip: float | None = None

    def __post_init__(self):
        owner = "SlipParams"
        check.flag(owner, "enabled", self.enabled)
        check.flag(owner, "normals_meet_at_once", self.normals_meet_at_once)
        for name in ("tau", "settle"):
            check.number(owner, name, getattr(self, name))
        for name in ("window", "speed", "grip_rate"):
            check.number(owner, name, getattr(self, name), strict=True)
        check.number(owner, "grip_max", self.grip_max)
        check.number(owner, "normals_meet", self.normals_meet)
        check.number(owner, "load_rate", self.load_rate)
        check.number(owner, "load_max", self.load_max)
        if self.normals_meet > 1.0:
            raise ParameterError(
                f"SlipParams.normals_meet must be in [0, 1], got {self.normals_meet!r}"
            )
        if self.common_speed is not None:
            check.number(owner, "common_speed", self.common_speed, strict=True)
        if self.force_rate is not None:
            check.number(owner, "force_rate", self.force_rate, strict=True)
        for name in ("noise_speed", "noise_common"):
            if getattr(self, name) is not None:
                check.number(owner, name, getattr(self, name), strict=True)
        check.number(owner, "noise_tau", self.noise_tau, strict=True)
        if self.f_limit is not None:
            check.number(owner, "f_limit", self.f_limit, strict=True)
        if self.grip_max < 1.0:
            raise ParameterError(f"SlipParams.grip_max must be >= 1, got {self.grip_max!r}")
        if self.cone_mu is not None:
            check.number(owner, "cone_mu", self.cone_mu, strict=True)
        check.number(owner, "cone_floor", self.cone_floor, strict=True)
        check.number(owner, "cone_mu_min", self.cone_mu_min, strict=True)
        if self.cone_after_slip is not None:
            check.number(owner, "cone_after_slip", self.cone_after_slip)
        for name in ("kp_position_after_slip", "kd_position_after_slip"):
            if getattr(self, name) is not None:
                check.number(owner, name, getattr(self, name))
        if self.cone_mu_from_slip is not None:
            check.number(owner, "cone_mu_from_slip", self.cone_mu_from_slip, strict=True)
            if self.cone_mu_from_slip > 1.0:
                raise ParameterError(
                    "SlipParams.cone_mu_from_slip must be in (0, 1], got "
                    f"{self.cone_mu_from_slip!r}"
                )
            if self.cone_mu is None:
                raise ParameterError(
                    "SlipParams.cone_mu_from_slip needs cone_mu (the coefficient it lowers), "
                    "got cone_mu=None"
                )


class SlipMonitor:
    """Per-contact slip over the tracked object and the grip factor it asks for.

    nf: number of fingers. dt: control period [s].
    State: ``grip`` (the factor, >= 1), ``slipping`` (nf,) bool of the last update, ``speed``
    (nf,) [m/s] of the last update (0 where not judged), ``events`` (cycles with slip seen).
    """

    def __init__(self, nf: int, dt: float, params: SlipParams | None = None):
        self.params = params or SlipParams()
        self.nf = int(nf)
        self.dt = float(dt)
        self.n_window = max(1, int(round(self.params.window / self.dt)))
        self._a = self.dt / (self.params.tau + self.dt)
        self.reset()

    def reset(self) -> None:
        nf = self.nf
        self.grip = 1.0
        self.slipping = np.zeros(nf, dtype=bool)
        self.speed = np.zeros(nf)
        self.events = 0
        self.max_speed = 0.0
        self.common_speed = 0.0
        self.max_common_speed = 0.0
        self.load = np.zeros(3)  # [N] world: the load slip revealed beyond the estimate
        self._s = np.full((nf, 3), np.nan)  # filtered contact position, object frame [m]
        self._age = np.zeros(nf)  # how long each contact has been held [s]
        self._history = np.full((self.n_window + 1, nf, 3), np.nan)
        self._k = 0
        self._total = np.zeros(3)  # the judged contacts' summed motion [m/s]
        self._state = np.zeros(5)  # the compiled update's scalars (see _monitor_step)
        self._noise_state = np.zeros(2)  # mean square per axis [m^2], samples (_noise_step)
        self._noise_last = np.zeros((2, nf, 3))  # the last two object-frame positions [m]
        self._noise_streak = np.zeros(nf, dtype=np.int64)  # cycles held in a row
        p = self.params
        self._scalars = np.array(
            [
                p.speed,
                -1.0 if p.common_speed is None else p.common_speed,
                p.settle + p.window,
                p.load_rate,
                p.load_max,
                p.grip_rate,
                p.grip_max,
            ]
        )

    def seen_for(self, duration: float | None) -> bool:
        """Slip has been seen for at least ``duration`` [s] in all (its cycles times the
        period; 0: at all); None: True (no wait)."""
        if duration is None:
            return True
        return self.events > 0 and self.events * self.dt >= duration - 1e-12

    @property
    def noise(self) -> float:
        """The measured noise per axis of the held contacts' object-frame positions [m]: the
        root mean square of their second differences over ``sqrt(6)`` (white noise's)."""
        return math.sqrt(self._noise_state[0] / 6.0)

    def thresholds(self) -> tuple[float, float | None]:
        """The speeds [m/s] the next update judges by: per contact and common (None: off),
        each the parameter's or, where it follows the noise, ``k * noise / dt`` if larger."""
        p = self.params
        speed, common = p.speed, p.common_speed
        if p.noise_speed is not None:
            speed = max(speed, p.noise_speed * self.noise / self.dt)
        if p.noise_common is not None and common is not None:
            common = max(common, p.noise_common * self.noise / self.dt)
        return speed, common

    def _follow_noise(self, T: np.ndarray, P: np.ndarray, held: np.ndarray) -> None:
        """Measure the readings' noise (:func:`_noise_step`) and set the thresholds by it."""
        p = self.params
        a = self.dt / (p.noise_tau + self.dt)
        _noise_step(T, P, held, self._noise_last, self._noise_streak, a, 3.0, self._noise_state)
        speed, common = self.thresholds()
        self._scalars[0] = speed
        self._scalars[1] = -1.0 if common is None else common

    def update(self, T_world_object: np.ndarray, p_world_contact: np.ndarray, held: np.ndarray):
        """One cycle: ``held`` (nf,) marks the passive contacts believed; returns the grip.

        One compiled call (:func:`_monitor_step`): each held contact's position in the object
        frame, ``s <- s + a (R^T (p - t) - s)``, its speed over the window, ``|s - s_old| /
        window``; a contact slips faster than ``speed``, all judged ones when their mean motion
        exceeds ``common_speed``; while any slips the grip rises by ``grip_rate dt``."""
        self._k = (self._k + 1) % (self.n_window + 1)
        T_world_object = np.ascontiguousarray(T_world_object, dtype=float)
        p_world_contact = np.ascontiguousarray(p_world_contact, dtype=float)
        held = np.ascontiguousarray(held, dtype=np.bool_)
        if self.params.noise_speed is not None or self.params.noise_common is not None:
            self._follow_noise(T_world_object, p_world_contact, held)
        state = self._state
        state[:] = (
            self.grip,
            self.common_speed,
            self.max_common_speed,
            self.max_speed,
            self.events,
        )
        _monitor_step(
            T_world_object,
            p_world_contact,
            held,
            self._age,
            self._s,
            self._history,
            self._k,
            self._a,
            self.dt,
            self.n_window * self.dt,
            self.speed,
            self._total,
            self.slipping,
            self.load,
            self._scalars,
            state,
        )
        self.grip, self.common_speed, self.max_common_speed, self.max_speed = state[:4].tolist()
        self.events = int(state[4])
        return self.grip


def raise_grip(
    f_planned: np.ndarray,
    directions: np.ndarray,
    passive: np.ndarray,
    grip: float,
    f_nominal: float,
    f_max: float,
) -> None:
    """Add ``(grip - 1) f_nominal`` of internal force to the passive rows of ``f_planned``.

    f_planned: (nf,) [N] planned magnitudes, changed in place; directions: (nf, 3) unit force
    directions; passive: the rows planned. The internal force pattern ``w`` (mean 1, >= 0) is
    the one whose net force ``D w`` is smallest, ``w ~ (D^T D + eps I)^-1 1`` with ``D`` the
    (3, m) direction matrix: exactly internal (``D w = 0``) where the directions allow it (the
    centroid planner's meet in one point, so they do), nearly so where they are blended (a
    handoff). Its amount is lowered so that no contact exceeds ``f_max``.

    A compiled kernel (:func:`_raise_grip`, the (m, m) system by Cholesky: it runs every cycle
    the grip is raised, 25 us a call in numpy).
    """
    if grip <= 1.0 or len(passive) < 2:
        return
    _raise_grip(
        f_planned,
        np.ascontiguousarray(directions, dtype=np.float64),
        np.asarray(passive, dtype=np.int64),
        float(grip),
        float(f_nominal),
        float(f_max),
    )


@njit(cache=True, nogil=True, error_model="numpy")
def _raise_grip(f_planned, directions, passive, grip, f_nominal, f_max):  # pragma: no cover
    m = passive.shape[0]
    # A = D^T D + 1e-3 I (symmetric positive definite), factored A = L L^T
    L = np.zeros((m, m))
    for a in range(m):
        for b in range(a + 1):
            s = 0.0
            for k in range(3):
                s += directions[passive[a], k] * directions[passive[b], k]
            if a == b:
                s += 1e-3
            for c in range(b):
                s -= L[a, c] * L[b, c]
            if a == b:
                L[a, a] = math.sqrt(s)
            else:
                L[a, b] = s / L[b, b]
    w = np.ones(m)
    for a in range(m):  # L y = 1
        s = w[a]
        for c in range(a):
            s -= L[a, c] * w[c]
        w[a] = s / L[a, a]
    for a in range(m - 1, -1, -1):  # L^T w = y
        s = w[a]
        for c in range(a + 1, m):
            s -= L[c, a] * w[c]
        w[a] = s / L[a, a]
    total = 0.0
    for a in range(m):
        if not math.isfinite(w[a]):
            return
        w[a] = max(w[a], 0.0)
        total += w[a]
    if total <= 1e-12:
        return
    amount = (grip - 1.0) * f_nominal
    for a in range(m):
        w[a] *= m / total
        if w[a] > 1e-9:
            amount = min(amount, (f_max - f_planned[passive[a]]) / w[a])
    amount = max(0.0, amount)
    for a in range(m):
        f_planned[passive[a]] += amount * w[a]


def normals_meet_plan(
    fraction: float,
    p_world: np.ndarray,
    n_world: np.ndarray,
    passive: np.ndarray,
    f_ext: np.ndarray,
    f_nominal: float,
    f_min: float,
    f_max: float,
    f_planned: np.ndarray,
    directions: np.ndarray,
) -> bool:
    """Forces of the passive contacts towards the point where their normals meet (in place).

    p_world: contact points (nf, 3) [m]; n_world: outward contact normals (nf, 3); passive:
    the rows (>= 3); f_ext: the external force the plan balances (3,) [N]. The meeting point
    ``c*`` minimises the squared distances to the lines through the contacts along their inward
    normals (with three contacts, the normals projected onto the contacts' plane and ``c`` in
    it); the forces point to ``c = centroid + fraction (c* - centroid)``. Directions
    ``(c - p_i) / |c - p_i|``; magnitudes ``f = f_nominal 1 + D^+ (-f_ext -
    D f_nominal 1)`` (the balance nearest the nominal grip), clipped to ``[f_min, f_max]``.
    Returns False (nothing written) where the lines do not determine a point (parallel
    normals) or a contact sits at it.
    """
    m = len(passive)
    if m < 3:
        return False
    p = p_world[passive]
    u = -n_world[passive]
    A = np.zeros((3, 3))
    b = np.zeros(3)
    if m == 3:
        e = np.cross(p[1] - p[0], p[2] - p[0])
        if np.linalg.norm(e) < 1e-9:
            return False
        e /= np.linalg.norm(e)
        u = u - np.outer(u @ e, e)
        A += np.outer(e, e)  # keep the point in the contacts' plane
        b += e * (e @ p[0])
    size = np.linalg.norm(u, axis=1)
    if size.min() < 1e-6:
        return False
    u = u / size[:, None]
    for pi, ui in zip(p, u, strict=True):
        P = np.eye(3) - np.outer(ui, ui)
        A += P
        b += P @ pi
    if np.linalg.cond(A) > 1e6:
        return False
    c = np.linalg.solve(A, b)
    centroid = p.mean(axis=0)
    c = centroid + fraction * (c - centroid)
    d = c - p
    dist = np.linalg.norm(d, axis=1)
    if dist.min() < 1e-4:
        return False
    d /= dist[:, None]
    D = d.T
    nominal = np.full(m, f_nominal)
    f = nominal + np.linalg.pinv(D, rcond=1e-6) @ (-np.asarray(f_ext) - D @ nominal)
    f_planned[passive] = np.clip(f, f_min, f_max)
    directions[passive] = d
    return True


_restore_numba_cache()  # the kernel above is decorated: numba's setting back as it was
