"""The acceleration regularisation of the walking objective (WalkingSettings.acceleration_weight)."""

from __future__ import annotations

import numpy as np
import pytest

from gaitkit.model.dofs import DOF_NAMES
from gaitkit.walking.gait import GaitParameters
from gaitkit.walking.problem import ACCELERATION_COORDINATES, WalkingProblem, WalkingSettings


def _small(weight):
    return WalkingProblem(GaitParameters(), WalkingSettings(control_points=6, nodes_per_interval=2,
                                                            acceleration_weight=weight))


@pytest.fixture(scope="module")
def pair():
    """The same small physical problem without and with a large weight (the term then dominates)."""
    return _small(0.0), _small(1e-2)


@pytest.fixture(scope="module")
def point(pair):
    p = pair[0]
    rng = np.random.default_rng(11)
    return np.clip(p.initial_guess() + 0.05 * rng.standard_normal(p.n), p.x_lower, p.x_upper)


def test_defaults_per_formulation():
    assert WalkingSettings().acceleration_weight == 1e-7
    assert WalkingSettings(formulation="paper").acceleration_weight == 0.0
    assert "pelvis_tx" not in ACCELERATION_COORDINATES and "pelvis_tilt" in ACCELERATION_COORDINATES
    assert len(ACCELERATION_COORDINATES) == len(DOF_NAMES) - 3


@pytest.mark.parametrize("bad", [-1e-7, float("nan"), float("inf"), True, "1e-7"])
def test_bad_weight_is_refused_by_name(bad):
    with pytest.raises(ValueError, match="acceleration_weight must be a non-negative number"):
        WalkingSettings(acceleration_weight=bad)


def test_term_is_the_trapezoidal_integral_of_the_squared_rotational_accelerations(pair, point):
    """Independent of the residual assembly: the spline's second derivative from the basis at the
    nodes, squared, summed over the rotations, integrated by the trapezoidal rule."""
    bare, reg = pair
    lam = reg.settings.acceleration_weight
    P = reg.control_points(point)
    cdd = reg.basis.evaluate(P, reg.t_nodes)[2]
    rot = [DOF_NAMES.index(n) for n in ACCELERATION_COORDINATES]
    expected = lam * np.trapezoid((cdd[:, rot] ** 2).sum(axis=1), reg.t_nodes)
    terms = reg.objective_terms(point)
    assert terms["acceleration"] == pytest.approx(expected, rel=1e-12)
    assert terms["acceleration"] > 1.0 and terms["effort"] > 0   # the test point exercises the term
    # the effort is unchanged by the weight, and the objective is the sum of the two terms
    assert terms["effort"] == pytest.approx(bare.objective(point), rel=1e-12)
    assert bare.objective_terms(point)["acceleration"] == 0.0
    assert reg.objective(point) == pytest.approx(terms["effort"] + terms["acceleration"], rel=1e-12)


def test_translations_and_uniform_rotation_rates_cost_nothing(pair, point):
    """Accelerating the pelvis translations, or adding a constant angular velocity to a joint
    (c'' unchanged), leaves the term as it is."""
    reg = pair[1]
    P = reg.control_points(point)
    base = reg.objective_terms(point)["acceleration"]
    # c(t) + a + b t is reproduced exactly by a cubic spline: fit it on a dense grid
    ts = np.linspace(0.0, reg.gait_params.duration, 200)
    c = reg.basis.evaluate(P, ts)[0]
    shifted = c.copy()
    shifted[:, DOF_NAMES.index("pelvis_ty")] += 0.3 * ts ** 2   # a vertical acceleration of the pelvis
    shifted[:, DOF_NAMES.index("knee_angle_r")] += 0.05 + 0.2 * ts
    Q = reg.basis.fit(ts, shifted)
    xq = Q.reshape(-1)[reg.free]
    assert reg.objective_terms(xq)["acceleration"] == pytest.approx(base, rel=1e-9)
    # while an angular acceleration of the knee does cost
    shifted[:, DOF_NAMES.index("knee_angle_r")] += 0.5 * ts ** 2
    xr = reg.basis.fit(ts, shifted).reshape(-1)[reg.free]
    assert reg.objective_terms(xr)["acceleration"] > base


def test_gradient_and_residual_jacobian_against_finite_differences(pair, point):
    reg = pair[1]
    r, Jr = reg.objective_residual(point)
    g = reg.objective_gradient(point)
    np.testing.assert_allclose(g, 2 * Jr.T @ r)
    k = reg._acceleration_jac.shape[0]
    assert k == reg.t_nodes.size * len({i % len(DOF_NAMES) for i in reg.free}
                                       & {DOF_NAMES.index(n) for n in ACCELERATION_COORDINATES})
    # the regularisation's residuals (the last k) against central differences, column by column
    h = 1e-6
    fd = np.empty((k, reg.n))
    for j in range(reg.n):
        e = np.zeros(reg.n)
        e[j] = h
        fd[:, j] = (reg.objective_residual(point + e)[0][-k:] - reg.objective_residual(point - e)[0][-k:]) / (2 * h)
    np.testing.assert_allclose(Jr[-k:], fd, atol=1e-7 * np.abs(fd).max(), rtol=0)
    assert np.abs(fd).max() > 0
    # they are linear in x: their Jacobian is the same elsewhere
    other = np.clip(point + 0.03, reg.x_lower, reg.x_upper)
    np.testing.assert_array_equal(reg.objective_residual(other)[1][-k:], Jr[-k:])
