"""The walking problem through SciPy's SLSQP and trust-constr, for comparison with gaitkit's SQP."""

from __future__ import annotations

import time

import numpy as np
from scipy import optimize

from .problem import WalkingProblem


def _split(problem: WalkingProblem):
    """Equality and inequality index sets of the constraint rows (finite sides only)."""
    lo, hi = problem.c_lower, problem.c_upper
    eq = np.flatnonzero(lo == hi)
    ineq_lo = np.flatnonzero((lo != hi) & np.isfinite(lo))
    ineq_hi = np.flatnonzero((lo != hi) & np.isfinite(hi))
    return eq, ineq_lo, ineq_hi


def solve_scipy(problem: WalkingProblem, x0: np.ndarray, *, method: str = "SLSQP", feasibility: bool = False,
                max_iterations: int = 300, tol: float = 1e-3, callback=None) -> dict:
    """Solve with ``scipy.optimize.minimize``; returns a plain dict like gaitkit's SQP result."""
    problem.evaluate(x0)
    eq, ilo, ihi = _split(problem)
    lo, hi = problem.c_lower, problem.c_upper
    bounds = optimize.Bounds(problem.x_lower, problem.x_upper)
    if feasibility:
        fun = lambda x: 0.0  # noqa: E731 - the paper's constant objective
        jac = lambda x: np.zeros(problem.n)  # noqa: E731
    else:
        fun, jac = problem.objective, problem.objective_gradient
    t0 = time.perf_counter()
    if method.upper() == "SLSQP":
        cons = [
            {"type": "eq", "fun": lambda x: problem.constraints(x)[eq] - lo[eq],
             "jac": lambda x: problem.constraints_jacobian(x)[eq]},
            {"type": "ineq", "fun": lambda x: np.concatenate([problem.constraints(x)[ilo] - lo[ilo],
                                                              hi[ihi] - problem.constraints(x)[ihi]]),
             "jac": lambda x: np.vstack([problem.constraints_jacobian(x)[ilo],
                                         -problem.constraints_jacobian(x)[ihi]])},
        ]
        res = optimize.minimize(fun, x0, jac=jac, method="SLSQP", bounds=bounds, constraints=cons,
                                options={"maxiter": max_iterations, "ftol": tol * 1e-3}, callback=callback)
    elif method == "trust-constr":
        nl = optimize.NonlinearConstraint(problem.constraints, lo, hi, jac=problem.constraints_jacobian)
        res = optimize.minimize(fun, x0, jac=jac, method="trust-constr", bounds=bounds, constraints=[nl],
                                options={"maxiter": max_iterations, "gtol": tol, "xtol": 1e-10},
                                callback=callback)
    else:
        raise ValueError(f"unknown SciPy method {method!r}; use 'SLSQP' or 'trust-constr'")
    wall = time.perf_counter() - t0
    viol = float(problem.violation(res.x).max())
    return {"x": res.x, "objective": float(problem.objective(res.x)), "success": bool(res.success and viol <= tol),
            "status": int(res.status), "message": str(res.message), "iterations": int(res.nit),
            "max_violation": viol, "wall_time_s": wall}
