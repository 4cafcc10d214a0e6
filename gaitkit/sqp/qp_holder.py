"""A ProxQP dense QP object kept across SQP iterations: built once, then updated and warm-started.

ProxQP 0.8 quirks handled by the callers (see :mod:`gaitkit.sqp.qp`): results are trusted
only after recomputing residuals, and with box constraints ``results.z`` has ``n_in + n``
entries (box multipliers last).
"""

from __future__ import annotations

from ..runtime import import_proxsuite
from .settings import SQPSettings

proxsuite = import_proxsuite()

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

IG = proxsuite.proxqp.InitialGuess
#: ProxQP's dense factorisation.  Its automatic choice picks PrimalLDLT when m >> n, which
#: measured 6-9x slower than PrimalDualLDLT on walking-sized QPs (n = 330, m = 1036).
BACKEND = proxsuite.proxqp.dense.DenseBackend.PrimalDualLDLT
#: Initial guess of each solve after the first: the previous primal-dual solution with ProxQP's
#: proximal and penalty parameters reset.  On a walking-sized problem it needed 114 QP
#: iterations where keeping the parameters (WARM_START_WITH_PREVIOUS_RESULT) needed 290 (they
#: suit the old QP only); the equality-constrained guess of a cold start needed more still.
#: Only a solution is a guess: after a solve that did not end solved (primal infeasible, at its
#: iteration limit) the next solve starts cold.  Warm-started from a primal-infeasibility
#: verdict's iterate, the reduced normal QP of a walking solve ran to its iteration limit (3874
#: ProxQP iterations, 23 ms each: 81 s for one QP) where a cold start of the same QP solved in
#: 110 iterations (0.12 s); ``docs/physical_formulation.md``, "Warm starts from a solution only".
NEXT_GUESS = IG.COLD_START_WITH_PREVIOUS_RESULT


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
        self.qp = proxsuite.proxqp.dense.QP(n, n_eq, n_in, True, dense_backend=BACKEND)
        configure(self.qp, settings)
        self.next_guess = NEXT_GUESS
        self.initialised = False
        self.warm = False

    def run(self, H, g, A, b, C, l, u, lb, ub, cold: bool = False, feasible: bool = False):
        """Solve; ``feasible``: the QP is known to be consistent, so a primal-infeasibility
        verdict of ProxQP would be a false positive and is switched off for this solve."""
        qp = self.qp
        inf_tol = qp.settings.eps_primal_inf
        if feasible:
            # negative: ProxQP's test is ``residual <= eps * scale`` and an exact certificate
            # (rows that cancel to 0.0, as in the baseline build) passes eps = 0
            qp.settings.eps_primal_inf = -1.0
        try:
            return self._run(H, g, A, b, C, l, u, lb, ub, cold)
        finally:
            qp.settings.eps_primal_inf = inf_tol

    def _run(self, H, g, A, b, C, l, u, lb, ub, cold):
        qp = self.qp
        if cold:
            qp.settings.initial_guess = IG.EQUALITY_CONSTRAINED_INITIAL_GUESS
        self.warm = self.initialised and qp.settings.initial_guess != IG.EQUALITY_CONSTRAINED_INITIAL_GUESS
        if not self.initialised:
            qp.init(H, g, A, b, C, l, u, lb, ub)
            self.initialised = True
        else:
            # Ruiz equilibration recomputed for the new matrices at every update
            qp.update(H, g, A, b, C, l, u, lb, ub, update_preconditioner=True)
        return self._solve()

    def _solve(self):
        """ProxQP's solve; the next one starts from this result only if it is a solution."""
        qp = self.qp
        qp.solve()
        solved = qp.results.info.status == OUT.PROXQP_SOLVED
        qp.settings.initial_guess = self.next_guess if solved else IG.EQUALITY_CONSTRAINED_INITIAL_GUESS
        return qp.results

    def rerun_vectors(self, b, l, u, g=None):
        """Re-solve with new constraint right-hand sides (and gradient ``g``; None: kept),
        same matrices."""
        self.qp.update(g=g, b=b, l=l, u=u, update_preconditioner=False)
        return self._solve()
