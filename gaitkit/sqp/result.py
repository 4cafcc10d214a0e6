"""Plain-data outputs of the SQP solver: status codes, iteration records, result."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import Mapping

import numpy as np

__all__ = ["Status", "IterationRecord", "SQPResult", "HISTORY_FIELDS"]


class Status(StrEnum):
    """Why the solver stopped. Members compare equal to their string value."""

    CONVERGED = "converged"
    MAX_ITERATIONS = "max_iterations"
    LINE_SEARCH_FAILURE = "line_search_failure"
    TIME_LIMIT = "time_limit"
    INTERRUPTED = "interrupted"
    CALLBACK = "callback"
    NUMERICAL_ERROR = "numerical_error"
    INFEASIBLE = "infeasible"


MESSAGES = {
    Status.CONVERGED: "optimality and feasibility tolerances met",
    Status.MAX_ITERATIONS: "iteration limit reached",
    Status.LINE_SEARCH_FAILURE: "line search could not decrease the merit function",
    Status.TIME_LIMIT: "time limit reached",
    Status.INTERRUPTED: "interrupted by KeyboardInterrupt",
    Status.CALLBACK: "stopped by the callback (StopIteration)",
    Status.NUMERICAL_ERROR: "non-finite values in the problem functions or the QP",
    Status.INFEASIBLE: "converged to a stationary point of the constraint violation "
                       "(locally infeasible)",
}

#: Keys of :attr:`SQPResult.history` (each an array with one entry per iteration).
HISTORY_FIELDS = ("iteration", "objective", "max_violation", "kkt_residual", "alpha",
                  "qp_iterations", "time", "penalty", "elastic")


@dataclass(frozen=True)
class IterationRecord:
    """State of one SQP iteration, passed to the callback.

    Attributes
    ----------
    iteration : int
        Iteration index ``k`` (0 for the starting point).
    x : ndarray, shape (n,)
        Copy of the iterate ``x_k`` the row describes.
    objective : float
        ``f(x_k)`` (0 in the feasibility phase).
    max_violation : float
        Largest absolute constraint violation at ``x_k``.
    kkt_residual : float
        Scaled KKT residual at ``x_k`` with the multipliers of the QP at ``x_k``.
    alpha : float
        Step length accepted from ``x_k`` (0 when no step was taken).
    qp_iterations : int
        ProxQP iterations spent at ``x_k`` (all subproblems).
    time : float
        Seconds since the solve started.
    penalty : float
        Merit penalty ``mu`` used in the line search.
    elastic : bool
        Whether the step came from the elastic QP.
    """

    iteration: int
    x: np.ndarray
    objective: float
    max_violation: float
    kkt_residual: float
    alpha: float
    qp_iterations: int
    time: float
    penalty: float = float("nan")
    elastic: bool = False


@dataclass(frozen=True)
class SQPResult:
    """Outcome of an SQP solve (plain data; no reference to problem or solver).

    Attributes
    ----------
    x : ndarray, shape (n,)
        Solution, or the best iterate when ``success`` is False (feasible
        iterates first, least objective among them; otherwise least l1 merit).
    objective : float
        ``f(x)``. Alias: :attr:`fun`.
    success : bool
        True only for ``status == "converged"``.
    status : Status
        One of ``converged, max_iterations, line_search_failure, time_limit,
        interrupted, callback, numerical_error, infeasible``.
    message : str
        Human-readable reason.
    iterations : int
        Number of SQP steps taken. Alias: :attr:`nit`.
    max_violation : float
        Largest absolute constraint violation at ``x``.
    kkt_residual : float
        Scaled KKT residual at ``x`` (NaN if no QP was solved there).
    constraint_multipliers : ndarray, shape (m,)
        Multipliers ``y`` of the constraints at ``x``, sign convention of the
        Lagrangian ``f + y^T c + z^T x``: ``y_i < 0`` at an active lower bound,
        ``y_i > 0`` at an active upper bound.
    bound_multipliers : ndarray, shape (n,)
        Multipliers ``z`` of the variable bounds, same convention.
    n_active : int
        Active inequalities at ``x``: inequality rows (``c_lower < c_upper``)
        and variable bounds (``x_lower < x_upper``) within
        ``max(tol_feasibility, 100 qp_eps_abs)`` of a finite bound (the QP
        resolves activity only to its accuracy). Equality rows and fixed
        variables are not counted.
    timings : dict
        Seconds spent in ``"evaluation"`` (problem functions), ``"qp"``
        (ProxQP), ``"total"``.
    n_evaluations : int
        Number of distinct points at which the problem was evaluated.
    history : dict of ndarray
        Per-iteration arrays, keys :data:`HISTORY_FIELDS`.
    phase : str
        ``"optimize"`` or ``"feasibility"``.
    last_x : ndarray, shape (n,), or None
        The last iterate, where the run stopped (``x`` when it converged).  A run whose
        iterates all stayed outside the feasibility tolerance has its start as best iterate;
        a continuation resumes from here instead (the same start would retrace the same path).
    """

    x: np.ndarray
    objective: float
    success: bool
    status: Status
    message: str
    iterations: int
    max_violation: float
    kkt_residual: float
    constraint_multipliers: np.ndarray
    bound_multipliers: np.ndarray
    n_active: int
    timings: Mapping[str, float] = field(default_factory=dict)
    n_evaluations: int = 0
    history: Mapping[str, np.ndarray] = field(default_factory=dict)
    phase: str = "optimize"
    last_x: np.ndarray | None = None

    @property
    def fun(self) -> float:
        """Alias of :attr:`objective` (scipy name)."""
        return self.objective

    @property
    def nit(self) -> int:
        """Alias of :attr:`iterations` (scipy name)."""
        return self.iterations

    def __repr__(self) -> str:  # short, readable
        return (f"SQPResult(status={str(self.status)!r}, success={self.success}, "
                f"objective={self.objective:.10g}, iterations={self.iterations}, "
                f"max_violation={self.max_violation:.3e}, kkt_residual={self.kkt_residual:.3e})")
