"""Row screening of the elastic QP (gaitkit.sqp.qp._ElasticQP._solve_screened).

Leaving out the rows that no step in the box can make active must not change the elastic
step: the screened and the full elastic QP are solved on the same random problem and
their steps, multipliers and linearised violations compared.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from gaitkit.sqp import FunctionProblem, SQPSettings
from gaitkit.sqp.problem import ProblemData
from gaitkit.sqp.qp import QPPaths, SubproblemSolver, _ElasticQP

from _helpers import random_qp

N, N_EQ, N_IN = 20, 4, 140


def _setup(seed: int):
    rng, data, H, g, J = random_qp(seed, N, N_EQ, N_IN)
    # most rows far inside their bounds, a few near them, a few violated
    c = np.concatenate([0.05 * rng.standard_normal(N_EQ), rng.uniform(-0.6, 0.6, N_IN)])
    c[N_EQ:N_EQ + 6] = [1.2, -1.3, 0.99, -0.98, 1.05, -1.02]
    return data, H, g, c, J


@pytest.mark.parametrize("mode", ["l1", "capped", "uniform"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_screened_elastic_step_equals_the_full_one(seed, mode, monkeypatch):
    data, H, g, c, J = _setup(seed)
    x = np.zeros(N)
    used = []
    original = _ElasticQP._solve_screened

    def spy(self, lb, ub):
        out = original(self, lb, ub)
        used.append(out is not None)
        return out

    monkeypatch.setattr(_ElasticQP, "_solve_screened", spy)
    steps = {}
    for screening in (True, False):
        qps = SubproblemSolver(data, SQPSettings(qp_eps_abs=1e-10), QPPaths(screening=screening))
        qps.radius = 0.02
        steps[screening] = qps.solve_elastic(H, g, c, J, x, rho=10.0, mode=mode)
    assert used == [True]  # the screened QP gave the first step; the second never screened
    a, b = steps[True], steps[False]
    assert a.status == b.status == "solved"
    assert a.iterations > 0
    np.testing.assert_allclose(a.d, b.d, atol=1e-6)
    np.testing.assert_allclose(a.y, b.y, atol=1e-5 * max(1.0, np.abs(b.y).max()))
    np.testing.assert_allclose(a.z, b.z, atol=1e-5 * max(1.0, np.abs(b.z).max()))
    assert abs(a.lin_l1 - b.lin_l1) <= 1e-6 * max(1.0, b.lin_l1)


def test_no_screening_without_a_bounded_step():
    data, H, g, c, J = _setup(0)
    data = ProblemData(**{**data.__dict__, "x_lower": np.full(N, -np.inf), "x_upper": np.full(N, np.inf)})
    qps = SubproblemSolver(data, SQPSettings())
    qps.radius = np.inf  # no trust region: any row can become active
    step = qps.solve_elastic(H, g, c, J, np.zeros(N), rho=10.0)
    assert step.finite
    assert not next(iter(qps._elastic.values()))._screened


def test_screened_normal_solves_do_not_count_as_warm_started():
    data, H, g, c, J = _setup(1)
    c = np.clip(c, -0.5, 0.5)  # consistent: every row satisfied at d = 0
    c[:N_EQ] = 0.0
    qps = SubproblemSolver(data, SQPSettings())
    qps.radius = 0.01
    for _ in range(2):  # polished solves skip the screening: the full QP, warm the second time
        qps.solve(H, g, c, J, np.zeros(N), polish=True)
    assert qps.warm_started
    qps.solve(H, g, c, J, np.zeros(N))
    assert qps._last_screen is not None  # the screened path solved it (cold)
    assert not qps.warm_started


class _StubQPs:
    """Records which QPs the direction logic asks for; the normal QP is always inconsistent
    (ProxQP reports it infeasible, so every retry is tried)."""

    elastic_mode = "capped"
    feasibility_tolerance = 1e-4
    warm_started = False
    normal_step = False

    def __init__(self, elastic_lin_max, relaxes=True):
        self.calls, self.elastic_lin_max, self._relaxes = [], elastic_lin_max, relaxes

    def relaxes(self, c):
        return self._relaxes

    def solve(self, *args, **kwargs):
        self.calls.append("relaxed" if kwargs.get("relax") else "normal")
        return SimpleNamespace(iterations=1, elastic=False, status="primal_infeasible", lin_max=1.0)

    def consistent(self, step):
        return False

    def solve_elastic(self, *args, **kwargs):
        self.calls.append("elastic")
        return SimpleNamespace(iterations=1, elastic=True, finite=True, lin_l1=0.0,
                               lin_max=self.elastic_lin_max.pop(0))


@pytest.mark.parametrize("phase", ["feasibility", "optimize"])
def test_elastic_first_only_in_the_feasibility_phase_while_the_violation_is_large(phase):
    from gaitkit.sqp.solver import _SQP

    p = FunctionProblem(2, objective=lambda x: 0.0, objective_gradient=lambda x: np.zeros(2),
                        constraints=lambda x: np.zeros(1), constraints_jacobian=lambda x: np.ones((1, 2)),
                        c_lower=[0.0], c_upper=[0.0])
    # the order of the tries without the composite step and without relaxing first
    sqp = _SQP(p, ProblemData.from_problem(p), SQPSettings(), phase, None,
               QPPaths(composite_step=False, relax_tolerated=False))
    sqp.qps = stub = _StubQPs([1e-2, 0.0, 0.0])
    pt = SimpleNamespace(g=np.zeros(2), c=np.zeros(1), jac=np.ones((1, 2)), x=np.zeros(2))
    large = 1.0  # l1 violation far above 10 x tol_feasibility
    for _ in range(3):
        sqp._direction(pt, np.eye(2), large)
    if phase == "feasibility":
        # normal + relaxed + elastic once, then straight to the elastic QP
        assert stub.calls == ["normal", "relaxed", "elastic", "elastic", "elastic"]
    else:
        assert stub.calls == ["normal", "relaxed", "elastic"] * 3
    # a small violation never skips the normal QP
    sqp.qps = stub = _StubQPs([1e-2, 1e-2])
    sqp._elastic_first = False
    sqp._direction(pt, np.eye(2), large)
    sqp._direction(pt, np.eye(2), 1e-3)
    assert stub.calls == ["normal", "relaxed", "elastic"] * 2


@pytest.mark.parametrize("relaxes", [True, False])
def test_relaxed_qp_first_and_no_repeated_tries(relaxes):
    # QPPaths.relax_tolerated: the relaxed QP comes first; the plain QP only when relaxing changed
    # something, and the relaxed QP is not solved twice from a cold start
    from gaitkit.sqp.solver import _SQP

    p = FunctionProblem(2, objective=lambda x: 0.0, objective_gradient=lambda x: np.zeros(2),
                        constraints=lambda x: np.zeros(1), constraints_jacobian=lambda x: np.ones((1, 2)),
                        c_lower=[0.0], c_upper=[0.0])
    sqp = _SQP(p, ProblemData.from_problem(p), SQPSettings(), "optimize", None, QPPaths(composite_step=False))
    sqp.qps = stub = _StubQPs([1e-2], relaxes=relaxes)
    pt = SimpleNamespace(g=np.zeros(2), c=np.zeros(1), jac=np.ones((1, 2)), x=np.zeros(2))
    sqp._direction(pt, np.eye(2), 1.0)
    if relaxes:
        assert stub.calls == ["relaxed", "normal", "elastic"]
    else:
        assert stub.calls == ["relaxed", "elastic"]
