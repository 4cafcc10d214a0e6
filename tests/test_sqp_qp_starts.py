"""How ProxQP is started and stopped in the QP layer (gaitkit.sqp.qp): QPs known to be
consistent never stop on ProxQP's infeasibility test, and elastic QPs are solved cold."""

from __future__ import annotations

import numpy as np
import pytest

from gaitkit.sqp import SQPSettings
from gaitkit.sqp.qp import QPPaths, SubproblemSolver, _Holder

from _helpers import random_qp


def _contradictory_qp(n=6):
    """x_0 = 1 and x_0 = -1: primal infeasible (equality rows: ProxQP 0.8 detects inconsistent
    equalities, not inconsistent inequalities)."""
    A = np.zeros((2, n))
    A[:, 0] = 1.0
    return np.eye(n), np.zeros(n), A, np.array([1.0, -1.0])


def test_feasible_flag_switches_off_the_infeasibility_verdict_for_one_solve_only():
    n = 6
    H, g, A, b = _contradictory_qp(n)
    holder = _Holder(n, 2, 0, SQPSettings(qp_max_iterations=20))
    box = (np.full(n, -10.0), np.full(n, 10.0))
    none = (None, None, None)
    plain = holder.run(H, g, A, b, *none, *box, cold=True)
    assert "PRIMAL_INFEASIBLE" in str(plain.info.status)
    default_tol = holder.qp.settings.eps_primal_inf
    told = holder.run(H, g, A, b, *none, *box, cold=True, feasible=True)
    assert "MAX_ITER_REACHED" in str(told.info.status)           # ran on to its limit instead
    assert holder.qp.settings.eps_primal_inf == default_tol        # restored afterwards
    again = holder.run(H, g, A, b, *none, *box, cold=True)
    assert "PRIMAL_INFEASIBLE" in str(again.info.status)


def test_infeasibility_tolerance_is_restored_when_the_solve_raises(monkeypatch):
    n = 6
    H, g, A, b = _contradictory_qp(n)
    holder = _Holder(n, 2, 0, SQPSettings())
    default_tol = holder.qp.settings.eps_primal_inf

    during = []

    def boom(*args, **kwargs):
        during.append(holder.qp.settings.eps_primal_inf)
        raise KeyboardInterrupt

    monkeypatch.setattr(holder, "_run", boom)
    with pytest.raises(KeyboardInterrupt):
        holder.run(H, g, A, b, None, None, None, np.full(n, -1.0), np.full(n, 1.0), feasible=True)
    # the solve did run with the verdict switched off, and raised out of it ...
    assert len(during) == 1 and during[0] < 1e-6 * default_tol
    # ... and the tolerance is back for the next solve
    assert holder.qp.settings.eps_primal_inf == default_tol


@pytest.mark.parametrize("screening", [False, True])
def test_composite_target_qps_are_run_as_known_feasible(monkeypatch, screening):
    """The normal QP with composite-step targets is consistent by construction (d = n meets
    it), so the QP layer passes feasible=True (full and screened QP); without targets it does
    not."""
    rng, data, H, g, J = random_qp(3, 20, 4, 140)       # >= 64 rows: screening applies
    c = np.concatenate([rng.uniform(-2.0, 2.0, 4), rng.uniform(-0.5, 0.5, 140)])   # eq rows violated
    flags = []
    original = _Holder.run

    def spy(self, *args, **kwargs):
        flags.append(bool(kwargs.get("feasible", False)))
        return original(self, *args, **kwargs)

    monkeypatch.setattr(_Holder, "run", spy)
    screened = []
    original_screened = SubproblemSolver._solve_screened

    def spy_screened(self, *args, **kwargs):
        out = original_screened(self, *args, **kwargs)
        screened.append(out is not None)
        return out

    monkeypatch.setattr(SubproblemSolver, "_solve_screened", spy_screened)
    qps = SubproblemSolver(data, SQPSettings(), QPPaths(screening=screening))
    qps.radius = 0.05                 # cuts the least-squares correction: targets
    step = qps.solve(H, g, c, J, np.zeros(20))
    assert step.target_max is not None and flags[-1] is True
    assert screened == ([True] if screening else [])     # the screened QP gave this step
    flags.clear()
    qps.radius = np.inf               # nothing cut: the QP keeps its own right-hand sides
    step = qps.solve(H, g, c, J, np.zeros(20))
    assert step.target_max is None and flags and not any(flags)


def test_elastic_qps_are_solved_cold():
    rng, data, H, g, J = random_qp(4, 20, 4, 60)
    c = np.concatenate([rng.uniform(-2.0, 2.0, 4), rng.uniform(-1.5, 1.5, 60)])
    qps = SubproblemSolver(data, SQPSettings(), QPPaths(screening=False))
    steps = []
    for k in range(2):
        steps.append(qps.solve_elastic(H, g, c * (1.0 + 0.1 * k), J, np.zeros(20), rho=10.0, mode="l1"))
        holder = next(iter(qps._elastic.values())).holder
        assert holder.initialised and not holder.warm
    fresh = SubproblemSolver(data, SQPSettings(), QPPaths(screening=False)).solve_elastic(
        H, g, c * 1.1, J, np.zeros(20), rho=10.0, mode="l1")
    np.testing.assert_allclose(steps[1].d, fresh.d, atol=1e-7)
    assert steps[1].iterations == fresh.iterations      # a cold start: the same solve


def test_only_a_solution_warm_starts_the_next_solve():
    """After a solve that did not end solved the next one starts cold (the same solve as a fresh
    QP object's); after a solution it starts from that solution."""
    n = 6
    H, g, A, bad = _contradictory_qp(n)
    good = np.array([1.0, 1.0])                  # the same rows, consistent
    g = np.linspace(-1.0, 1.0, n)
    box = (np.full(n, -10.0), np.full(n, 10.0))
    none = (None, None, None)
    settings = SQPSettings(qp_max_iterations=50)
    holder = _Holder(n, 2, 0, settings)
    failed = holder.run(H, g, A, bad, *none, *box, cold=True)
    assert "PRIMAL_INFEASIBLE" in str(failed.info.status)
    after_failure = holder.run(H, g, A, good, *none, *box)
    assert not holder.warm
    fresh = _Holder(n, 2, 0, settings).run(H, g, A, good, *none, *box, cold=True)
    assert "SOLVED" in str(after_failure.info.status)
    assert after_failure.info.iter == fresh.info.iter
    np.testing.assert_array_equal(after_failure.x, fresh.x)
    holder.run(H, 1.01 * g, A, good, *none, *box)
    assert holder.warm                           # the previous solve ended solved
    # a re-solve with new right-hand sides follows the same rule
    holder.rerun_vectors(bad, None, None)
    holder.run(H, g, A, good, *none, *box)
    assert not holder.warm
