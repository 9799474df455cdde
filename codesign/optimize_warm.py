"""A solve started from a neighbouring point's design: the points of a sweep (issue 17).

A cold :func:`codesign.optimize.solve` sizes the task by the GP (cvxpy) and
multi-starts the first leximin stage from the GP's start and a Latin hypercube
of eight more.  Neighbouring points of a sweep differ in a bound or a fixed
value, and the neighbour's optimum is a start close to this point's, so here
the first stage runs from that design alone, on the structure's shared NLP
(:mod:`codesign.nlp_structure`), and the GP is not solved at all (a sweep row
needs no windows; a design meeting every requirement certifies feasibility).

The answer is protected by a guard: the first stage from the neighbour must
succeed with a non-negative level at least as high (to 1e-9, the cold
multi-start's own tie) as the first stage from a cheap cold probe — the first
point of the cold multi-start's Latin hypercube — and the leximin must end
verified by the dense check.  Otherwise :func:`solve_from` returns None and the
caller solves cold (which also gives an infeasible point its GP certificate and
its diagnosis); :func:`solve_near` says too whether the start met no design there
(its first stage converged below level zero), so that the cold solve may ask its
feasibility phase first.
"""

from __future__ import annotations

import math
from types import MappingProxyType
from typing import Mapping

from .leximin import Stage
from .nlp import CoDesignNLP
from .parallel import run_all
from .optimize import _N_STARTS, _SEED, Solution, _lhs, _optimal, _optimise, _Stager, _starts
from .sizing import Sizing
from .spec import Problem

__all__ = ["solve_from", "solve_near", "solve_seeded", "warm_values", "PROBE_TIE"]

#: The first stage from the neighbour is kept unless the cold probe beats it by more than this
#: (the same margin by which a later start of the cold multi-start must beat the GP's start).
PROBE_TIE = 1e-9


class _Rejected(Exception):
    """The warm first stage is not trusted: the caller solves cold.  ``no_design``: it converged,
    at a level below zero (the start, re-solved here, meets no design)."""

    def __init__(self, message: str, no_design: bool = False):
        super().__init__(message)
        self.no_design = no_design


class _GuardedStager(_Stager):
    """The first stage of the first round from the warm start, checked against the cold probe;
    every later stage and round as in :class:`codesign.optimize._Stager`."""

    def __init__(self, nlp: CoDesignNLP, weights, start, probe, first=None):
        super().__init__(nlp, weights, [start])
        self.probe = probe
        self.guarded = False
        self.first = first  # the first stage from ``start``, when already run (a catalog screen's)

    def __call__(self, fixed, active, warm):
        if warm is not None or self.guarded:
            return super().__call__(fixed, active, warm)
        self.guarded = True
        nlp = self.nlp
        a, b = self.ab(fixed, active)
        runs = None
        if self.first is not None:
            best, statuses = self.first, []
        else:
            # The probe starts beside the warm start where a child is forked, and is dropped unread where
            # the one-process route would not run it (codesign.parallel.run_all's first_decides).
            runs = run_all(nlp, [((x0, a, b), {"lam": None}) for x0 in (self.starts[0], self.probe)],
                           first_decides=lambda run: run[0] and run[2][nlp.n_free] >= 0.0)
            best, statuses = self._best([(self.starts[0], None)], a, b, runs=runs[:1])
        if best is None:
            raise _Rejected(f"the warm first stage failed ({', '.join(statuses)})")
        level = float(best[0][nlp.n_free])
        if level < 0.0:
            raise _Rejected("the warm first stage meets no design: the cold solve decides (and diagnoses)",
                            no_design=True)
        probe, _ = self._best([(self.probe, None)], a, b, runs=runs[1:] if runs is not None else None)
        if probe is not None and probe[0][nlp.n_free] > level + PROBE_TIE:
            raise _Rejected("the cold probe reached a higher first level than the warm start")
        x, lam_g, params = best
        share, sens = nlp.requirement_multipliers(x, lam_g, params)
        self.stage_sensitivities = [sens]
        return Stage(level, {r: share[r] for r in active}, (x, lam_g, params))


def warm_values(problem: Problem, design: Mapping[str, float]) -> dict[str, float]:
    """The start for ``problem`` from a neighbour's ``design``: its free values clipped into this
    problem's bounds, this problem's own fixed values (a swept fixed value is this point's)."""
    out = {}
    for p in problem.parameters:
        if p.fixed:
            out[p.name] = p.value
        else:
            v = design.get(p.name)
            ok = isinstance(v, (int, float)) and math.isfinite(v) and v > 0
            out[p.name] = min(max(float(v), p.lower), p.upper) if ok else math.sqrt(p.lower * p.upper)
    return out


def _probe(nlp: CoDesignNLP, values: Mapping[str, float], seed: int):
    """The cold multi-start's second start (its Latin hypercube's first point), without the GP:
    its fixed values are the problem's own, as the GP's start holds them."""
    row = _lhs(_N_STARTS, nlp.n_free, seed)
    start = dict(values)
    if nlp.n_free:
        for p, ui in zip(nlp.free, row[0]):
            start[p.name] = math.exp(math.log(p.lower) + ui * (math.log(p.upper) - math.log(p.lower)))
    return nlp.x0(start)


def solve_from(problem: Problem, design: Mapping[str, float], *, seed: int = _SEED,
               refine_rounds: int = 8) -> Solution | None:
    """The leximin of ``problem`` started from a neighbouring point's ``design``, or None
    (:func:`solve_near`'s solution, which see)."""
    return solve_near(problem, design, seed=seed, refine_rounds=refine_rounds)[0]


def solve_near(problem: Problem, design: Mapping[str, float], *, seed: int = _SEED,
               refine_rounds: int = 8) -> tuple[Solution | None, bool]:
    """The leximin of ``problem`` started from a neighbouring point's ``design``, and why not.

    Parameters
    ----------
    problem : Problem
        A task without tolerances (a robust solve has its own scenarios).
    design : mapping
        The recommended design of a neighbouring task of the same structure (SI).
    seed, refine_rounds
        As :func:`codesign.optimize.solve`.

    Returns
    -------
    solution : Solution or None
        ``status == "optimal"``, verified by the dense check like a cold solve's; its
        ``sizing`` holds no GP result (``status`` ``"not solved"``, the task's own bounds as
        windows, the start used).  None when the guard rejects the warm start, or the
        leximin does not end optimal: then the cold :func:`codesign.optimize.solve` answers.
    no_design : bool
        The guard rejected the start because its first stage converged at a level below zero:
        the neighbour's design, re-solved on this task, meets no design.  The cold solve may then
        ask its feasibility phase first (``feasibility_first``), the likely verdict being infeasible.
    """
    nlp = CoDesignNLP(problem)
    values = warm_values(problem, design)
    weights = dict(problem.weights)
    stager = _GuardedStager(nlp, weights, nlp.x0(values), _probe(nlp, values, seed))
    try:
        out = _optimise(problem, nlp, weights, list(stager.starts), refine_rounds, stager=stager)
    except _Rejected as why:
        return None, why.no_design
    if out is None or out[0] != "optimal":
        return None, False
    sizing = Sizing(True, "not solved", MappingProxyType({p.name: (p.lower, p.upper) for p in problem.parameters}),
                    MappingProxyType(values), MappingProxyType({}))
    return _optimal(problem, nlp, weights, out, sizing), False


def solve_seeded(problem: Problem, sizing: Sizing, first, *, seed: int = _SEED,
                 refine_rounds: int = 8) -> Solution | None:
    """The cold solve of ``problem`` whose first run is already done (a catalog screen's), or None.

    The cold :func:`codesign.optimize.solve` runs its first leximin stage from the GP's start,
    then from each of its Latin hypercube's eight points, keeping a later start's answer only
    where it beats the GP start's by more than 1e-9.  ``first`` is that first run, from
    :func:`codesign.catalog_screen.first_stage` on ``problem`` and ``sizing`` (the same NLP, the
    same start: bit for bit).  Here the hypercube's first point is the guard (:data:`PROBE_TIE`,
    as for a sweep's warm start) instead of all eight: where it does not beat the GP's start, the
    leximin continues from ``first`` exactly as the cold solve does when the GP's start wins.

    Returns
    -------
    Solution or None
        As the cold ``solve(problem, sizing=sizing)``'s (``sizing`` kept); None when the
        guard rejects the first stage or the leximin does not end optimal: then the
        caller solves cold (which also diagnoses an infeasible task).
    """
    nlp = CoDesignNLP(problem)
    weights = dict(problem.weights)
    starts = _starts(nlp, sizing, seed)
    stager = _GuardedStager(nlp, weights, starts[0], starts[1] if len(starts) > 1 else starts[0], first=first)
    try:
        out = _optimise(problem, nlp, weights, starts, refine_rounds, stager=stager)
    except _Rejected:
        return None
    if out is None or out[0] != "optimal":
        return None
    return _optimal(problem, nlp, weights, out, sizing)
