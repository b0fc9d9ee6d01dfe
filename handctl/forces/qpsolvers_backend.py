"""Any qpsolvers solver on a :class:`~handctl.forces.plan.QPProblem` (validation, comparison)."""

from __future__ import annotations

import sys
import warnings

import numpy as np

from handctl.errors import ForcePlanError
from handctl.forces.osqp_workspace import _SOLVER_OUTPUT
from handctl.forces.plan import PERSISTENT, QPProblem
from handctl.forces.validation import ForcePlanInputError


def available_solvers() -> list[str]:
    """Solver names a planner accepts here: ``"osqp-persistent"`` then qpsolvers' installed ones."""
    import qpsolvers

    return [PERSISTENT, *qpsolvers.available_solvers]


def _default_solver_kwargs(solver: str) -> dict:
    if solver == "osqp":
        return {
            "eps_abs": 1e-9,
            "eps_rel": 1e-9,
            "polishing": True,
            "max_iter": 20000,
            "raise_error": False,
        }
    if solver == "proxqp":  # its default eps_abs 1e-5 would not serve as a reference
        return {"eps_abs": 1e-9, "eps_rel": 0.0}
    return {}


def solve(problem: QPProblem, solver: str = "osqp", **solver_kwargs):
    """Solve a :class:`QPProblem` with ``qpsolvers.solve_problem`` (a new solver each call).

    Args:
        problem: from a ``build_*`` function.
        solver: a name in ``qpsolvers.available_solvers``.
        **solver_kwargs: passed to the solver; defaults for ``"osqp"`` are tolerances 1e-9 with
            polishing, for ``"proxqp"`` ``eps_abs`` 1e-9 (so they can serve as references).

    Returns:
        ``qpsolvers.Solution`` (``found``, ``x``, residuals, ``solve_time``...). An infeasible
        problem gives ``found = False``, not an exception; qpsolvers' warnings are silenced.

    Raises:
        ForcePlanError: unknown solver, or the solver raised (its text is kept).
    """
    import qpsolvers

    if solver not in qpsolvers.available_solvers:
        raise ForcePlanInputError(
            f"solver {solver!r} is not an installed qpsolvers solver; valid: "
            f"{', '.join(qpsolvers.available_solvers)}"
        )
    kwargs = {**_default_solver_kwargs(solver), **solver_kwargs}
    stdout, sys.stdout = sys.stdout, _SOLVER_OUTPUT  # OSQP's chatter to the debug log
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return qpsolvers.solve_problem(problem.to_qpsolvers(), solver=solver, **kwargs)
    except Exception as exc:  # noqa: BLE001 - any backend error is re-raised as ours
        raise ForcePlanError(f"qpsolvers solver {solver!r} failed: {exc}") from exc
    finally:
        sys.stdout = stdout


def _iterations(sol) -> int | None:
    extras = getattr(sol, "extras", None) or {}
    info = extras.get("info")
    if info is not None and hasattr(info, "iter"):
        return int(info.iter)
    if "iterations" in extras:
        it = extras["iterations"]
        return int(np.sum(it)) if np.ndim(it) else int(it)
    return None
