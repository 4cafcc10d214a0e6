"""Problem interface of the SQP solver.

A problem is any object with the attributes and methods of :class:`NLPProblem`::

    minimise    f(x)
    subject to  c_lower <= c(x) <= c_upper      (m rows; equality where lower == upper)
                x_lower <= x    <= x_upper      (n variables)

Infinite bounds are allowed. Two optional methods make the solver faster:

``objective_residual(x) -> (r, J_r)``
    The objective is the plain sum of squares ``f(x) = r(x) . r(x)`` (weights
    folded into ``r``, e.g. quadrature of squared normalised torques), so the
    Gauss-Newton Hessian ``2 J_r^T J_r`` is available. When present it is used
    instead of ``objective``/``objective_gradient``.
``evaluate(x) -> Evaluation``
    Everything at ``x`` in one pass (one dynamics sweep). When present the
    solver calls it exactly once per distinct point and nothing else.

Jacobians are dense ``(m, n)`` arrays; scipy.sparse matrices are densified.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Protocol, runtime_checkable

import numpy as np

__all__ = ["NLPProblem", "Evaluation", "FunctionProblem", "ProblemData", "as_dense"]


@runtime_checkable
class NLPProblem(Protocol):
    """Structural type of a problem accepted by :func:`gaitkit.sqp.solve`.

    Attributes
    ----------
    n : int
        Number of variables.
    x_lower, x_upper : ndarray, shape (n,)
        Variable bounds, ``-inf``/``+inf`` allowed.
    c_lower, c_upper : ndarray, shape (m,)
        Constraint bounds; a row with ``c_lower == c_upper`` is an equality.
    """

    n: int
    x_lower: np.ndarray
    x_upper: np.ndarray
    c_lower: np.ndarray
    c_upper: np.ndarray

    def objective(self, x: np.ndarray) -> float:
        """Objective ``f(x)``."""

    def objective_gradient(self, x: np.ndarray) -> np.ndarray:
        """Gradient of ``f``, shape (n,)."""

    def constraints(self, x: np.ndarray) -> np.ndarray:
        """Constraint values ``c(x)``, shape (m,)."""

    def constraints_jacobian(self, x: np.ndarray) -> np.ndarray:
        """Constraint Jacobian, shape (m, n) (dense or scipy.sparse)."""


@dataclass(frozen=True)
class Evaluation:
    """All problem quantities at one point, as returned by ``problem.evaluate(x)``.

    Attributes
    ----------
    constraints : ndarray, shape (m,)
    constraints_jacobian : ndarray or sparse matrix, shape (m, n)
    objective : float, optional
        May be omitted when ``residual`` is given (then ``r . r``).
    objective_gradient : ndarray, shape (n,), optional
        May be omitted when ``residual_jacobian`` is given (then ``2 J_r^T r``).
    residual : ndarray, shape (p,), optional
        Objective residual, ``f = r . r``; enables the Gauss-Newton Hessian.
    residual_jacobian : ndarray, shape (p, n), optional
    """

    constraints: np.ndarray
    constraints_jacobian: np.ndarray
    objective: float | None = None
    objective_gradient: np.ndarray | None = None
    residual: np.ndarray | None = None
    residual_jacobian: np.ndarray | None = None


def as_dense(matrix, shape: tuple[int, int], name: str) -> np.ndarray:
    """Return ``matrix`` as a C-contiguous float array of the given shape.

    Parameters
    ----------
    matrix : array_like or scipy.sparse matrix
    shape : (rows, cols)
    name : str
        Used in the error message.

    Raises
    ------
    ValueError
        If the shape does not match.
    """
    if hasattr(matrix, "toarray") and not isinstance(matrix, np.ndarray):
        matrix = matrix.toarray()
    out = np.ascontiguousarray(matrix, dtype=float)
    if out.ndim == 1 and shape[0] == 1:
        out = out.reshape(1, -1)
    if out.shape != shape:
        if out.size == 0 and 0 in shape:
            return np.zeros(shape)
        raise ValueError(f"{name} has shape {out.shape}, expected {shape}")
    return out


class FunctionProblem:
    """Concrete :class:`NLPProblem` built from plain callables.

    Parameters
    ----------
    n : int
        Number of variables.
    objective : callable, optional
        ``f(x) -> float``. Optional when ``objective_residual`` is given;
        without both the objective is zero.
    objective_gradient : callable, optional
        ``g(x) -> (n,)``.
    constraints : callable, optional
        ``c(x) -> (m,)``.
    constraints_jacobian : callable, optional
        ``J(x) -> (m, n)``.
    c_lower, c_upper : array_like, shape (m,), optional
        Constraint bounds (default: no constraints, ``m = 0``).
    x_lower, x_upper : array_like, shape (n,), optional
        Variable bounds (default unbounded).
    objective_residual : callable, optional
        ``x -> (r, J_r)`` with ``f = r . r``.
    """

    def __init__(self, n: int, objective: Callable | None = None,
                 objective_gradient: Callable | None = None,
                 constraints: Callable | None = None,
                 constraints_jacobian: Callable | None = None,
                 c_lower=None, c_upper=None, x_lower=None, x_upper=None,
                 objective_residual: Callable | None = None) -> None:
        self.n = int(n)
        self.x_lower = np.full(self.n, -np.inf) if x_lower is None else np.asarray(x_lower, float)
        self.x_upper = np.full(self.n, np.inf) if x_upper is None else np.asarray(x_upper, float)
        if c_lower is None and c_upper is None:
            c_lower = c_upper = np.zeros(0)
        self.c_lower = np.atleast_1d(np.asarray(c_lower, float))
        self.c_upper = np.atleast_1d(np.asarray(c_upper, float))
        self._f, self._g = objective, objective_gradient
        self._c, self._jc = constraints, constraints_jacobian
        if objective_residual is not None:
            self.objective_residual = objective_residual
        if self.c_lower.size and (constraints is None or constraints_jacobian is None):
            raise ValueError("constraints and constraints_jacobian are required when m > 0")

    def objective(self, x: np.ndarray) -> float:
        if self._f is None:
            if hasattr(self, "objective_residual"):
                r, _ = self.objective_residual(x)
                return float(np.dot(r, r))
            return 0.0
        return float(self._f(x))

    def objective_gradient(self, x: np.ndarray) -> np.ndarray:
        if self._g is None:
            if hasattr(self, "objective_residual"):
                r, jr = self.objective_residual(x)
                return 2.0 * (as_dense(jr, (np.size(r), self.n), "residual Jacobian").T @ r)
            if self._f is None:
                return np.zeros(self.n)
            raise ValueError("objective_gradient is required")
        return np.asarray(self._g(x), float)

    def constraints(self, x: np.ndarray) -> np.ndarray:
        if self._c is None:
            return np.zeros(0)
        return np.atleast_1d(np.asarray(self._c(x), float))

    def constraints_jacobian(self, x: np.ndarray) -> np.ndarray:
        if self._jc is None:
            return np.zeros((0, self.n))
        return self._jc(x)


@dataclass(frozen=True)
class ProblemData:
    """Validated, immutable copy of a problem's dimensions and bounds.

    Attributes
    ----------
    n, m : int
    x_lower, x_upper : ndarray, shape (n,)
    c_lower, c_upper : ndarray, shape (m,)
    eq : ndarray of int
        Equality rows (``c_lower == c_upper``, finite).
    ineq : ndarray of int
        Inequality rows with at least one finite bound.
    has_residual, has_evaluate : bool
    """

    n: int
    m: int
    x_lower: np.ndarray
    x_upper: np.ndarray
    c_lower: np.ndarray
    c_upper: np.ndarray
    eq: np.ndarray
    ineq: np.ndarray
    has_residual: bool
    has_evaluate: bool

    @classmethod
    def from_problem(cls, problem) -> "ProblemData":
        """Validate ``problem`` and copy its bounds.

        Raises
        ------
        ValueError
            On a wrong length, NaN bound or ``lower > upper`` (the index and
            values are named).
        """
        for attr in ("n", "x_lower", "x_upper", "c_lower", "c_upper"):
            if not hasattr(problem, attr):
                raise ValueError(f"problem lacks attribute {attr!r}")
        n = int(problem.n)
        if n <= 0:
            raise ValueError(f"problem.n must be positive, got {problem.n!r}")
        xl = _vector(problem.x_lower, n, "x_lower")
        xu = _vector(problem.x_upper, n, "x_upper")
        cl = np.atleast_1d(np.asarray(problem.c_lower, dtype=float)).ravel().copy()
        m = cl.size
        cu = _vector(problem.c_upper, m, "c_upper")
        _check_order(xl, xu, "x")
        _check_order(cl, cu, "c")
        finite_row = np.isfinite(cl) | np.isfinite(cu)
        eq = np.flatnonzero(cl == cu)
        ineq = np.flatnonzero((cl != cu) & finite_row)
        for a in (xl, xu, cl, cu, eq, ineq):
            a.setflags(write=False)
        return cls(n=n, m=m, x_lower=xl, x_upper=xu, c_lower=cl, c_upper=cu, eq=eq, ineq=ineq,
                   has_residual=callable(getattr(problem, "objective_residual", None)),
                   has_evaluate=callable(getattr(problem, "evaluate", None)))


def _vector(value, size: int, name: str) -> np.ndarray:
    out = np.atleast_1d(np.asarray(value, dtype=float)).ravel().copy()
    if out.size != size:
        raise ValueError(f"{name} has length {out.size}, expected {size}")
    return out


def _check_order(lower: np.ndarray, upper: np.ndarray, name: str) -> None:
    bad = np.flatnonzero(np.isnan(lower) | np.isnan(upper))
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"{name}_lower[{i}]={float(lower[i])!r} / {name}_upper[{i}]={float(upper[i])!r}: NaN bound")
    bad = np.flatnonzero(lower > upper)
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"{name}_lower[{i}]={float(lower[i])!r} > {name}_upper[{i}]={float(upper[i])!r}")
    bad = np.flatnonzero((lower == np.inf) | (upper == -np.inf))
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"{name}_lower[{i}]={float(lower[i])!r} / {name}_upper[{i}]={float(upper[i])!r}: "
                         "bound excludes every finite value")
