"""The best linear spring of a nonlinear-spring task: the comparison the paper asked for (issue 16),
computed beside the profile's solve where a core is free (issue 17).

:func:`linear_comparison` solves the task with a linear spring anywhere in the profile's span of
rates (:func:`linear_problem`) by :func:`codesign.optimize.solve`.  It reads the task alone, so
``codesign solve`` need not do it after the profile's SLSQP: :func:`linear_ahead` starts it in a
forked child as the command starts (:class:`codesign.review_fork.Beside`, the rules of the report's
children: Linux, a core free by the load average, ``CODESIGN_FORK``, one thread), and
:func:`codesign.springs_solve.solve_profile` takes its value from there (``linear=``).  The child runs
the very code this process would, so the value is the same; one that raised, died or hung leaves it to
this process (:meth:`~codesign.review_fork.Beside.results`), which then computes it as before.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from . import springs
from .spec import Parameter, Problem
from .springs_analysis import _FLOOR

__all__ = ["LinearAhead", "linear_ahead", "linear_comparison", "linear_problem"]


def linear_problem(problem: Problem) -> Problem:
    """The same task with a linear spring anywhere in the profile's span of rates."""
    spring = problem.spring
    if spring["type"] == "dual_rate":
        lo = springs.series_rate(spring["soft_rate"][0], spring["stiff_rate"][0])
        hi = spring["stiff_rate"][1]
    else:
        prof = springs.Profile("table", forces=spring["forces"], deflections=spring["deflections"])
        ks = [prof.stiffness(f) for f in np.linspace(0.0, prof.forces[-1], 200)]
        lo, hi = min(ks), max(ks)
    rate = Parameter("spring_rate", lo, hi, f"{lo:.4g} … {hi:.4g} N/m (the profile's span)")
    params = tuple(rate if p.name == "spring_rate" else p for p in problem.parameters)
    reqs = tuple(dataclasses.replace(r, forces=None) for r in problem.requirements)
    return dataclasses.replace(problem, parameters=params, requirements=reqs, spring=None)


def linear_comparison(problem: Problem) -> dict:
    """The best linear spring's leximin on the same task, or ``"infeasible"``."""
    from .optimize import solve

    linear = linear_problem(problem)
    # Only the verdict and the closest design are read here, not the relaxations (each re-solved, about
    # half of this solve); where the closest design comes from a relaxation, they are computed after all.
    sol = solve(linear, diagnose=False)
    if sol.status != "optimal" and sol.analysis is None:
        sol = solve(linear)
    out = {"status": sol.status, "leximin": list(sol.leximin) if sol.status == "optimal" else "infeasible"}
    if sol.analysis is not None:
        out["spring_rate"] = sol.analysis.design.spring_rate
        if sol.status != "optimal":
            logs = [math.log(m.margin) if m.margin and m.margin > 0 else _FLOOR
                    for m in sol.analysis.requirements.values()]
            out["closest_smallest_log_margin"] = min(logs)
    return out


class LinearAhead:
    """:func:`linear_comparison` of one task, started in a forked child (:func:`linear_ahead`).

    :meth:`value` for the task it was started for gives the child's answer (or computes it here
    when the child gave none); any other task is computed here.  :meth:`cancel` on every way out
    (the child is ended and reaped; a dropped one is ended too).
    """

    def __init__(self, problem: Problem):
        from .review_fork import Beside

        self.problem = problem
        self._pool = Beside([("linear", lambda: linear_comparison(problem))])

    def value(self, problem: Problem) -> dict:
        """``linear_comparison(problem)``: the child's, for the task it was started for."""
        if problem is not self.problem:
            return linear_comparison(problem)
        return self._pool.results()["linear"]

    def cancel(self) -> None:
        self._pool.cancel()


def linear_ahead(problem: Problem) -> LinearAhead | None:
    """:func:`linear_comparison` of ``problem`` started now in a forked child, where
    :func:`codesign.review_fork.worth_forking`; else None (it is computed when asked, here)."""
    from .review_fork import worth_forking

    if not worth_forking():
        return None
    try:
        return LinearAhead(problem)
    except OSError:  # no fork to be had (out of processes): computed here
        return None
