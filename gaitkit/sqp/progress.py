"""Fixed-width iteration table, logged to ``gaitkit.sqp`` and printed when verbose."""

from __future__ import annotations

import logging
import math

from .result import IterationRecord, SQPResult

__all__ = ["ProgressTable", "logger"]

logger = logging.getLogger("gaitkit.sqp")

_HEADER = (f"{'iter':>5} {'objective':>14} {'max viol':>10} {'KKT res':>10} "
           f"{'alpha':>9} {'QP it':>6} {'time [s]':>9}  note")


def _num(value: float, width: int, fmt: str) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return f"{'-':>{width}}"
    return f"{value:>{width}{fmt}}"


class ProgressTable:
    """Emit the iteration table.

    Parameters
    ----------
    verbose : bool
        Also ``print`` each line.
    title : str
        First line (problem size, phase).
    """

    def __init__(self, verbose: bool, title: str) -> None:
        self.verbose = verbose
        self._header_done = False
        self._emit(title)

    def line(self, text: str) -> None:
        """A free-text line (before the first row)."""
        self._emit(text)

    def _emit(self, line: str) -> None:
        logger.info(line)
        if self.verbose:
            print(line, flush=True)

    def row(self, rec: IterationRecord, note: str = "") -> None:
        """One line for an iteration record (the header precedes the first)."""
        if not self._header_done:
            self._emit(_HEADER)
            self._header_done = True
        line = (f"{rec.iteration:>5d} {_num(rec.objective, 14, '.7e')} "
                f"{_num(rec.max_violation, 10, '.3e')} {_num(rec.kkt_residual, 10, '.3e')} "
                f"{_num(rec.alpha if rec.alpha > 0 else None, 9, '.2e')} {rec.qp_iterations:>6d} {rec.time:>9.3f}  {note}")
        self._emit(line.rstrip())

    def summary(self, result: SQPResult) -> None:
        """Closing line."""
        t = result.timings
        self._emit(
            f"SQP {result.status}: {result.message}; objective {result.objective:.10g}, "
            f"max violation {result.max_violation:.3e}, KKT {result.kkt_residual:.3e}, "
            f"{result.iterations} iterations, {result.n_evaluations} evaluations, "
            f"{result.n_active} active; time {t.get('total', 0.0):.3f} s "
            f"(evaluation {t.get('evaluation', 0.0):.3f} s, QP {t.get('qp', 0.0):.3f} s)")
