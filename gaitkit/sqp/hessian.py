"""Hessian approximations for the QP subproblems.

The QP Hessian is ``H = base(x) + B + delta I``:

* ``base`` is the exactly known part: ``2 J_r^T J_r`` (Gauss-Newton, when the
  objective is a sum of squares), ``sigma I`` (feasibility phase: proximal term
  replacing the objective) or 0 (pure quasi-Newton);
* ``B`` is a BFGS approximation of the rest of the Lagrangian Hessian, updated with
  the structured secant ``y# = grad_x L(x+, y) - grad_x L(x, y) - (exact part)``; for
  Gauss-Newton that is ``2 (J_r+ - J_r)^T r+ + (J+ - J)^T y`` (Dennis, Gay & Welsch
  1981).
* When ``B`` is only a correction (Gauss-Newton or proximal base) it starts at
  ``b0 I`` with ``b0 = 1e-4`` (no Shanno-Phua scaling, which would bias every
  direction) and each update keeps it positive definite without Powell damping:
  with ``s^T y# > b0 s^T s`` and ``s^T y# > 1e-8 |s| |y#|`` the plain BFGS
  update; otherwise (the correction's
  curvature along ``s`` is negative or negligible: the exact part already has
  all of it) the update with ``y# = b0 s``, which sets ``B``'s curvature along
  ``s`` back to the floor ``b0``.  The earlier rules both measured worse on the
  walking problem: skipping such updates left ``B`` with curvature it had picked
  up earlier that the Lagrangian no longer has (steps too short, a linearly
  converging tail: KKT 8.6e-3 -> 1e-3 over 150 full steps at the paper's size),
  and Powell damping (``s^T y# >= 0.2 s^T B s``) lowers ``B`` along ``s`` by at
  most a factor 5 per step; damping ``s^T y# <= 0`` even inflates ``B`` along
  ``B s`` (``||B||`` grew 1e13-fold).  The angle test keeps an update with a secant
  nearly orthogonal to ``s`` (eigenvalue ``~|y#|^2 / s^T y#``) from making ``B``
  indefinite by rounding; a Cholesky test after each update resets ``B`` if it did.  The pure quasi-Newton ``B`` (no exact
  part) starts at ``I``, Shanno-Phua-scaled at the first update, and is
  Powell-damped (threshold ``damping``).  ``B`` is reset when it is not
  numerically positive definite (Cholesky) or its diagonal spreads by more than 1e12;
* ``delta = hessian_regularization * max(1, max|diag|)``.
"""

from __future__ import annotations

import math

import numpy as np

from .evaluation import Point

__all__ = ["HessianModel"]

_MAX_DIAG_RATIO = 1e12   # reset B when its diagonal spreads further than this


class HessianModel:
    """Quasi-Newton model ``H = base + B + delta I``.

    Parameters
    ----------
    n : int
        Number of variables.
    base : {"gauss-newton", "proximal", "none"}
        Exactly known part, see module docstring.
    damping : float
        Powell damping threshold (0.2 classically) of the pure quasi-Newton ``B``.
    regularization : float
        Relative diagonal shift ``delta``.
    proximal : float
        ``sigma`` for ``base="proximal"``.
    """

    def __init__(self, n: int, base: str, damping: float = 0.2, regularization: float = 1e-8,
                 proximal: float = 1.0) -> None:
        if base not in ("gauss-newton", "proximal", "none"):
            raise ValueError(f"unknown Hessian base {base!r}")
        self.n, self.base = n, base
        self.damping, self.regularization, self.proximal = damping, regularization, proximal
        self.n_updates = 0
        self.n_damped = 0
        self.n_floored = 0
        self.reset()

    def reset(self) -> None:
        """Restore ``B`` to its initial scaled identity (rescaled at the next update)."""
        self._b0 = 1.0 if self.base == "none" else 1e-4 * (self.proximal if self.base == "proximal"
                                                          else 1.0)
        self.B = np.eye(self.n) * self._b0
        self._fresh = True

    @property
    def is_fresh(self) -> bool:
        """True when ``B`` has not been updated since the last reset."""
        return self._fresh

    def matrix(self, point: Point) -> np.ndarray:
        """Return the QP Hessian ``H`` at ``point``, shape (n, n), symmetric positive definite."""
        if self.base == "gauss-newton":
            jr = point.residual_jacobian
            h = 2.0 * (jr.T @ jr)
            h += self.B
        elif self.base == "proximal":
            h = self.B + self.proximal * np.eye(self.n)
        else:
            h = self.B.copy()
        d = h.diagonal()
        delta = self.regularization * max(1.0, float(np.max(np.abs(d))))
        h[np.diag_indices_from(h)] += delta
        return h

    def update(self, old: Point, new: Point, y: np.ndarray) -> None:
        """BFGS update of ``B`` with the step ``new.x - old.x`` (see the module docstring).

        Parameters
        ----------
        old, new : Point
            Points before and after the step (derivatives are evaluated).
        y : ndarray, shape (m,)
            Constraint multipliers used in the Lagrangian.
        """
        s = new.x - old.x
        ss = float(s @ s)
        if ss <= 1e-300:
            return
        sec = np.zeros(self.n)
        if y.size:
            sec += (new.jac - old.jac).T @ y
        if self.base == "gauss-newton":
            sec += 2.0 * ((new.residual_jacobian - old.residual_jacobian).T @ new.residual)
        elif self.base == "none":
            sec += new.g - old.g
        sy = float(s @ sec)
        if not np.isfinite(sy):
            return
        if self._fresh:
            # Shanno-Phua scaling of the initial matrix (only with positive curvature). Not
            # for a correction B: a uniform scale would bias every direction of H.
            yy = float(sec @ sec)
            if self.base == "none" and sy > 1e-12 * np.sqrt(ss * yy) and yy > 0:
                self.B = np.eye(self.n) * (yy / sy)
            self._fresh = False
        bs = self.B @ s
        sbs = float(s @ bs)
        if sbs <= 0 or not np.isfinite(sbs):
            self.reset()
            return
        if self.base != "none":
            if sy <= self._b0 * ss or sy <= 1e-8 * math.sqrt(ss * float(sec @ sec)):
                # The correction's curvature along s is negative or negligible: the exact part
                # has all of it.  Update with y# = b0 s, which returns B's curvature along s to
                # the floor b0 (skipping would keep curvature the Lagrangian no longer has).
                sec = self._b0 * s
                sy = self._b0 * ss
                self.n_floored += 1
        elif sy < self.damping * sbs:
            theta = (1.0 - self.damping) * sbs / (sbs - sy)
            sec = theta * sec + (1.0 - theta) * bs
            sy = float(s @ sec)
            self.n_damped += 1
        self.B += np.outer(sec, sec / sy) - np.outer(bs, bs / sbs)
        self.B = 0.5 * (self.B + self.B.T)
        self.n_updates += 1
        diag = self.B.diagonal()
        if not (diag.min() > 0 and diag.max() <= _MAX_DIAG_RATIO * diag.min()):
            self.reset()    # ill-conditioned beyond use
            return
        try:
            np.linalg.cholesky(self.B)
        except np.linalg.LinAlgError:
            self.reset()    # lost definiteness by rounding
