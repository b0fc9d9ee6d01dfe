"""The friction-cone QP by a warm-started active set, compiled (the cone planner's
``"active-set"`` path).

The QP (:func:`~handctl.forces.cone.build_friction_cone_qp`, variables ``x`` (n,): the forces
in their contact frames, ``+ t`` for max-margin)::

    minimise    1/2 x^T diag(h) x + q^T x
    subject to  G x = -w_ext                 (6 rows: the wrench balance)
                lo <= R x <= hi              (normal-force bounds, pyramid faces (, t >= 0))

A working set ``W`` names the inequality rows held at a bound (``state`` +1 at ``hi``, -1 at
``lo``). With the rows ``E = [G; R_W]`` and their right-hand sides ``e``, the equality-constrained
QP has the solution ``x = -diag(h)^-1 (q + E^T lam)`` with
``(E diag(h)^-1 E^T) lam = -(e + E diag(h)^-1 q)`` (a Cholesky factorisation; h > 0). It is
*the* optimum (the cost is strictly convex) exactly when the KKT conditions hold:

    every row outside W within its bounds         (primal feasibility, to ``tol``)
    every multiplier of W of the bound's sign      (lam_j >= 0 at hi, <= 0 at lo, to ``tol``)

Each round solves for the working set; a violated row is added (the worst), else a multiplier of
the wrong sign is dropped (the worst), else the answer is accepted. The working set is kept
between calls: on a control loop the active set rarely changes, and one round verifies it. A
working set that does not settle within ``max_rounds``, or whose rows are dependent (the
factorisation's pivot vanishes: too few contacts, a degenerate optimum, an infeasible problem
that keeps adding rows), is not guessed at: the caller falls back to the persistent OSQP path.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from handctl.resources import numba_cache_to_user_folder

# the kernel's numba cache in the user cache folder, not in site-packages (restored below)
_restore_numba_cache = numba_cache_to_user_folder()

#: the answer was verified (KKT conditions hold to tol)
CODE_OPTIMAL = 0
#: the rounds did not settle within max_rounds
CODE_UNSETTLED = 1
#: the working rows are dependent (or the cost is not positive definite)
CODE_SINGULAR = 2


@njit(cache=True)
def cone_active_set(V, h, q, w_ext, R, lo, hi, state, x, max_rounds, tol):  # pragma: no cover
    """Solve the cone QP from the working set ``state`` (n_in,) int8 (updated in place).

    Args:
        V: grasp-matrix columns (m, 3, 6): ``V[i, c]`` is the column of variable ``3 i + c``.
        h, q: the diagonal cost (n,) (h > 0) and its linear term (n,).
        w_ext: external wrench (6,); the balance is ``G x = -w_ext``.
        R, lo, hi: inequality rows (n_in, n) and their bounds (n_in,) (-inf / inf allowed).
        state: working set, +1 / -1 / 0 per row (at hi / at lo / free).
        x: (n,) out: the solution (valid when the code is :data:`CODE_OPTIMAL`).
        max_rounds: rounds before giving up.
        tol: primal tolerance [N] and multiplier tolerance of the KKT test.

    Returns:
        (code, rounds).
    """
    m = V.shape[0]
    n = h.shape[0]
    n_in = R.shape[0]
    hinv = 1.0 / h
    E = np.empty((6 + n_in, n))
    e = np.empty(6 + n_in)
    rows = np.empty(n_in, dtype=np.int64)
    S = np.empty((6 + n_in, 6 + n_in))
    lam = np.empty(6 + n_in)
    for rnd in range(1, max_rounds + 1):
        # the rows of the equality-constrained QP: the balance, then the working set
        E[:6, :] = 0.0
        for i in range(m):
            for c in range(3):
                for k in range(6):
                    E[k, 3 * i + c] = V[i, c, k]
        for k in range(6):
            e[k] = -w_ext[k]
        p = 6
        for j in range(n_in):
            if state[j] != 0:
                E[p, :] = R[j, :]
                e[p] = hi[j] if state[j] > 0 else lo[j]
                rows[p - 6] = j
                p += 1
        if p > n:
            return CODE_SINGULAR, rnd
        # S = E H^-1 E^T, rhs = -(e + E H^-1 q); Cholesky S = L L^T in place (lower triangle)
        scale = 0.0
        for a in range(p):
            acc = 0.0
            for k in range(n):
                acc += E[a, k] * hinv[k] * q[k]
            lam[a] = -(e[a] + acc)
            for b in range(a + 1):
                acc = 0.0
                for k in range(n):
                    acc += E[a, k] * hinv[k] * E[b, k]
                S[a, b] = acc
            scale = max(scale, S[a, a])
        for a in range(p):
            d = S[a, a]
            for k in range(a):
                d -= S[a, k] * S[a, k]
            if not d > 1e-12 * scale:
                return CODE_SINGULAR, rnd
            d = np.sqrt(d)
            S[a, a] = d
            for b in range(a + 1, p):
                acc = S[b, a]
                for k in range(a):
                    acc -= S[b, k] * S[a, k]
                S[b, a] = acc / d
        for a in range(p):  # L y = rhs
            acc = lam[a]
            for k in range(a):
                acc -= S[a, k] * lam[k]
            lam[a] = acc / S[a, a]
        for a in range(p - 1, -1, -1):  # L^T lam = y
            acc = lam[a]
            for k in range(a + 1, p):
                acc -= S[k, a] * lam[k]
            lam[a] = acc / S[a, a]
        for k in range(n):
            acc = q[k]
            for a in range(p):
                acc += E[a, k] * lam[a]
            x[k] = -hinv[k] * acc
        # KKT: the worst violated free row, else the worst multiplier of the wrong sign
        worst, add, side = tol, -1, 0
        for j in range(n_in):
            if state[j] != 0:
                continue
            v = 0.0
            for k in range(n):
                v += R[j, k] * x[k]
            if v - hi[j] > worst:
                worst, add, side = v - hi[j], j, 1
            elif lo[j] - v > worst:
                worst, add, side = lo[j] - v, j, -1
        if add >= 0:
            state[add] = side
            continue
        worst, drop = tol, -1
        for a in range(6, p):
            wrong = -lam[a] if state[rows[a - 6]] > 0 else lam[a]
            if wrong > worst:
                worst, drop = wrong, rows[a - 6]
        if drop < 0:
            return CODE_OPTIMAL, rnd
        state[drop] = 0
    return CODE_UNSETTLED, max_rounds


_restore_numba_cache()  # the kernel above is decorated: numba's setting back as it was


def warm_up() -> None:
    """Compile (or load from numba's cache) :func:`cone_active_set` now, not in a control
    cycle."""
    V = np.zeros((2, 3, 6))
    state = np.zeros(2, dtype=np.int8)
    cone_active_set(
        V, np.ones(6), np.zeros(6), np.zeros(6), np.zeros((2, 6)), np.zeros(2), np.ones(2),
        state, np.zeros(6), 1, 1e-10,
    )  # fmt: skip
