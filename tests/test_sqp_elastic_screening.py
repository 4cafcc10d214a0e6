"""Row screening of the elastic QP (gaitkit.sqp.qp._ElasticQP._solve_screened).

Leaving out the rows that no step in the box can make active must not change the elastic
step: the screened and the full elastic QP are solved on the same random problem and
their steps, multipliers and linearised violations compared.
"""

from __future__ import annotations

import numpy as np
import pytest

from gaitkit.sqp import FunctionProblem, SQPSettings
from gaitkit.sqp.problem import ProblemData
from gaitkit.sqp.qp import SubproblemSolver

N, N_EQ, N_IN = 20, 4, 140


def _setup(seed: int):
    rng = np.random.default_rng(seed)
    lo = np.concatenate([np.zeros(N_EQ), -np.ones(N_IN)])
    up = np.concatenate([np.zeros(N_EQ), np.ones(N_IN)])
    up[N_EQ + N_IN // 2:] = np.inf  # one-sided rows too
    p = FunctionProblem(N, constraints=lambda x: np.zeros(lo.size),
                        constraints_jacobian=lambda x: np.zeros((lo.size, N)),
                        c_lower=lo, c_upper=up, x_lower=-np.ones(N), x_upper=np.ones(N))
    data = ProblemData.from_problem(p)
    A = rng.standard_normal((N, N))
    H = A @ A.T / N + 0.1 * np.eye(N)
    g = rng.standard_normal(N)
    J = rng.standard_normal((lo.size, N))
    # most rows far inside their bounds, a few near them, a few violated
    c = np.concatenate([0.05 * rng.standard_normal(N_EQ), rng.uniform(-0.6, 0.6, N_IN)])
    c[N_EQ:N_EQ + 6] = [1.2, -1.3, 0.99, -0.98, 1.05, -1.02]
    return data, H, g, c, J


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_screened_elastic_step_equals_the_full_one(seed):
    data, H, g, c, J = _setup(seed)
    x = np.zeros(N)
    steps = {}
    for screening in (True, False):
        qps = SubproblemSolver(data, SQPSettings(qp_screening=screening, qp_eps_abs=1e-10))
        qps.radius = 0.02
        steps[screening] = qps.solve_elastic(H, g, c, J, x, rho=10.0)
        elastic = next(iter(qps._elastic.values()))
        # the screened path really ran on fewer rows (and only when asked)
        assert bool(elastic._screened) == screening
    a, b = steps[True], steps[False]
    assert a.status == b.status == "solved"
    np.testing.assert_allclose(a.d, b.d, atol=1e-6)
    np.testing.assert_allclose(a.y, b.y, atol=1e-5 * max(1.0, np.abs(b.y).max()))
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
    for _ in range(2):
        qps.solve(H, g, c, J, np.zeros(N))
        assert qps._last_screen is not None  # the screened path solved it (cold)
        assert not qps.warm_started
