"""A ProxQP dense QP object kept across SQP iterations: built once, then updated and warm-started.

ProxQP 0.8 quirks handled by the callers (see :mod:`gaitkit.sqp.qp`): results are trusted
only after recomputing residuals, and with box constraints ``results.z`` has ``n_in + n``
entries (box multipliers last).
"""

from __future__ import annotations

import proxsuite

from .settings import SQPSettings

__all__ = ["Holder", "OUT", "STATUS", "configure"]

OUT = proxsuite.proxqp.QPSolverOutput
STATUS = {
    OUT.PROXQP_SOLVED: "solved",
    OUT.PROXQP_MAX_ITER_REACHED: "max_iter",
    OUT.PROXQP_PRIMAL_INFEASIBLE: "primal_infeasible",
    OUT.PROXQP_DUAL_INFEASIBLE: "dual_infeasible",
    OUT.PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE: "closest_feasible",
    OUT.PROXQP_NOT_RUN: "not_run",
}

BACKENDS = {
    "primal-dual": proxsuite.proxqp.dense.DenseBackend.PrimalDualLDLT,
    "primal": proxsuite.proxqp.dense.DenseBackend.PrimalLDLT,
    "automatic": proxsuite.proxqp.dense.DenseBackend.Automatic,
}

IG = proxsuite.proxqp.InitialGuess
WARM_STARTS = {
    "previous-reset": IG.COLD_START_WITH_PREVIOUS_RESULT,
    "previous": IG.WARM_START_WITH_PREVIOUS_RESULT,
    "none": IG.EQUALITY_CONSTRAINED_INITIAL_GUESS,
}


def configure(qp, settings: SQPSettings) -> None:
    s = qp.settings
    s.eps_abs = settings.qp_eps_abs
    s.eps_rel = 0.0
    # ProxQP's default stopping test ignores complementarity; near a degenerate
    # solution that leaves active rows ~1e-11 off their bounds and makes d an
    # ascent direction. The duality-gap test closes it.
    s.check_duality_gap = True
    s.eps_duality_gap_abs = settings.qp_eps_abs
    s.eps_duality_gap_rel = 0.0
    s.max_iter = settings.qp_max_iterations
    s.max_iter_in = settings.qp_max_inner_iterations
    s.verbose = False
    s.compute_timings = False
    s.initial_guess = proxsuite.proxqp.InitialGuess.EQUALITY_CONSTRAINED_INITIAL_GUESS


class Holder:
    """A ProxQP dense QP built once, initialised on first use, then updated + warm-started."""

    def __init__(self, n: int, n_eq: int, n_in: int, settings: SQPSettings) -> None:
        backend = BACKENDS[settings.qp_backend]
        self.qp = proxsuite.proxqp.dense.QP(n, n_eq, n_in, True, dense_backend=backend)
        configure(self.qp, settings)
        self.update_preconditioner = settings.qp_update_preconditioner
        self.next_guess = WARM_STARTS[settings.qp_warm_start]
        self.initialised = False
        self.warm = False

    def run(self, H, g, A, b, C, l, u, lb, ub, cold: bool = False, feasible: bool = False):
        """Solve; ``feasible``: the QP is known to be consistent, so a primal-infeasibility
        verdict of ProxQP would be a false positive and is switched off for this solve."""
        qp = self.qp
        inf_tol = qp.settings.eps_primal_inf
        if feasible:
            qp.settings.eps_primal_inf = 1e-30
        try:
            return self._run(H, g, A, b, C, l, u, lb, ub, cold)
        finally:
            qp.settings.eps_primal_inf = inf_tol

    def _run(self, H, g, A, b, C, l, u, lb, ub, cold):
        qp = self.qp
        if cold:
            qp.settings.initial_guess = IG.EQUALITY_CONSTRAINED_INITIAL_GUESS
        self.warm = (self.initialised and not cold
                     and self.next_guess != IG.EQUALITY_CONSTRAINED_INITIAL_GUESS)
        if not self.initialised:
            qp.init(H, g, A, b, C, l, u, lb, ub)
            self.initialised = True
        else:
            qp.update(H, g, A, b, C, l, u, lb, ub,
                      update_preconditioner=self.update_preconditioner)
        qp.solve()
        qp.settings.initial_guess = self.next_guess
        return qp.results

    def rerun_vectors(self, b, l, u, g=None):
        """Re-solve with new constraint right-hand sides (and gradient ``g``; None: kept),
        same matrices."""
        self.qp.update(g=g, b=b, l=l, u=u, update_preconditioner=False)
        self.qp.solve()
        return self.qp.results
