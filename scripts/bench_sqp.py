"""Benchmark gaitkit.sqp on a synthetic problem of the walking problem's size.

330 variables with bounds, a sum-of-squares objective (Gauss-Newton path) and
1036 dense nonlinear constraints (110 equalities, 926 inequalities), solved from
an infeasible start, feasibility phase then optimisation, like the paper.

Usage: python scripts/bench_sqp.py [--n 330] [--m-eq 110] [--m-in 926] [--pairs 0]
       [--elastic-mode auto] [--single-phase] [--verbose]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from gaitkit.sqp import Evaluation, SQPSettings, solve, solve_two_phase


class SyntheticProblem:
    """Dense nonlinear least squares with nonlinear equalities and inequalities.

    ``r(x) = (W (x - x_ref), 0.1 sin(x))``, equalities ``A x + 0.05 (x * x)[:m_eq] = b``,
    inequalities ``C x + 0.1 cos(D x) <= h`` with ``h`` chosen so a known point is feasible.
    """

    def __init__(self, n: int, m_eq: int, m_in: int, seed: int = 0, pairs: int = 0) -> None:
        rng = np.random.default_rng(seed)
        # ``pairs`` pairs of rows x_j - x_i^2 >= 1, x_j - 2 x_i^2 <= 0.5 (i, j fresh variables):
        # feasible for |x_i| >= 1/sqrt(2), but their linearisations at x_i = x_j = 0 conflict.
        self.pairs = pairs
        self.pi = np.arange(0, 2 * pairs, 2) + (n - 2 * pairs)
        self.pj = self.pi + 1
        self.n = n
        self.W = rng.standard_normal((2 * n, n)) / np.sqrt(n)
        self.x_ref = rng.uniform(-1.5, 1.5, n)
        x_feas = rng.uniform(-0.5, 0.5, n)
        x_feas[self.pi] = rng.choice([-0.9, 0.9], pairs)   # keep the pair rows feasible:
        x_feas[self.pj] = 1.9                              # 1 + 0.81 <= 1.9 <= 0.5 + 1.62
        self.A = rng.standard_normal((m_eq, n)) / np.sqrt(n)
        self.b = self.A @ x_feas + 0.05 * (x_feas * x_feas)[:m_eq]
        self.C = rng.standard_normal((m_in, n)) / np.sqrt(n)
        self.D = rng.standard_normal((m_in, n)) / np.sqrt(n)
        h = self.C @ x_feas + 0.1 * np.cos(self.D @ x_feas) + rng.uniform(0.0, 0.3, m_in)
        self.m_eq, self.m_in = m_eq, m_in
        self.x_lower, self.x_upper = np.full(n, -2.0), np.full(n, 2.0)
        self.c_lower = np.concatenate([self.b, np.full(m_in, -np.inf),
                                       np.ones(pairs), np.full(pairs, -np.inf)])
        self.c_upper = np.concatenate([self.b, h, np.full(pairs, np.inf), np.full(pairs, 0.5)])
        self.n_evaluate = 0

    def evaluate(self, x: np.ndarray) -> Evaluation:
        self.n_evaluate += 1
        r = np.concatenate([self.W @ (x - self.x_ref), 0.1 * np.sin(x)])
        jr = np.vstack([self.W, np.diag(0.1 * np.cos(x))])
        k = self.m_eq
        ce = self.A @ x + 0.05 * (x * x)[:k]
        je = self.A.copy()
        je[np.arange(k), np.arange(k)] += 0.1 * x[:k]
        dx = self.D @ x
        ci = self.C @ x + 0.1 * np.cos(dx)
        ji = self.C - 0.1 * np.sin(dx)[:, None] * self.D
        xi, xj = x[self.pi], x[self.pj]
        k = np.arange(self.pairs)
        ja = np.zeros((self.pairs, self.n))
        jb = np.zeros((self.pairs, self.n))
        ja[k, self.pi], ja[k, self.pj] = -2 * xi, 1.0
        jb[k, self.pi], jb[k, self.pj] = -4 * xi, 1.0
        return Evaluation(constraints=np.concatenate([ce, ci, xj - xi ** 2, xj - 2 * xi ** 2]),
                          constraints_jacobian=np.vstack([je, ji, ja, jb]),
                          residual=r, residual_jacobian=jr)

    # The individual methods (unused when evaluate exists) keep the NLPProblem shape.
    def objective(self, x):
        r = self.evaluate(x).residual
        return float(r @ r)

    def objective_gradient(self, x):
        e = self.evaluate(x)
        return 2 * e.residual_jacobian.T @ e.residual

    def constraints(self, x):
        return self.evaluate(x).constraints

    def constraints_jacobian(self, x):
        return self.evaluate(x).constraints_jacobian


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=330)
    ap.add_argument("--m-eq", type=int, default=110)
    ap.add_argument("--m-in", type=int, default=926)
    ap.add_argument("--pairs", type=int, default=0,
                    help="add this many row pairs whose linearisation at x0 is inconsistent")
    ap.add_argument("--elastic-mode", default="auto")
    ap.add_argument("--verbose", action="store_true")
    ap.add_argument("--single-phase", action="store_true", help="optimise directly from x0")
    args = ap.parse_args()
    prob = SyntheticProblem(args.n, args.m_eq, args.m_in, pairs=args.pairs)
    settings = SQPSettings(verbose=args.verbose, elastic_mode=args.elastic_mode)
    x0 = np.zeros(args.n)
    t = time.perf_counter()
    if args.single_phase:
        results = [solve(prob, x0, settings)]
    else:
        results = list(solve_two_phase(prob, x0, settings))
    wall = time.perf_counter() - t
    for res in results:
        tm = res.timings
        other = tm["total"] - tm["evaluation"] - tm["qp"]
        print(f"{res.phase:>11}: {res.status} in {res.iterations} it, {res.n_evaluations} evals, "
              f"f={res.objective:.6g}, viol={res.max_violation:.2e}, kkt={res.kkt_residual:.2e}, "
              f"active={res.n_active}; total {tm['total']:.2f} s = eval {tm['evaluation']:.2f} "
              f"+ QP {tm['qp']:.2f} + solver overhead {other:.2f} s")
    print(f"wall time {wall:.2f} s, problem.evaluate calls {prob.n_evaluate}")


if __name__ == "__main__":
    main()
