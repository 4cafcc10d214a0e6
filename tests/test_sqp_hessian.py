"""The quasi-Newton part of the QP Hessian (gaitkit.sqp.hessian): secant conditions, the floor
along negative curvature, positive definiteness, and no growth under persistent negative
curvature; and the trust-radius update that goes with it."""

from types import SimpleNamespace

import numpy as np
import pytest

from gaitkit.sqp.hessian import HessianModel

N, M, P = 6, 3, 5


def _point(x, jac, jr, r, g=None):
    return SimpleNamespace(x=np.asarray(x, float), jac=jac, residual_jacobian=jr, residual=r,
                           g=np.zeros(len(x)) if g is None else g)


def _pair(rng, s, sign):
    """Two points ``x``, ``x + s`` whose structured Gauss-Newton secant (multipliers 1) is
    ``sign * K s`` for a random positive definite K, plus that secant."""
    k = rng.standard_normal((N, N))
    k = k @ k.T + N * np.eye(N)
    target = sign * (k @ s)
    jac0 = rng.standard_normal((M, N))
    y = np.ones(M)
    # choose the new constraint Jacobian so that (J+ - J)^T y = target (residual part zero)
    jac1 = jac0 + np.outer(y, target) / (y @ y)
    jr = rng.standard_normal((P, N))
    r = rng.standard_normal(P)
    x0 = rng.standard_normal(N)
    return _point(x0, jac0, jr, r), _point(x0 + s, jac1, jr, r), y, target


def test_positive_correction_curvature_is_a_plain_bfgs_update():
    rng = np.random.default_rng(0)
    model = HessianModel(N, "gauss-newton")
    s = rng.standard_normal(N)
    old, new, y, target = _pair(rng, s, +1.0)
    model.update(old, new, y)
    np.testing.assert_allclose(model.B @ s, target, rtol=1e-10, atol=1e-12)   # secant, undamped
    assert model.n_damped == 0 and model.n_floored == 0
    assert np.linalg.eigvalsh(model.B).min() > 0


def test_weak_positive_curvature_is_no_longer_damped():
    """b0 s^T s < s^T y# < 0.2 s^T B s: the regime Powell damping used to blend; now the plain
    update, so B's curvature along s drops to s^T y# at once (damping: at most 5x per step)."""
    rng = np.random.default_rng(6)
    model = HessianModel(N, "gauss-newton")
    s = rng.standard_normal(N)
    old, new, y, _ = _pair(rng, s, +1.0)
    model.update(old, new, y)
    sbs = s @ model.B @ s
    k = 0.01 * sbs / (s @ s)                      # weak, still above the floor b0
    assert k > model._b0
    jac0 = rng.standard_normal((M, N))
    y = np.ones(M)
    target = k * s
    jr, r = rng.standard_normal((P, N)), rng.standard_normal(P)
    x0 = rng.standard_normal(N)
    model.update(_point(x0, jac0, jr, r), _point(x0 + s, jac0 + np.outer(y, target) / (y @ y), jr, r), y)
    assert model.n_damped == 0 and model.n_floored == 0
    assert s @ model.B @ s == pytest.approx(0.01 * sbs, rel=1e-8)
    np.testing.assert_allclose(model.B @ s, target, rtol=1e-8, atol=1e-14)


def test_secants_nearly_orthogonal_to_the_step_keep_b_positive_definite():
    """A secant with s^T y# barely above the floor but a large part orthogonal to s adds an
    eigenvalue ~|y#|^2 / s^T y# and can leave B indefinite by rounding; the angle test floors the
    worst of them and the Cholesky test resets B, so the QP Hessian stays definite."""
    rng = np.random.default_rng(7)
    model = HessianModel(N, "gauss-newton")
    for _ in range(300):
        s = rng.standard_normal(N)
        ortho = rng.standard_normal(N)
        ortho -= (ortho @ s) / (s @ s) * s
        target = 10 ** rng.uniform(2, 6) * ortho + 2.0 * model._b0 * s   # s^T y# = 2 b0 s^T s, |y#| huge
        jac0 = rng.standard_normal((M, N))
        y = np.ones(M)
        jr, r = rng.standard_normal((P, N)), rng.standard_normal(P)
        x0 = rng.standard_normal(N)
        model.update(_point(x0, jac0, jr, r), _point(x0 + s, jac0 + np.outer(y, target) / (y @ y), jr, r), y)
        w = np.linalg.eigvalsh(model.B)
        assert w.min() >= -1e-12 * w.max()                  # semidefinite up to rounding
        h = model.matrix(_point(x0, None, jr, r))
        assert np.linalg.eigvalsh(h).min() > 0               # the QP Hessian stays definite
    assert model.n_floored > 0


def test_negative_correction_curvature_returns_b_to_its_floor_along_the_step():
    rng = np.random.default_rng(1)
    model = HessianModel(N, "gauss-newton")
    s = rng.standard_normal(N)
    old, new, y, _ = _pair(rng, s, +1.0)
    model.update(old, new, y)                       # B learns curvature along s ...
    assert s @ model.B @ s > 100 * model._b0 * (s @ s)
    old, new, y, _ = _pair(rng, s, -1.0)
    model.update(old, new, y)                       # ... which the Lagrangian then no longer has
    assert model.n_floored == 1
    np.testing.assert_allclose(model.B @ s, model._b0 * s, rtol=1e-8, atol=1e-14)
    assert np.linalg.eigvalsh(model.B).min() > 0


def test_persistent_negative_curvature_never_inflates_b():
    """The Powell-damped update of s^T y <= 0 inflated B along B s step after step (measured
    1e13-fold on the walking problem); the floor update replaces B's eigenvalue along s by b0,
    so the largest eigenvalue never grows beyond max(largest, b0)."""
    rng = np.random.default_rng(2)
    model = HessianModel(N, "gauss-newton")
    for _ in range(3):                              # some positive curvature first
        s = rng.standard_normal(N)
        model.update(*_pair(rng, s, +1.0)[:3])
    top = np.linalg.eigvalsh(model.B).max()
    for k in range(200):
        s = rng.standard_normal(N)
        model.update(*_pair(rng, s, -1.0)[:3])
        w = np.linalg.eigvalsh(model.B)
        assert w.min() > 0
        assert w.max() <= max(top, model._b0) * (1 + 1e-10)   # one eigenvalue replaced by b0
    assert model.n_floored == 200


def test_proximal_base_uses_the_same_floor():
    rng = np.random.default_rng(3)
    model = HessianModel(N, "proximal", proximal=2.0)
    s = rng.standard_normal(N)
    old, new, y, _ = _pair(rng, s, -1.0)
    model.update(old, new, y)
    np.testing.assert_allclose(model.B @ s, model._b0 * s, rtol=1e-8, atol=1e-14)
    h = model.matrix(new)
    assert np.allclose(h, h.T) and np.linalg.eigvalsh(h).min() > 0


def test_pure_bfgs_is_still_powell_damped():
    rng = np.random.default_rng(4)
    model = HessianModel(N, "none", damping=0.2)
    s1 = rng.standard_normal(N)
    x0 = rng.standard_normal(N)
    g0 = rng.standard_normal(N)
    model.update(_point(x0, np.zeros((0, N)), None, None, g0),
                 _point(x0 + s1, np.zeros((0, N)), None, None, g0 + 3.0 * s1), np.zeros(0))
    s = rng.standard_normal(N)
    sbs = s @ model.B @ s
    model.update(_point(x0, np.zeros((0, N)), None, None, g0),
                 _point(x0 + s, np.zeros((0, N)), None, None, g0 - s), np.zeros(0))   # s^T y < 0
    assert model.n_damped == 1
    assert s @ model.B @ s == pytest.approx(0.2 * sbs, rel=1e-8)
    assert np.linalg.eigvalsh(model.B).min() > 0


def test_gauss_newton_matrix_adds_the_exact_part():
    rng = np.random.default_rng(5)
    model = HessianModel(N, "gauss-newton", regularization=0.0)
    jr = rng.standard_normal((P, N))
    h = model.matrix(_point(np.zeros(N), None, jr, np.zeros(P)))
    np.testing.assert_allclose(h, 2.0 * jr.T @ jr + model._b0 * np.eye(N), rtol=1e-12, atol=1e-14)


def test_trust_radius_halves_after_a_cut_step_and_grows_by_a_quarter_after_a_full_one():
    """The line-search-driven radius update (SQPSettings.trust_region): x2 / /4 made the walking
    problem's radius oscillate; now /2 after alpha < 0.5 and x1.25 after a full step at the radius."""
    from gaitkit.sqp import SQPSettings
    from gaitkit.sqp.solver import _SQP

    me = SimpleNamespace(s=SQPSettings(), qps=SimpleNamespace(radius=1.0))
    step = SimpleNamespace(d=np.array([0.3, -0.8, 0.1]))
    assert _SQP._adapt_radius(me, 0.2, step) == " t-"
    assert me.qps.radius == pytest.approx(0.4)             # min(1.0, 0.8) / 2
    step = SimpleNamespace(d=np.array([0.0, 0.39, 0.0]))
    assert _SQP._adapt_radius(me, 1.0, step) == " t+"
    assert me.qps.radius == pytest.approx(0.5)             # 0.4 * 1.25
    assert _SQP._adapt_radius(me, 1.0, SimpleNamespace(d=np.array([0.1]))) == ""   # short step: kept
    assert me.qps.radius == pytest.approx(0.5)
