"""Predict a walking step: feasibility phase, then effort minimisation (Section 7.1).

As the paper does, the problem is first solved for feasibility (constant objective) from the
"q = 0" start (:meth:`WalkingProblem.initial_guess`), then the dynamic effort (Eq. 26) is
minimised from that feasible point.  A user-given start skips nothing: it replaces q = 0 as the
start of the feasibility phase (pass ``feasibility_first=False`` to optimise from it directly).

Whatever happens (iteration limit, infeasibility, Ctrl-C), the result holds the best iterate,
with ``success = False`` and ``best_iterate = True`` so that it is never mistaken for a solution.
"""

from __future__ import annotations

import hashlib
import logging
import math
import time
from dataclasses import asdict

import numpy as np

from gaitkit.walking.gait import GaitParameters
from gaitkit.outputs.results import FORMAT_VERSION, WalkResult, file_sha256
from gaitkit.model.urdf import PROJECT_ROOT, default_urdf_path, skeleton_to_urdf
from ..runtime import deterministic_runtime, provenance
from .audit import audit_step, format_audit
from .output import contact_drift, sample_trajectory
from .problem import WalkingProblem, WalkingSettings

log = logging.getLogger("gaitkit.walking")

SOLVERS = ("sqp", "slsqp", "trust-constr")
RESTARTABLE = ("max_iterations", "line_search_failure")
#: SQP iterations per run before a restart from the best iterate (walking default).  With the
#: quasi-Newton correction that skipped negative curvature, B went stale and runs of 50 with
#: restarts converged where a single run of 200 stalled at KKT 6e-3; with the floor update
#: (:mod:`gaitkit.sqp.hessian`) longer runs are better: effort phase at the paper's size from
#: one saved feasible point, four starts (an ad-hoc harness, figures in the issue #4 notes), median 20.3 s with runs of 50, 15.0 s with 100, 14.2 s
#: with 200 (default grid: 8.6 / 8.9 s).
WALKING_ITERATIONS_PER_RUN = 100
#: Restarts from the best iterate after a run stops on its iteration limit or a line-search failure
#: (walking default).  With 6, starts 1 and 2 of the basin bench (``scripts/bench_robustness.py``)
#: stopped at their budgets (809 and 900 iterations; best iterates 0.1522 and 0.1568, audits
#: passed); with more they converged, start 1 in its 8th restart (917 iterations, 0.1439), start 2
#: in its 7th (982 iterations, 0.1526).  Solves that converge within 6 restarts are unchanged;
#: one that does not converge runs up to four runs more before it returns its best iterate.
WALKING_RESTARTS = 10


def walking_sqp_settings(**changes):
    """The :class:`~gaitkit.sqp.SQPSettings` of the walking solves unless others are given:
    ``WALKING_ITERATIONS_PER_RUN`` iterations per run and no second-order correction.

    The correction is tried when a full step is rejected and raised the violation; on the
    walking problem it was accepted at 2 of ~1500 such iterations (effort-phase traces at the
    paper's size) and none in the feasibility phase, and each try costs a QP re-solve and an
    evaluation (~80 ms at the paper's size, 14 % of the effort phase in a profile).  Without
    it, six 1e-9-perturbed effort-phase starts from one feasible point (ad-hoc harness, issue #4
    notes): median 13.4 s, ~80 ms per iteration, against 14.9 s, ~90 ms per iteration.
    """
    from ..sqp import SQPSettings

    return SQPSettings(**{"max_iterations": WALKING_ITERATIONS_PER_RUN, "second_order_correction": False,
                          **changes})


def _urdf_record(problem: WalkingProblem) -> dict:
    s = problem.settings
    path = default_urdf_path()
    if s.height is None and s.mass is None and path.is_file():
        return {"path": str(path.relative_to(PROJECT_ROOT)), "sha256": file_sha256(path)}
    text = skeleton_to_urdf(problem.skeleton)
    return {"path": None, "generated_for": {"height": problem.skeleton.height, "mass": problem.skeleton.mass},
            "sha256": hashlib.sha256(text.encode()).hexdigest()}


def _run(problem, x0, solver: str, phase: str, sqp_settings, callback, verbose):
    """One phase with the chosen solver; returns a plain dict."""
    if solver == "sqp":
        from ..sqp import solve

        settings = sqp_settings or walking_sqp_settings(verbose=verbose)
        res = solve(problem, x0, settings, phase=phase, callback=callback)
        return {"x": np.asarray(res.x), "objective": float(problem.objective(res.x)), "success": bool(res.success),
                "status": str(res.status), "message": str(res.message), "iterations": int(res.nit),
                "max_violation": float(problem.violation(res.x).max()), "kkt_residual": float(res.kkt_residual),
                "n_active": int(res.n_active), "wall_time_s": float(res.timings.get("total", np.nan)),
                "settings": asdict(settings), "last_x": np.asarray(res.last_x)}
    from .scipy_solvers import solve_scipy

    method = "SLSQP" if solver == "slsqp" else "trust-constr"
    out = solve_scipy(problem, x0, method=method, feasibility=(phase == "feasibility"))
    out.update(kkt_residual=float("nan"), n_active=_count_active(problem, out["x"]), settings={"method": method})
    return out


def _count_active(problem: WalkingProblem, x, tol: float = 1e-3) -> int:
    """Active inequality rows and bounds within ``tol`` (the SQP's own count, its table's
    "active" figure)."""
    from ..sqp.merit import count_active

    ineq = np.flatnonzero(problem.c_lower < problem.c_upper)
    return count_active(problem.constraints(x), problem.c_lower, problem.c_upper, ineq, np.asarray(x),
                        problem.x_lower, problem.x_upper, tol)


def predict_walking(gait: GaitParameters | None = None, settings: WalkingSettings | None = None, *,
                    solver: str = "sqp", x0: np.ndarray | None = None, feasibility_first: bool = True,
                    sqp_settings=None, verbose: bool = True, callback=None, n_samples: int = 101,
                    restarts: int = WALKING_RESTARTS, starts: int = 1, start_spread: float = 0.01,
                    perturb=None) -> WalkResult:
    """Solve the one-step walking problem and return the result in memory.

    Parameters
    ----------
    gait : speed, step length, phase fractions (default: the paper's 1.2 m/s, 0.6 m).
    settings : discretisation, preset, subject, backpack.
    solver : ``"sqp"`` (gaitkit's SQP on ProxSuite), ``"slsqp"`` or ``"trust-constr"`` (SciPy).
    x0 : a start in the problem's free variables (default: the paper's q = 0 start).  The
        physical formulation with more than 6 control points starts with a coarse stage at
        m = 6 from q = 0 (:func:`coarse_problem`) whose solution starts the fine problem; a
        given ``x0`` skips it.
    perturb : optional ``perturb(problem, x) -> x``, applied to the default start of the first
        stage (the coarse problem's, if any), e.g. to test the basin.
    restarts : how many times gaitkit's SQP is restarted from its best iterate (fresh
        quasi-Newton matrix and trust region) when it stops on the iteration limit or a
        line-search failure (default :data:`WALKING_RESTARTS`).  Measured on normal walking: a
        run stalled at 200 iterations with KKT residual 6e-3 converged in 8 iterations (1.5 s)
        after a restart.
    starts : independent solves (multi-start); the first from ``x0``, the others from ``x0``
        plus ``start_spread`` N(0, 1) on every free variable (radians or metres; seed 1, 2, ...)
        kept inside the bounds.  The converged solve with the lowest objective is returned
        (none converged: the least violated), with every start's figures in
        ``summary["starts"]``.  The problem has many local minima, so this trades time for a
        better one.  An interrupt stops the starts and keeps the best of those done, marked
        as interrupted.

    The solve runs in :func:`gaitkit.runtime.deterministic_runtime` (one-thread BLAS/OpenMP
    pools, fixed allocator), so the same inputs give the same arrays in every process; the
    summary records the versions and machine (``provenance``) and the physics audit of the
    result on a dense grid (``audit``, :mod:`gaitkit.walking.audit`).
    """
    if solver not in SOLVERS:
        raise ValueError(f"unknown solver {solver!r}; choose one of {', '.join(SOLVERS)}")
    with deterministic_runtime():
        return _predict(gait, settings, solver=solver, x0=x0, feasibility_first=feasibility_first,
                        sqp_settings=sqp_settings, verbose=verbose, callback=callback, n_samples=n_samples,
                        restarts=restarts, starts=starts, start_spread=start_spread, perturb=perturb)


def _predict(gait, settings, *, solver, x0, feasibility_first, sqp_settings, verbose, callback, n_samples,
             restarts, starts, start_spread, perturb) -> WalkResult:
    if isinstance(starts, bool) or not isinstance(starts, int) or starts < 1:
        raise ValueError(f"starts must be a positive integer, got {starts!r}")
    if not (isinstance(start_spread, (int, float)) and math.isfinite(start_spread) and start_spread >= 0):
        raise ValueError(f"start_spread must be a non-negative number, got {start_spread!r}")
    t_start = time.perf_counter()
    problem = WalkingProblem(gait, settings)
    coarse = None
    if x0 is None:
        coarse = coarse_problem(problem)
        x0 = (coarse or problem).initial_guess()
        if perturb is not None:
            x0 = np.asarray(perturb(coarse or problem, x0), dtype=float)
    else:
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (problem.n,):
            raise ValueError(f"x0 must have shape ({problem.n},), got {x0.shape}")
    once = dict(solver=solver, feasibility_first=feasibility_first, sqp_settings=sqp_settings, verbose=verbose,
                callback=callback, n_samples=n_samples, restarts=restarts, coarse=coarse)
    start_problem = coarse or problem
    if starts == 1:
        return _predict_once(problem, x0, t_start, **once)
    results, stopped = [], None
    for k in range(starts):
        xk = x0 if k == 0 else np.clip(x0 + start_spread * np.random.default_rng(k).standard_normal(x0.size),
                                       start_problem.x_lower, start_problem.x_upper)
        try:
            if verbose:
                print(f"==== start {k + 1}/{starts}", flush=True)
            res = _predict_once(problem, xk, time.perf_counter(), **once)
        except KeyboardInterrupt:
            if not results:
                raise
            stopped = "interrupted"
            break
        results.append(res)
        s = res.summary
        if verbose:
            print(f"start {k + 1}/{starts}: {'converged' if s['success'] else 'NOT CONVERGED'}, objective "
                  f"{s['objective']:.6g}, max violation {s['max_violation']:.2e}, {s['wall_time_s']:.1f} s", flush=True)
        if s["status"] in ("interrupted", "callback"):
            stopped = s["status"]
            break
    return _best_start(results, starts, time.perf_counter() - t_start, stopped)


def _best_start(results: list[WalkResult], starts: int, wall: float, stopped: str | None = None) -> WalkResult:
    """The converged result with the lowest objective (else the least violated), its summary
    extended by every start's figures."""
    def rank(k):
        s = results[k].summary
        return (not s["success"], 0.0 if s["success"] else s["max_violation"], s["objective"])

    chosen = min(range(len(results)), key=rank)
    best = results[chosen]
    summary = dict(best.summary, chosen_start=chosen, wall_time_s=wall, starts=[
        {"start": k, "success": r.summary["success"], "status": r.summary["status"],
         "objective": r.summary["objective"], "max_violation": r.summary["max_violation"],
         "iterations": r.summary["iterations"], "wall_time_s": r.summary["wall_time_s"]}
        for k, r in enumerate(results)])
    if stopped:
        summary.update(status=stopped, success=False, best_iterate=True,
                       message=f"stopped after {len(results)} of {starts} starts; the best of them is kept "
                               f"(start {chosen})")
    return WalkResult(summary=summary, arrays=best.arrays)


#: control points of the coarse stage of the physical formulation (its knots are the two gait
#: events, a subset of every finer physical knot vector, so its solution is exactly a spline of
#: the fine problem)
COARSE_CONTROL_POINTS = 6


def coarse_problem(problem: WalkingProblem) -> WalkingProblem | None:
    """The coarse stage of a physical problem with more than ``COARSE_CONTROL_POINTS`` control
    points (None otherwise): the same step and settings at m = 6.

    The fine problem then starts from the coarse solution.  Measured on normal walking, m = 9,
    one process alone: 56 s from q = 0 (its feasibility phase 32 s of it) against 34 s through
    the coarse stage (7.8 s + 26.5 s), both passing the audit."""
    s = problem.settings
    if not problem.physical or s.control_points <= COARSE_CONTROL_POINTS:
        return None
    from dataclasses import replace

    return WalkingProblem(problem.gait_params, replace(s, control_points=COARSE_CONTROL_POINTS))


def refine(coarse: WalkingProblem, x: np.ndarray, fine: WalkingProblem) -> np.ndarray:
    """The coarse solution ``x`` as the fine problem's free variables: the fine knots contain
    the coarse ones, so the least-squares fit on a dense sample reproduces the splines exactly
    (to rounding); clipped to the fine bounds."""
    t = np.linspace(0.0, coarse.gait_params.duration, 8 * fine.settings.control_points + 1)
    c = coarse.basis.evaluate(coarse.control_points(x), t)[0]
    P = fine.basis.fit(t, c)
    return np.clip(fine.reduce_x(P.reshape(-1)), fine.x_lower, fine.x_upper)


def _phase_loop(problem, x, plan, *, solver, sqp_settings, callback, verbose, prefix=""):
    """Run the phases of ``plan`` from ``x``; returns ``(phases, x, interrupted)``."""
    phases = []
    interrupted = False
    start = x
    try:
        for phase in plan:
            resumed = False
            if phase == "restart":
                if solver != "sqp" or phases[-1]["success"] or phases[-1]["status"] not in RESTARTABLE:
                    break
                x, resumed = _restart_point(phases[-1], start)
            start = x
            label = {"feasibility": "feasibility (constant objective)", "optimize": "minimise dynamic effort",
                     "restart": "minimise dynamic effort, restarted from the "
                                + ("last iterate (the run had no feasible one)" if resumed else "best iterate")}[phase]
            if prefix:
                label = f"{prefix}: {label}"
            log.info("phase %s", label)
            if verbose:
                print(f"== phase: {label}", flush=True)
            kind = "feasibility" if phase == "feasibility" else "optimize"
            phases.append(dict(_run(problem, x, solver, kind, sqp_settings, callback, verbose),
                               phase=f"{prefix} {phase}".strip().replace(" ", "_")))
            x = phases[-1]["x"]
            if _user_stopped(phases):
                break  # the user stopped the solve: keep this best iterate, run nothing more
    except KeyboardInterrupt:
        interrupted = True
        x = phases[-1]["x"] if phases else x
    return phases, x, interrupted


def _restart_point(previous: dict, start: np.ndarray) -> tuple[np.ndarray, bool]:
    """Where a restart begins, and whether it resumes a run: the previous run's best iterate, or
    its last iterate when the best is the run's own start (no iterate came back within the
    feasibility tolerance; then ``True``).  The solve is deterministic, so a restart from the
    same start retraces the same path: a 40 lb backpack solve ran its effort phase and six
    restarts from one feasible start, 100 iterations each (700 in all), each ending at an
    objective of 0.77 (violation 0.035) and each reporting the start (2.62)."""
    x = previous["x"]
    if np.array_equal(x, start) and previous.get("last_x") is not None:
        return previous["last_x"], True
    return x, False


def _best_phase(phases: list[dict], tol: float) -> dict:
    """The phase whose point the solve reports: the last one if it converged, otherwise the
    feasible one (max violation within ``tol``) of least objective, otherwise the last one."""
    last = phases[-1]
    feasible = [p for p in phases if p["max_violation"] <= tol]
    if last["success"] or not feasible:
        return last
    return min(feasible, key=lambda p: p["objective"])


def _user_stopped(phases: list[dict]) -> bool:
    """Whether the last phase run was stopped by the user (Ctrl-C or the callback)."""
    return bool(phases) and phases[-1]["status"] in ("interrupted", "callback")


#: rounds of audit-driven refinement after a converged solve (:func:`_refine_on_audit`)
REFINEMENT_ROUNDS = 2


def _refine_on_audit(problem: WalkingProblem, x: np.ndarray, *, restarts: int, tol: float, solver, sqp_settings,
                     callback, verbose):
    """Where the dense audit of a converged solve fails, add a check node (constraint rows, no
    quadrature weight: ``WalkingSettings.check_nodes``) at each failed check's ``refine_at`` (the
    time of its worst value; for the slip path, of the fastest slip) and solve again from the
    solution; at most :data:`REFINEMENT_ROUNDS` rounds.  A round is kept only when its solve
    converges (else the previous solution stays, and the round is recorded as not kept).

    Returns ``(problem, x, audit, refinement, phases, interrupted)``: the problem and point of
    the result, its audit, one record per round (``failed`` checks, ``times_s`` of the nodes
    added, ``kept``, ``iterations``, ``objective``), and the kept rounds' phases."""
    from dataclasses import replace

    loop = dict(solver=solver, sqp_settings=sqp_settings, callback=callback, verbose=verbose)
    T = problem.gait_params.duration
    audit = audit_step(problem, x)
    rounds, phases = [], []
    for _ in range(REFINEMENT_ROUNDS):
        if audit["passed"]:
            break
        times = sorted({float(c["refine_at"]) for c in audit["checks"]
                        if not c["passed"] and c.get("refine_at") is not None})
        new = [t for t in times if 0 < t < T and np.min(np.abs(problem.t_nodes - t)) > 1e-6 * T]
        if not new:
            break
        settings = replace(problem.settings, check_nodes=problem.settings.check_nodes + tuple(t / T for t in new))
        refined = WalkingProblem(problem.gait_params, settings)
        if verbose:
            print(f"== refinement: the audit failed {', '.join(audit['failed'])}; a check node at "
                  f"t = {', '.join(f'{t:.4f}' for t in new)} s, solving again", flush=True)
        log.info("refinement: check nodes at %s s after the audit failed %s", new, audit["failed"])
        more, _, stop = _phase_loop(refined, x, ["optimize"] + ["restart"] * restarts, prefix="refined", **loop)
        kept = bool(more) and bool(more[-1].get("success")) and not stop
        record = {"failed": list(audit["failed"]), "times_s": new, "kept": kept,
                  "iterations": int(sum(p.get("iterations", 0) for p in more)),
                  "objective": float(more[-1]["objective"]) if more else float("nan")}
        rounds.append(record)
        if stop:
            return problem, x, audit, rounds, phases, True
        if not kept:
            break
        problem, x = refined, _best_phase(more, tol)["x"]
        phases += more
        audit = audit_step(problem, x)
    return problem, x, audit, rounds, phases, False


def _predict_once(problem: WalkingProblem, x0: np.ndarray, t_start: float, *, solver, feasibility_first,
                  sqp_settings, verbose, callback, n_samples, restarts, coarse=None) -> WalkResult:
    """One solve (feasibility phase, effort phase, restarts) from ``x0``; with ``coarse``, ``x0``
    is the coarse problem's start and its solution starts the fine effort phase."""
    loop = dict(solver=solver, sqp_settings=sqp_settings, callback=callback, verbose=verbose)
    tol = (sqp_settings or walking_sqp_settings()).tol_feasibility
    plan = (["feasibility"] if feasibility_first else []) + ["optimize"] + ["restart"] * restarts
    inputs = problem.settings  # the caller's (a refinement adds check nodes to the problem's)
    phases, x, interrupted = [], x0, False
    if coarse is not None:
        first = plan[:1] if feasibility_first else []
        phases, xc, interrupted = _phase_loop(coarse, x0, first, prefix="coarse", **loop)
        infeasible = bool(first) and bool(phases) and not phases[-1]["success"]
        stopped = interrupted or _user_stopped(phases)
        if not (infeasible or stopped):
            more, xc, interrupted = _phase_loop(coarse, xc, plan[len(first):], prefix="coarse", **loop)
            phases += more
            if phases:
                xc = _best_phase(phases, tol)["x"]
            stopped = interrupted or _user_stopped(phases)
        x = refine(coarse, xc, problem)
        # a coarse stage that found no feasible point has no effort phase: the fine problem, with
        # its own feasibility phase, starts from its best iterate (refined) rather than run the coarse
        # effort phase and its restarts on an infeasible point
        plan = (["feasibility"] if infeasible else []) + ["optimize"] + ["restart"] * restarts
        if infeasible and not stopped:
            log.info("coarse feasibility phase ended infeasible; the fine problem starts from its best iterate")
            if verbose:
                print(f"coarse stage: no feasible point (max violation {phases[-1]['max_violation']:.2e}); "
                      "its effort phase is skipped and the fine problem starts from its best iterate", flush=True)
        if stopped:
            plan = []
    more, x, stop = _phase_loop(problem, x, plan, **loop)
    if more:
        x = _best_phase(more, tol)["x"]
    phases += more
    interrupted = interrupted or stop
    audit, refinement = None, []
    if problem.physical and phases and phases[-1].get("success") and not interrupted:
        problem, x, audit, refinement, more, stop = _refine_on_audit(problem, x, restarts=restarts, tol=tol, **loop)
        phases += more
        interrupted = interrupted or stop
    last = phases[-1] if phases else {"status": "interrupted", "message": "interrupted before the first iterate",
                                      "success": False, "iterations": 0}
    if interrupted:
        last = dict(last, status="interrupted", message="interrupted by the user (Ctrl-C); best iterate kept",
                    success=False)
    if any(p["status"] == "interrupted" for p in phases):
        interrupted = True
    viol = float(problem.violation(x).max())
    feasible_first = (not feasibility_first) or (phases and phases[0]["phase"] in ("feasibility",
                                                                                   "coarse_feasibility"))
    success = (bool(last.get("success")) and not interrupted and feasible_first
               and last.get("phase") in ("optimize", "restart", "refined_optimize", "refined_restart"))
    summary = {
        "format_version": FORMAT_VERSION,
        "inputs": {"gait": asdict(problem.gait_params), "settings": asdict(inputs),
                   "duration_s": problem.gait_params.duration, "subject": {"height": problem.skeleton.height,
                                                                            "mass": problem.skeleton.mass}},
        "urdf": _urdf_record(problem),
        "solver": {"name": solver, "settings": phases[-1].get("settings") if phases else None},
        "success": success,
        "status": last["status"],
        "message": last["message"],
        "best_iterate": not success,
        "iterations": int(sum(p.get("iterations", 0) for p in phases)),
        "phases": [{k: v for k, v in p.items() if k not in ("x", "last_x", "settings")} for p in phases],
        "wall_time_s": time.perf_counter() - t_start,
        "objective": float(problem.objective(x)),
        "objective_terms": problem.objective_terms(x),
        "max_violation": viol,
        "kkt_residual": float(last.get("kkt_residual", float("nan"))),
        "n_active_constraints": _count_active(problem, x),
        "most_violated": problem.most_violated(x, 10),
        "problem": problem.counts(),
        "contact_drift": contact_drift(problem, x),
        "audit": audit if audit is not None else audit_step(problem, x),
        "refinement": refinement,
        "provenance": provenance(),
    }
    if verbose:
        print(format_audit(summary["audit"]), flush=True)
    arrays = sample_trajectory(problem, x, n_samples)
    arrays["x"] = x
    return WalkResult(summary=summary, arrays=arrays)


__all__ = ["predict_walking", "SOLVERS", "WalkingSettings", "GaitParameters"]
