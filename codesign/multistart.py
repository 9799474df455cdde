"""A screened multi-start: the best full solve over several starts, most starts only screened.

A front's cold multi-start at its ends (:mod:`codesign.pareto`) solves its first start in full and
then only *screens* each further start: a dozen IPOPT iterations at a loose tolerance
(:meth:`codesign.nlp.CoDesignNLP.run` with ``screen``, :data:`codesign.nlp._IPOPT_SCREEN`).  A start
is solved in full, from the same point, only where its screen may beat the best found so far: it
converged, or is still on its way, at a level above the best's by more than :data:`SCREEN_MARGIN`.
Should the first start fail, every start is solved in full, as without the screen.

The screen is local, not a bound: a start still below the best after a dozen iterations can end
above it.  On every shipped task the screened ends are those of every start solved in full
(tests/test_pareto_screen.py), and a front's end that was only a local optimum would shorten the
front, every point of it still meeting every requirement.  The solve's own first leximin stage, whose
level *is* the recommendation, keeps every start in full: screened, it lost its optimum on a variant
of the completed plant's task (tests/test_solve_screen.py).  The feasibility phase
(:func:`codesign.optimize._feasibility`) keeps every start in full too: its flat max-min optimum ties
starts at different designs, and which one it reports is the multi-start's answer.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

__all__ = ["SCREEN_MARGIN", "best_start", "excess_violation", "may_beat"]

#: How far above the best level a screened start must be to be solved in full: above the
#: screen's own accuracy (its tolerance 1e-5), so that a start tying the best is not solved again.
SCREEN_MARGIN = 1e-4


def may_beat(screened, level_index: int, best_level: float, margin: float = SCREEN_MARGIN) -> bool:
    """Whether a screen ``(ok, status, x)`` may beat ``best_level``: converged or still on its
    way (the iteration limit), finite, at a level ``x[level_index]`` above it by ``margin``."""
    ok, status, x = screened[:3]
    on_way = ok or status == "Maximum_Iterations_Exceeded"
    return bool(on_way and np.all(np.isfinite(x)) and x[level_index] > best_level + margin)


def best_start(x0s: Sequence[np.ndarray], full: Callable, screen: Callable, level: Callable, level_index: int):
    """The best full solve over ``x0s`` (the first best kept), most starts only screened.

    Parameters
    ----------
    x0s : sequence of arrays
        The starts, the preferred one first (it is always solved in full).
    full : callable
        ``full(x0)``: the full solve from ``x0``, its result or None when IPOPT failed
        (its return status checked by the caller).
    screen : callable
        ``screen(x0)``: the screen's ``(ok, status, x, ...)`` from ``x0``.
    level : callable
        ``level(result)``: the level a full result reached (larger is better).
    level_index : int
        Where the level sits in the screen's ``x``.

    Returns
    -------
    The best full result, or None when no start solved.
    """
    best = None
    for x0 in x0s:
        if best is not None and not may_beat(screen(x0), level_index, level(best)):
            continue
        got = full(x0)
        if got is not None and (best is None or level(got) > level(best)):
            best = got
    return best


def excess_violation(nlp, status: str, x, params) -> float:
    """The level a run's rows do not support: their violation beyond IPOPT's constraint tolerance,
    in level units (each violated row's excess over its ``|∂g/∂t|``; infinite for a row without ``t``).

    0 for a ``Solve_Succeeded`` point (IPOPT met ``constr_viol_tol``).  A point only
    ``Solved_To_Acceptable_Level`` may violate its rows by more, and its level be higher by as
    much without being better: a multi-start must not prefer it for a gain within that excess,
    else the next stage holds a level no design reaches (its holds infeasible, a looser retry).
    """
    if status != "Solved_To_Acceptable_Level":
        return 0.0
    from .nlp import _IPOPT

    g = np.array(nlp.solver.get_function("nlp_g")(x, params)).ravel()
    over = np.maximum(nlp.lbg - g, g - nlp.ubg) - _IPOPT["ipopt.constr_viol_tol"]
    rows = over > 0.0
    if not np.any(rows):
        return 0.0
    slope = np.abs(np.array(nlp._dg_dt(x, params)).ravel()[rows])
    return float(np.max(over[rows] / slope)) if np.all(slope > 0.0) else math.inf
