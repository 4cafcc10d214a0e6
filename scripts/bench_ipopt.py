"""Benchmark: gaitkit's solve of normal walking against IPOPT on the same NLP.

IPOPT (the solver of the usual biomechanics tools) comes bundled with CasADi (``pip install
-e ".[bench]"``).  It gets gaitkit's own problem object through CasADi callbacks: the same
values and the same analytic first derivatives (objective gradient and constraint Jacobian),
with a limited-memory Hessian (IPOPT's ``hessian_approximation = limited-memory``), from the
same start gaitkit uses (the paper's q = 0; for the physical default, the fine problem is
started from gaitkit's own coarse stage for both solvers).  Prints the problem size, both
results with their audit verdicts, and ``speedup_vs_ipopt: X`` (IPOPT's wall time over
gaitkit's).

    python scripts/bench_ipopt.py [--formulation physical|paper] [--max-iterations 3000]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from gaitkit.runtime import deterministic_runtime, provenance
from gaitkit.walking.audit import audit_step
from gaitkit.walking.problem import FORMULATIONS, WalkingProblem, WalkingSettings
from gaitkit.walking.solve import coarse_problem, predict_walking, refine


def ipopt_solve(problem: WalkingProblem, x0: np.ndarray, *, max_iterations: int, tol: float) -> dict:
    """IPOPT on ``problem`` from ``x0`` with gaitkit's analytic derivatives; a plain dict."""
    import casadi as ca

    n, m = problem.n, problem.m

    class _Jacobian(ca.Callback):
        def __init__(self, name, opts=None):
            ca.Callback.__init__(self)
            self.construct(name, opts or {})

        def get_n_in(self):
            return 3  # x and the nominal outputs f, g

        def get_n_out(self):
            return 2

        def get_sparsity_in(self, i):
            return [ca.Sparsity.dense(n, 1), ca.Sparsity.dense(1, 1), ca.Sparsity.dense(m, 1)][i]

        def get_sparsity_out(self, i):
            return [ca.Sparsity.dense(1, n), ca.Sparsity.dense(m, n)][i]

        def eval(self, arg):
            x = np.asarray(arg[0]).ravel()
            ev = problem.evaluate(x)
            return [ev.objective_gradient[None, :], ev.constraints_jacobian]

    class _NLP(ca.Callback):
        def __init__(self, name, opts=None):
            ca.Callback.__init__(self)
            self.construct(name, opts or {})

        def get_n_in(self):
            return 1

        def get_n_out(self):
            return 2

        def get_sparsity_in(self, i):
            return ca.Sparsity.dense(n, 1)

        def get_sparsity_out(self, i):
            return [ca.Sparsity.dense(1, 1), ca.Sparsity.dense(m, 1)][i]

        def eval(self, arg):
            ev = problem.evaluate(np.asarray(arg[0]).ravel())
            return [ev.objective, ev.constraints]

        def has_jacobian(self):
            return True

        def get_jacobian(self, name, inames, onames, opts):
            self._jac = _Jacobian(name, opts)  # kept alive with the callback
            return self._jac

    fg = _NLP("gaitkit_walking")
    x = ca.MX.sym("x", n)
    f, g = fg(x)
    solver = ca.nlpsol("ipopt", "ipopt", {"x": x, "f": f, "g": g}, {
        "ipopt.hessian_approximation": "limited-memory", "ipopt.max_iter": max_iterations,
        "ipopt.tol": tol, "ipopt.constr_viol_tol": tol, "ipopt.print_level": 0, "print_time": False})
    finite = lambda a: np.where(np.isfinite(a), a, np.sign(a) * 1e20)  # noqa: E731
    t0 = time.perf_counter()
    out = solver(x0=x0, lbx=problem.x_lower, ubx=problem.x_upper, lbg=finite(problem.c_lower),
                 ubg=finite(problem.c_upper))
    wall = time.perf_counter() - t0
    xs = np.asarray(out["x"]).ravel()
    stats = solver.stats()
    return {"x": xs, "wall_time_s": wall, "success": bool(stats["success"]), "status": stats["return_status"],
            "iterations": int(stats["iter_count"]), "objective": float(problem.objective(xs)),
            "max_violation": float(problem.violation(xs).max())}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--formulation", choices=tuple(FORMULATIONS), default="physical")
    ap.add_argument("--max-iterations", type=int, default=3000)
    args = ap.parse_args(argv)
    settings = WalkingSettings(formulation=args.formulation)
    problem = WalkingProblem(settings=settings)
    counts = problem.counts()
    prov = provenance()
    print(f"machine: {prov['machine']['cpu']}, {prov['machine']['cores']} cores; {prov['versions']}")
    print(f"problem: formulation {settings.formulation}, {counts['variables_free']} variables, "
          f"{counts['constraints']} constraints ({counts['equalities']} equalities), {counts['nodes']} nodes")
    t0 = time.perf_counter()
    res = predict_walking(settings=settings, verbose=False)
    t_gaitkit = time.perf_counter() - t0
    s = res.summary
    print(f"gaitkit  wall {t_gaitkit:7.1f} s  iterations {s['iterations']:5d}  objective {s['objective']:.5f}  "
          f"max violation {s['max_violation']:.1e}  success {s['success']}  audit "
          f"{'passed' if s['audit']['passed'] else 'failed: ' + ', '.join(s['audit']['failed'])}")
    with deterministic_runtime():
        coarse = coarse_problem(problem)
        t_pre = 0.0
        if coarse is not None:  # IPOPT gets the same coarse stage (solved by gaitkit, its time counted)
            pre = [p for p in s["phases"] if p["phase"].startswith("coarse")]
            t_pre = sum(p["wall_time_s"] for p in pre)
            x0 = refine(coarse, predict_walking(settings=coarse.settings, verbose=False)["x"], problem)
        else:
            x0 = problem.initial_guess()
        out = ipopt_solve(problem, x0, max_iterations=args.max_iterations, tol=1e-3)
        audit = audit_step(problem, out["x"])
    t_ipopt = out["wall_time_s"] + t_pre
    print(f"ipopt    wall {t_ipopt:7.1f} s  iterations {out['iterations']:5d}  objective {out['objective']:.5f}  "
          f"max violation {out['max_violation']:.1e}  success {out['success']} ({out['status']})  audit "
          f"{'passed' if audit['passed'] else 'failed: ' + ', '.join(audit['failed'])}"
          + (f"  (incl. {t_pre:.1f} s of gaitkit's coarse stage)" if t_pre else ""))
    bound = "" if out["success"] else ">="  # IPOPT stopped unconverged: its time is a lower bound
    print(f"speedup_vs_ipopt: {bound}{t_ipopt / t_gaitkit:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
