"""Constraint violation, l1 merit function and KKT residual (all vectorised)."""

from __future__ import annotations

import numpy as np

__all__ = ["violation", "kkt_residual", "count_active"]


def violation(c: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> tuple[float, float]:
    """Violation of ``lower <= c <= upper``.

    Parameters
    ----------
    c, lower, upper : ndarray, shape (m,)

    Returns
    -------
    max_violation : float
        ``max_i dist(c_i, [lower_i, upper_i])`` (0 for ``m = 0``).
    l1_violation : float
        ``sum_i dist(c_i, [lower_i, upper_i])``.
    """
    if c.size == 0:
        return 0.0, 0.0
    dist = np.maximum(lower - c, 0.0) + np.maximum(c - upper, 0.0)
    return float(dist.max()), float(dist.sum())


def _complementarity(mult: np.ndarray, value: np.ndarray, lower: np.ndarray,
                     upper: np.ndarray) -> float:
    """``max_i |mult_i| * min(1, gap_i)``, gap to the bound the sign of mult_i selects."""
    if mult.size == 0:
        return 0.0
    gap = np.where(mult < 0, value - lower, upper - value)
    gap = np.minimum(np.abs(gap), 1.0)     # inf -> 1: a multiplier on a missing bound
    gap[lower == upper] = 0.0              # equalities: no complementarity
    return float(np.max(np.abs(mult) * gap))


def kkt_residual(g: np.ndarray, jac: np.ndarray, y: np.ndarray, z: np.ndarray,
                 c: np.ndarray, c_lower: np.ndarray, c_upper: np.ndarray,
                 x: np.ndarray, x_lower: np.ndarray, x_upper: np.ndarray) -> float:
    """Scaled KKT residual of the NLP at ``x`` with multipliers ``(y, z)``.

    ``max(stationarity, complementarity)`` with

    * stationarity ``||g + J^T y + z||_inf / max(1, ||g||_inf)``;
    * complementarity ``max_i |y_i| min(1, gap_i) / max(1, ||(y, z)||_inf)``, where
      ``gap_i`` is the distance of ``c_i`` (or ``x_i``) to the bound selected by the
      sign of the multiplier (negative: lower, positive: upper); same for bounds.

    Parameters
    ----------
    g : ndarray, shape (n,)
    jac : ndarray, shape (m, n)
    y : ndarray, shape (m,)
    z : ndarray, shape (n,)
    c, c_lower, c_upper : ndarray, shape (m,)
    x, x_lower, x_upper : ndarray, shape (n,)

    Returns
    -------
    float
    """
    grad_l = g + z
    if y.size:
        grad_l = grad_l + jac.T @ y
    stat = float(np.max(np.abs(grad_l))) / max(1.0, float(np.max(np.abs(g))))
    scale = max(1.0, float(np.max(np.abs(z))), float(np.max(np.abs(y))) if y.size else 0.0)
    comp = max(_complementarity(y, c, c_lower, c_upper), _complementarity(z, x, x_lower, x_upper))
    return max(stat, comp / scale)


def count_active(c: np.ndarray, c_lower: np.ndarray, c_upper: np.ndarray, ineq: np.ndarray,
                 x: np.ndarray, x_lower: np.ndarray, x_upper: np.ndarray, tol: float) -> int:
    """Number of active inequalities (rows in ``ineq`` and non-fixed bounds) within ``tol``.

    Parameters
    ----------
    c, c_lower, c_upper : ndarray, shape (m,)
    ineq : ndarray of int
        Inequality rows (``c_lower < c_upper``).
    x, x_lower, x_upper : ndarray, shape (n,)
    tol : float

    Returns
    -------
    int
    """
    ci, li, ui = c[ineq], c_lower[ineq], c_upper[ineq]
    rows = int(np.count_nonzero((np.abs(ci - li) <= tol) | (np.abs(ui - ci) <= tol)))
    free = x_lower < x_upper
    at = (np.abs(x - x_lower) <= tol) | (np.abs(x_upper - x) <= tol)
    return rows + int(np.count_nonzero(at & free))
