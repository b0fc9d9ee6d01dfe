"""The persistent OSQP workspace: one problem of fixed sparsity, set up once, values pushed
and solved warm every cycle."""

from __future__ import annotations

import numpy as np
import osqp
import scipy.sparse as sp

from handctl.errors import ForcePlanError
from handctl.forces.params import OSQPSettings

_INF = 1e30  # OSQP_INFTY: bounds beyond it are infinite

# OSQP status values (osqp.SolverStatus), as ints for the hot path
_OSQP_SOLVED = 1
_OSQP_SOLVED_INACCURATE = 2
_OSQP_PRIMAL_INFEASIBLE = 3
_OSQP_PRIMAL_INFEASIBLE_INACCURATE = 4


# --------------------------------------------------------------------------------------------
# the persistent OSQP workspace


class _OSQPWorkspace:
    """One OSQP problem of fixed sparsity, set up once; values are pushed and solved per cycle."""

    __slots__ = (
        "solver",
        "_ext",
        "_eps",
        "_refine_eps",
        "_refine_above",
        "_polishing",
        "refinements",
    )

    def __init__(self, P, q, A, l, u, settings: OSQPSettings) -> None:  # noqa: E741
        self._eps = (settings.eps_abs, settings.eps_rel)
        self._refine_eps = settings.refine_eps
        self._refine_above = settings.refine_prim_res
        self._polishing = bool(settings.polishing)
        self.refinements = 0  # how often the fast tolerance was not enough (for benchmarks)
        self.solver = osqp.OSQP()
        try:
            self.solver.setup(P, q, A, l, u, **settings.as_kwargs())
        except Exception as exc:  # noqa: BLE001 - OSQP's errors are re-raised as ours
            raise ForcePlanError(f"OSQP setup failed: {exc!r}") from exc
        ext = getattr(self.solver, "_solver", None) if settings.fast_bindings else None
        needed = ("update_data_vec", "update_data_mat", "solve", "solution", "info")
        self._ext = ext if ext is not None and all(hasattr(ext, a) for a in needed) else None

    def push(self, q=None, l=None, u=None, Px=None, Ax=None) -> None:  # noqa: E741
        """Update values (same sparsity as at setup); bounds must be clamped to +-1e30."""
        try:
            ext = self._ext
            if ext is not None:
                if q is not None or l is not None or u is not None:
                    ext.update_data_vec(q=q, l=l, u=u)
                if Px is not None or Ax is not None:
                    ext.update_data_mat(P_x=Px, P_i=None, A_x=Ax, A_i=None)
            else:
                kwargs = {k: v for k, v in (("q", q), ("l", l), ("u", u), ("Px", Px), ("Ax", Ax))}
                self.solver.update(**{k: v for k, v in kwargs.items() if v is not None})
        except Exception as exc:  # noqa: BLE001
            raise ForcePlanError(f"OSQP update failed: {exc!r}") from exc

    def solve(self) -> tuple[np.ndarray, int, int]:
        """Solve (warm-started) -> (x, OSQP status value, iterations).

        A solution that polishing did not refine (or whose primal residual, the max constraint
        violation, exceeds ``refine_prim_res``) is solved again, warm, at the tolerance
        ``refine_eps``, so that the loose fast tolerances never show in the result.
        """
        x, status, iters, prim_res, polish = self._solve()
        if status in (_OSQP_SOLVED, _OSQP_SOLVED_INACCURATE) and (
            prim_res > self._refine_above or (self._polishing and polish != 1)
        ):
            x, status, it2, _, _ = self._refine()
            iters += it2
        return x, status, iters

    def _solve(self):
        try:
            ext = self._ext
            if ext is not None:
                ext.solve()
                info = ext.info
                return ext.solution.x, info.status_val, info.iter, info.prim_res, info.status_polish
            res = self.solver.solve(raise_error=False)
            info = res.info
            return res.x, info.status_val, info.iter, info.prim_res, info.status_polish
        except Exception as exc:  # noqa: BLE001
            raise ForcePlanError(f"OSQP solve failed: {exc!r}") from exc

    def _refine(self):
        self.refinements += 1
        solver = self.solver
        try:
            solver.update_settings(eps_abs=self._refine_eps, eps_rel=self._refine_eps)
            return self._solve()
        finally:
            solver.update_settings(eps_abs=self._eps[0], eps_rel=self._eps[1])


def _triu_pattern(n: int) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) of the upper triangle of an n x n matrix in CSC order (column by column)."""
    cols = np.concatenate([np.full(j + 1, j) for j in range(n)])
    rows = np.concatenate([np.arange(j + 1) for j in range(n)])
    return rows, cols


def _triu_csc(M: np.ndarray) -> tuple[sp.csc_matrix, np.ndarray, np.ndarray]:
    """Dense upper triangle of M as CSC keeping every entry (also zeros) -> (P, rows, cols)."""
    n = M.shape[0]
    rows, cols = _triu_pattern(n)
    indptr = np.concatenate(([0], np.cumsum(np.arange(1, n + 1))))
    P = sp.csc_matrix((M[rows, cols], rows, indptr), shape=(n, n))
    return P, rows, cols


def _diag_csc(diag: np.ndarray) -> sp.csc_matrix:
    n = diag.shape[0]
    return sp.csc_matrix((diag.astype(np.float64), np.arange(n), np.arange(n + 1)), shape=(n, n))
