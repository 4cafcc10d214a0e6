"""The composite-step (normal-step) targets of the normal QP, gaitkit.sqp.qp.

The situation they exist for: an ill-conditioned equality Jacobian whose small violation
needs a step far beyond the trust region, so the plain QP is inconsistent.  Checked here
on a small problem against properties that must hold whatever ProxQP does: d = theta n is
feasible for the targets, the targets make the QP consistent, no row gets worse, and with
a radius that does not cut the correction nothing changes.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from gaitkit.sqp import FunctionProblem, SQPSettings
from gaitkit.sqp.merit import violation
from gaitkit.sqp.problem import ProblemData
from gaitkit.sqp.qp import QPPaths, QPStep, SubproblemSolver

EPS = 1e-3  # near-dependence of the two equality rows


def _data(x_lower=None, x_upper=None):
    # two equality rows with nearly parallel gradients, one inequality row x0 + x2 <= 1
    # (the functions are never called: the QP layer only reads the dimensions and bounds)
    p = FunctionProblem(3, constraints=lambda x: np.zeros(3), constraints_jacobian=lambda x: np.zeros((3, 3)),
                        c_lower=[0.0, 0.0, -np.inf], c_upper=[0.0, 0.0, 1.0],
                        x_lower=x_lower, x_upper=x_upper)
    return ProblemData.from_problem(p)


def _qp():
    J = np.array([[1.0, 1.0, 0.0], [1.0, 1.0 + EPS, 0.0], [1.0, 0.0, 1.0]])
    # rows violated by 1e-4 and 2e-4: fixing both exactly needs |d_1| ~ 0.1 (1e-4 / EPS)
    c = np.array([1e-4, 2e-4, 0.0])
    return np.eye(3), np.array([0.0, 0.0, 1.0]), c, J


def _solve_at_zero(normal_step: bool, radius: float = 0.01):
    """The QP of :func:`_qp` at x = 0 with the given trust radius: (data, solver, c, step)."""
    data = _data()
    H, g, c, J = _qp()
    qps = SubproblemSolver(data, SQPSettings(), QPPaths(composite_step=normal_step))
    qps.radius = radius
    return data, qps, c, qps.solve(H, g, c, J, np.zeros(3))


def test_plain_qp_is_inconsistent_inside_a_small_trust_region():
    _, qps, _, step = _solve_at_zero(normal_step=False)
    assert not qps.consistent(step)
    # with the equality rows eliminated (the default) the reduced QP runs to its limit and the
    # plain QP decides: ProxQP's infeasibility verdict, as without the reduction
    assert step.status == "primal_infeasible"
    assert qps._normal.used_plain


def test_normal_step_targets_make_the_qp_consistent_and_reduce_the_violation():
    data, qps, c, step = _solve_at_zero(normal_step=True)
    assert step.target_max is not None
    assert qps.consistent(step) and step.status == "solved"
    assert np.max(np.abs(step.d)) <= 0.01 + 1e-12
    v0 = violation(c, data.c_lower, data.c_upper)[1]
    # the QP meets its targets, and they lie strictly between "do nothing" and "fix all"
    assert step.lin_l1 < v0
    assert step.lin_l1 > 0.0


def test_normal_step_is_feasible_for_its_own_targets():
    data = _data()
    H, g, c, J = _qp()
    qps = SubproblemSolver(data, SQPSettings())
    qps.radius = 0.01
    A, C = J[data.eq], J[data.ineq]
    b, l, u = qps._bounds(c)
    lb, ub = qps.step_box(np.zeros(3))
    b2, l2, u2 = qps._composite_targets(A, C, b, l, u, lb, ub)
    # rebuild n from the targets: b2 = A n with n in the row space of A, inside the box
    n = np.linalg.lstsq(A, b2, rcond=None)[0]
    assert np.all(n >= lb - 1e-12) and np.all(n <= ub + 1e-12)
    assert np.allclose(A @ n, b2, atol=1e-12)
    cn = C @ n
    assert np.all(cn >= l2 - 1e-12) and np.all(cn <= u2 + 1e-12)
    # no row worse than at d = 0: the inequality row was satisfied and still is, un-loosened
    assert np.array_equal(l2, l) and np.array_equal(u2, u)
    assert np.all(np.abs(b2 - b) <= np.abs(b))


def test_targets_unchanged_when_the_trust_region_does_not_cut():
    for radius in (math.inf, 10.0):
        s1 = _solve_at_zero(False, radius)[3]
        s2 = _solve_at_zero(True, radius)[3]
        assert s2.target_max is None
        assert np.array_equal(s1.d, s2.d)
        assert s1.lin_max <= 1e-6


def test_large_violation_without_progress_is_left_to_the_elastic_mode():
    # a violation far above the tolerance that the box cannot reduce: no targets, so the
    # solver's fallbacks (elastic QP, infeasibility detection) see the inconsistency
    data = _data(x_lower=[-np.inf, 0.0, -np.inf], x_upper=[np.inf, 0.0, np.inf])
    H, g, _, J = _qp()
    J = np.array([[0.0, 1.0, 0.0], [0.0, 1.0 + EPS, 0.0], [1.0, 0.0, 1.0]])
    c = np.array([1.0, 1.0, 0.0])
    qps = SubproblemSolver(data, SQPSettings())
    qps.radius = 0.01
    step = qps.solve(H, g, c, J, np.zeros(3))
    assert step.target_max is None
    assert not qps.consistent(step)


def test_both_phases_use_the_targets_unless_switched_off():
    from gaitkit.sqp.solver import _SQP

    p = FunctionProblem(1, objective=lambda x: float(x[0] ** 2), objective_gradient=lambda x: 2 * x)
    data = ProblemData.from_problem(p)
    for phase in ("feasibility", "optimize"):
        assert _SQP(p, data, SQPSettings(), phase, None).qps.normal_step is True
        assert _SQP(p, data, SQPSettings(), phase, None, QPPaths(composite_step=False)).qps.normal_step is False


@pytest.mark.parametrize("normal_step", [True, False])
def test_elastic_first_only_without_the_normal_step(normal_step):
    # the feasibility phase goes straight to the elastic QP after an elastic step only when
    # the composite step is off (with it, the targets keep the normal QP consistent)
    from gaitkit.sqp.solver import _SQP

    p = FunctionProblem(1, objective=lambda x: float(x[0] ** 2), objective_gradient=lambda x: 2 * x)
    data = ProblemData.from_problem(p)
    sqp = _SQP(p, data, SQPSettings(), "feasibility", None, QPPaths(composite_step=normal_step))
    elastic = QPStep(d=np.zeros(1), y=np.zeros(0), z=np.zeros(1), iterations=1, status="solved",
                     lin_max=0.0, lin_l1=0.0, elastic=True, finite=True)
    sqp._direction_tries = lambda pt, H, v1: (elastic, 1, "E")
    sqp._direction(None, None, 1.0)
    assert sqp._elastic_first is (not normal_step)


@pytest.mark.parametrize("normal_step", [True, False])
def test_solver_converges_on_the_ill_conditioned_problem(normal_step):
    # min x2^2 + (x0 - 1)^2 s.t. x0 + x1 = 0, x0 + (1 + EPS) x1 + x1^3 = 0: the solution is 0
    # (the plain path without the composite step, QPPaths(composite_step=False), as a reference)
    from gaitkit.sqp.solver import _SQP

    p = FunctionProblem(3, objective=lambda x: float((x[0] - 1) ** 2 + x[2] ** 2),
                        objective_gradient=lambda x: np.array([2 * (x[0] - 1), 0.0, 2 * x[2]]),
                        constraints=lambda x: np.array([x[0] + x[1], x[0] + (1 + EPS) * x[1] + x[1] ** 3]),
                        constraints_jacobian=lambda x: np.array([[1.0, 1.0, 0.0], [1.0, 1 + EPS + 3 * x[1] ** 2, 0.0]]),
                        c_lower=[0.0, 0.0], c_upper=[0.0, 0.0])
    settings = SQPSettings(tol_feasibility=1e-8, tol_optimality=1e-8, trust_radius_initial=0.01, max_iterations=300)
    res = _SQP(p, ProblemData.from_problem(p), settings, "optimize", None,
               QPPaths(composite_step=normal_step)).run(np.array([0.3, -0.2999, 0.1]))
    assert res.success
    np.testing.assert_allclose(res.x, 0.0, atol=1e-4)


def _blocked():
    """One equality row x0 + x1 = 0.05 (violated 5x the 1e-2 threshold of 'large') and a
    satisfied, active inequality row x0 <= 0: the least-squares correction (0.025, 0.025)
    pushes x0 out, so the ratio test stops it at theta = 0; sliding along x0 = 0 does not."""
    p = FunctionProblem(2, constraints=lambda x: np.zeros(2), constraints_jacobian=lambda x: np.zeros((2, 2)),
                        c_lower=[0.05, -np.inf], c_upper=[0.05, 0.0])
    data = ProblemData.from_problem(p)
    J = np.array([[1.0, 1.0], [1.0, 0.0]])
    return data, np.eye(2), np.zeros(2), np.zeros(2), J


@pytest.mark.parametrize("bounded", [True, False])
def test_bounded_normal_step_slides_along_a_blocking_row(bounded):
    data, H, g, c, J = _blocked()
    qps = SubproblemSolver(data, SQPSettings(), QPPaths(bounded_normal_step=bounded))
    qps.radius = 0.02
    A, C = J[data.eq], J[data.ineq]
    b, l, u = qps._bounds(c)
    lb, ub = qps.step_box(np.zeros(2))
    targets = qps._composite_targets(A, C, b, l, u, lb, ub)
    if not bounded:
        # the ratio test alone: no progress on a large violation, left to the elastic mode
        assert targets is None and qps.targets_reason.startswith("no progress")
        return
    b2, l2, u2 = targets
    # n = (0, 0.8 radius): the satisfied row stays satisfied, the violation falls by 0.016
    np.testing.assert_allclose(b2, [0.8 * 0.02], atol=1e-6)
    assert np.array_equal(l2, l) and np.array_equal(u2, u)
    step = qps.solve(H, g, c, J, np.zeros(2))
    assert qps.consistent(step)
    assert step.d[0] <= 1e-8 and np.max(np.abs(step.d)) <= 0.02 + 1e-12
    assert violation(c + J @ step.d, data.c_lower, data.c_upper)[0] < 0.05 - 0.015


def test_bounded_normal_step_iterations_are_counted_in_the_step():
    data, H, g, c, J = _blocked()
    qps = SubproblemSolver(data, SQPSettings())
    qps.radius = 0.02
    step = qps.solve(H, g, c, J, np.zeros(2))
    assert qps.normal_ls_iterations > 0
    assert step.iterations > qps.normal_ls_iterations   # the normal QP's own iterations on top


def test_relaxes_only_for_violations_within_half_the_tolerance():
    data, H, g, c, J = _blocked()             # row 0: equality at 0.05, row 1: <= 0
    qps = SubproblemSolver(data, SQPSettings(tol_feasibility=1e-3))
    assert not qps.relaxes(np.array([0.05, -1.0]))          # nothing violated
    assert qps.relaxes(np.array([0.05 + 4e-4, -1.0]))       # within 5e-4
    assert not qps.relaxes(np.array([0.05 + 6e-4, -1.0]))   # beyond half the tolerance
    assert qps.relaxes(np.array([0.05, 3e-4]))              # an inequality just violated


@pytest.mark.parametrize("limit", [1, 3])
def test_bounded_normal_step_qp_stops_at_its_own_iteration_limit(limit):
    """SQPSettings.normal_step_qp_iterations caps ProxQP on the bounded least-squares QP only
    (inexact normal step); the normal QP keeps qp_max_iterations."""
    data, H, g, c, J = _blocked()
    qps = SubproblemSolver(data, SQPSettings(normal_step_qp_iterations=limit))
    qps.radius = 0.02
    qps.solve(H, g, c, J, np.zeros(2))
    assert 0 < qps.normal_ls_iterations <= limit
    assert all(h.qp.settings.max_iter == limit for h in qps._normal_ls.values())
    assert qps._normal.qp.settings.max_iter == SQPSettings().qp_max_iterations


@pytest.mark.parametrize("lin_max, normal_solves", [(5.0, 1), (0.5, 4)])
def test_a_normal_qp_at_its_iteration_limit_and_worse_than_not_moving_goes_to_the_elastic_qp(lin_max,
                                                                                            normal_solves):
    # violation 1 at x; the relaxed QP stops at ProxQP's iteration limit: with a step that
    # violates its linearised rows by more than x violates the constraints (5 > 1) the plain
    # and cold retries are skipped; with a better one (0.5) they still run (plain, cold, relaxed cold)
    from types import SimpleNamespace

    from gaitkit.sqp.solver import _SQP

    p = FunctionProblem(1, constraints=lambda x: np.array([x[0]]), constraints_jacobian=lambda x: np.ones((1, 1)),
                        c_lower=[1.0], c_upper=[1.0])
    sqp = _SQP(p, ProblemData.from_problem(p), SQPSettings(), "feasibility", None)
    failed = QPStep(d=np.zeros(1), y=np.zeros(1), z=np.zeros(1), iterations=1000, status="max_iter",
                    lin_max=lin_max, lin_l1=lin_max, elastic=False, finite=True)
    calls = []

    def solve(*args, **kwargs):
        calls.append(kwargs)
        return failed

    sqp.qps = SimpleNamespace(solve=solve, relaxes=lambda c: True, warm_started=True, consistent=lambda s: False)
    sqp._relax_first = True
    sqp._elastic_direction = lambda pt, H, v1, iters: ("elastic", iters)
    pt = SimpleNamespace(c=np.zeros(1), g=np.zeros(1), jac=np.ones((1, 1)), x=np.zeros(1))
    out = sqp._direction_tries(pt, np.eye(1), 1.0)
    assert out == ("elastic", 1000 * normal_solves)
    assert len(calls) == normal_solves and calls[0] == {"relax": True}
