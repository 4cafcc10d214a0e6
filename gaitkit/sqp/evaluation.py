"""Cached evaluation of a problem at points ``x``.

The solver asks for values at trial points and for derivatives only at accepted
points. :class:`Evaluator` keeps the last few points, so no point is evaluated
twice; when the problem has ``evaluate(x)`` it is called once per distinct point
and provides everything, otherwise values are computed eagerly and derivatives
lazily with the individual methods.
"""

from __future__ import annotations

import time
from collections import OrderedDict

import numpy as np

from .problem import Evaluation, ProblemData, as_dense

__all__ = ["Point", "Evaluator"]


class Point:
    """Problem quantities at one point ``x`` (values eager, derivatives lazy).

    Attributes
    ----------
    x : ndarray, shape (n,)
    f : float
        Objective (0 in the feasibility phase).
    c : ndarray, shape (m,)
    finite : bool
        ``f`` and ``c`` are finite.
    """

    __slots__ = ("x", "f", "c", "finite", "_g", "_jac", "_r", "_jr", "_owner")

    def __init__(self, owner: "Evaluator", x: np.ndarray) -> None:
        self._owner = owner
        self.x = x
        self._g = self._jac = self._r = self._jr = None

    @property
    def g(self) -> np.ndarray:
        """Objective gradient, shape (n,)."""
        if self._g is None:
            self._owner._derivatives(self)
        return self._g

    @property
    def jac(self) -> np.ndarray:
        """Constraint Jacobian, shape (m, n), dense."""
        if self._jac is None:
            self._owner._derivatives(self)
        return self._jac

    @property
    def residual_jacobian(self) -> np.ndarray | None:
        """Objective residual Jacobian ``J_r``, shape (p, n), or None."""
        if self._jr is None and self._owner.use_residual and self._r is not None:
            self._owner._derivatives(self)
        return self._jr

    @property
    def residual(self) -> np.ndarray | None:
        """Objective residual ``r``, shape (p,), or None."""
        return self._r

    def derivatives_finite(self) -> bool:
        """Whether the gradient and the Jacobian(s) are finite."""
        ok = bool(np.isfinite(self.g).all() and np.isfinite(self.jac).all())
        jr = self.residual_jacobian
        return ok and (jr is None or bool(np.isfinite(jr).all()))


class Evaluator:
    """Evaluate ``problem`` with a small cache keyed on the bytes of ``x``.

    Parameters
    ----------
    problem : NLPProblem
    data : ProblemData
    use_objective : bool
        False in the feasibility phase: the objective is taken as 0.
    cache_size : int
        Number of recent points kept.

    Attributes
    ----------
    time : float
        Seconds spent inside problem functions.
    n_points : int
        Number of distinct points evaluated.
    """

    def __init__(self, problem, data: ProblemData, use_objective: bool = True,
                 cache_size: int = 4) -> None:
        self.problem = problem
        self.data = data
        self.use_objective = use_objective
        # Residual use: known from objective_residual, else from the first evaluate() output.
        self.use_residual: bool | None = use_objective and data.has_residual
        if use_objective and data.has_evaluate and not data.has_residual:
            self.use_residual = None
        self.time = 0.0
        self.n_points = 0
        self._cache: OrderedDict[bytes, Point] = OrderedDict()
        self._cache_size = cache_size

    def __call__(self, x: np.ndarray) -> Point:
        """Return the :class:`Point` at ``x`` (values computed, derivatives lazy)."""
        key = x.tobytes()
        point = self._cache.get(key)
        if point is not None:
            self._cache.move_to_end(key)
            return point
        x = np.array(x, dtype=float)
        x.setflags(write=False)
        point = Point(self, x)
        t0 = time.perf_counter()
        try:
            if self.data.has_evaluate:
                self._fill(point, self.problem.evaluate(x))
            else:
                self._values(point)
        finally:
            self.time += time.perf_counter() - t0
        point.finite = bool(np.isfinite(point.f) and np.isfinite(point.c).all())
        self.n_points += 1
        self._cache[key] = point
        if len(self._cache) > self._cache_size:
            self._cache.popitem(last=False)
        return point

    # -- internals -----------------------------------------------------------------
    def _fill(self, point: Point, ev) -> None:
        n, m = self.data.n, self.data.m
        if isinstance(ev, dict):
            ev = Evaluation(**ev)
        point.c = _constraint_vector(ev.constraints, m)
        point._jac = as_dense(ev.constraints_jacobian, (m, n), "constraints_jacobian")
        if not self.use_objective:
            point.f, point._g = 0.0, np.zeros(n)
            return
        if self.use_residual is None:
            self.use_residual = ev.residual is not None
        if self.use_residual and ev.residual is not None:
            r = np.asarray(ev.residual, dtype=float).ravel()
            jr = as_dense(ev.residual_jacobian, (r.size, n), "residual_jacobian")
            point._r, point._jr = r, jr
            point.f = float(r @ r) if ev.objective is None else float(ev.objective)
            point._g = (2.0 * (jr.T @ r) if ev.objective_gradient is None
                        else np.asarray(ev.objective_gradient, float).ravel())
        else:
            if self.use_residual:
                raise ValueError("evaluate() returned no residual where it returned one before "
                                 "(or the problem has objective_residual)")
            if ev.objective is None or ev.objective_gradient is None:
                raise ValueError("evaluate() must return objective and objective_gradient "
                                 "(or a residual)")
            point.f = float(ev.objective)
            point._g = np.asarray(ev.objective_gradient, float).ravel()
        if point._g.shape != (n,):
            raise ValueError(f"objective gradient has shape {point._g.shape}, expected {(n,)}")

    def _values(self, point: Point) -> None:
        p, x = self.problem, point.x
        if self.use_residual:
            r, jr = p.objective_residual(x)
            r = np.asarray(r, dtype=float).ravel()
            point._r, point._jr = r, as_dense(jr, (r.size, self.data.n), "residual Jacobian")
            point.f = float(r @ r)
            point._g = 2.0 * (point._jr.T @ r)
        elif self.use_objective:
            point.f = float(p.objective(x))
        else:
            point.f, point._g = 0.0, np.zeros(self.data.n)
        point.c = _constraint_vector(p.constraints(x), self.data.m) if self.data.m else np.zeros(0)

    def _derivatives(self, point: Point) -> None:
        t0 = time.perf_counter()
        try:
            n, m = self.data.n, self.data.m
            if point._g is None:
                g = np.asarray(self.problem.objective_gradient(point.x), dtype=float).ravel()
                if g.shape != (n,):
                    raise ValueError(f"objective_gradient returned shape {g.shape}, expected {(n,)}")
                point._g = g
            if point._jac is None:
                point._jac = (as_dense(self.problem.constraints_jacobian(point.x), (m, n),
                                       "constraints_jacobian") if m else np.zeros((0, n)))
        finally:
            self.time += time.perf_counter() - t0


def _constraint_vector(c, m: int) -> np.ndarray:
    c = np.atleast_1d(np.asarray(c, dtype=float)).ravel()
    if c.size != m:
        raise ValueError(f"constraints returned {c.size} values, expected m={m}")
    return c
