"""The persistent OSQP workspace: one problem of fixed sparsity, set up once, values pushed
and solved warm every cycle."""

from __future__ import annotations

import logging
import sys

import numpy as np
import osqp
import scipy.sparse as sp

from handctl.errors import ForcePlanError
from handctl.forces.params import OSQPSettings

_log = logging.getLogger("handctl.forces")


class _SolverOutput:
    """Stands in for ``sys.stdout`` while OSQP runs: OSQP 1.x prints some lines ("Polishing not
    needed - no active set detected at optimal point") through Python's ``sys.stdout`` even with
    ``verbose=False``; here they go to the debug log (``handctl -vv`` shows them). Swapping
    ``sys.stdout`` costs two attribute stores per solve (~85 ns)."""

    def write(self, text: str) -> int:
        line = text.strip()
        if line:
            _log.debug("OSQP: %s", line)
        return len(text)

    def flush(self) -> None:
        pass


_SOLVER_OUTPUT = _SolverOutput()

_INF = 1e30  # OSQP_INFTY: bounds beyond it are infinite

# OSQP status values (osqp.SolverStatus), as ints for the hot path
_OSQP_SOLVED = 1
_OSQP_SOLVED_INACCURATE = 2
_OSQP_PRIMAL_INFEASIBLE = 3
_OSQP_PRIMAL_INFEASIBLE_INACCURATE = 4
_OSQP_MAX_ITER_REACHED = 7


# --------------------------------------------------------------------------------------------
# the persistent OSQP workspace


class _OSQPWorkspace:
    """One OSQP problem of fixed sparsity, set up once; values are pushed and solved per cycle."""

    __slots__ = (
        "solver",
        "_ext",
        "_eps",
        "_refine_eps",
        "_refine_polish_iter",
        "_polish_iter",
        "_refine_above",
        "_polishing",
        "refinements",
        "continuations",
        "_max_iter",
        "_fallback_iter",
    )

    def __init__(self, P, q, A, l, u, settings: OSQPSettings) -> None:  # noqa: E741
        self._eps = (settings.eps_abs, settings.eps_rel)
        eps = settings.refine_eps
        self._refine_eps = (eps,) if isinstance(eps, (int, float)) else tuple(eps)
        self._polish_iter = int(settings.polish_refine_iter)
        self._refine_polish_iter = max(self._polish_iter, int(settings.refine_polish_iter))
        self._refine_above = settings.refine_prim_res
        self._polishing = bool(settings.polishing)
        self.refinements = 0  # how often the fast tolerance was not enough (for benchmarks)
        self.continuations = 0  # how often max_iter was not enough
        self._max_iter = int(settings.max_iter)
        self._fallback_iter = int(settings.max_iter_fallback)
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

        A solve that reaches ``max_iter`` goes on, warm, up to ``max_iter_fallback``. A solution
        that polishing did not refine (or whose primal residual, the max constraint violation,
        exceeds ``refine_prim_res``) is solved again, warm, at the tolerances of
        ``refine_eps`` in turn, so that the loose fast tolerances never show in the result.
        """
        return self._finish(*self._solve())

    def update_solve(self, l, u, Ax) -> tuple[np.ndarray, int, int]:  # noqa: E741
        """:meth:`push` of ``l``, ``u`` and ``Ax``, then :meth:`solve`, in one call (the hot path
        of both planners: the fewest Python steps between the OSQP calls)."""
        ext = self._ext
        if ext is None:
            self.push(l=l, u=u, Ax=Ax)
            return self.solve()
        stdout, sys.stdout = sys.stdout, _SOLVER_OUTPUT  # OSQP's chatter to the debug log
        try:
            ext.update_data_vec(q=None, l=l, u=u)
            ext.update_data_mat(P_x=None, P_i=None, A_x=Ax, A_i=None)
            ext.solve()
            info = ext.info
            status, polish, prim_res = info.status_val, info.status_polish, info.prim_res
            x = ext.solution.x
        except Exception as exc:  # noqa: BLE001
            raise ForcePlanError(f"OSQP update or solve failed: {exc!r}") from exc
        finally:
            sys.stdout = stdout
        if status == _OSQP_SOLVED and polish == 1 and not prim_res > self._refine_above:
            return x, status, info.iter  # the common case: polished, exact
        return self._finish(x, status, info.iter, prim_res, polish)

    def _finish(self, x, status, iters, prim_res, polish):
        """The fallbacks after a fast solve: continue past ``max_iter``, refine."""
        if status == _OSQP_MAX_ITER_REACHED and self._fallback_iter > self._max_iter:
            self.continuations += 1
            solver = self.solver
            try:
                solver.update_settings(max_iter=self._fallback_iter)
                x, status, it, prim_res, polish = self._solve()
            finally:
                solver.update_settings(max_iter=self._max_iter)
            iters += it
        if (status == _OSQP_SOLVED or status == _OSQP_SOLVED_INACCURATE) and (
            prim_res > self._refine_above or (self._polishing and polish != 1)
        ):
            x, status, it2, _, _ = self._refine()
            iters += it2
        return x, status, iters

    def _solve(self):
        stdout, sys.stdout = sys.stdout, _SOLVER_OUTPUT  # OSQP's chatter to the debug log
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
        finally:
            sys.stdout = stdout

    def _refine(self):
        """Re-solve warm, polishing with ``refine_polish_iter`` refinement iterations: first at
        the fast tolerance (ADMM has converged: polish again, more precisely; enough for an
        ill-conditioned KKT system), then at each tolerance of ``refine_eps`` in turn (with the
        fallback iteration budget: refinements are the rare calls), until polishing succeeds
        with a primal residual within ``refine_prim_res``, or the last tolerance is done."""
        self.refinements += 1
        solver = self.solver
        iters = 0
        try:
            solver.update_settings(
                max_iter=max(self._max_iter, self._fallback_iter),
                polish_refine_iter=self._refine_polish_iter,
            )
            for eps_abs, eps_rel in (self._eps, *((e, e) for e in self._refine_eps)):
                solver.update_settings(eps_abs=eps_abs, eps_rel=eps_rel)
                x, status, it, prim_res, polish = self._solve()
                iters += it
                if (
                    status == _OSQP_SOLVED
                    and prim_res <= self._refine_above
                    and (not self._polishing or polish == 1)
                ):
                    break
            return x, status, iters, prim_res, polish
        except ForcePlanError:
            raise
        except Exception as exc:  # noqa: BLE001 - OSQP's errors are re-raised as ours
            raise ForcePlanError(f"OSQP refinement failed: {exc!r}") from exc
        finally:
            solver.update_settings(eps_abs=self._eps[0], eps_rel=self._eps[1])
            solver.update_settings(max_iter=self._max_iter, polish_refine_iter=self._polish_iter)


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
