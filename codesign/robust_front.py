"""Fronts, sweeps and catalog searches of a task with tolerances: worst-case metrics.

A front of a toleranced task is a front of *worst-case* metrics: every point
meets every requirement on the whole tolerance box, and its objective values
are the worst the box can build.  The front solver (:mod:`codesign.pareto`)
never learns of tolerances: it runs on a problem carrying scenarios
(``Problem.scenarios``), so each ε-constraint point imposes every requirement
and every objective row on each of them.  This module chooses the scenarios
and checks the result:

* start from the scenarios of the task's robust solve (:func:`codesign.robust.solve`);
* solve the front on them, check every point over the box (every vertex and
  :data:`FRONT_SAMPLES` interior samples, :func:`codesign.robust.check`'s
  points), add the worst scenario of each requirement that a point misses and
  of each objective that the box puts below the scenarios' worst, re-solve,
  for up to :data:`ROUNDS` rounds; a point still missing a requirement after
  the last is dropped, so every point returned meets them all on the check;
* value each point by its objectives' worst over the checked points, then the
  non-dominated filter and the hypervolume on those values.

Speed (issue 17), each route the same numbers to the bit: ``codesign pareto`` solves each round's
front with its later ends and upper half in a forked child (``parallel_ends``); a front from a known
design (the report's two) finds its solver's multi-start starts only if a solve from that design
fails (:data:`DEFER_STARTS`), skipping the feasibility phase that finds them.

Sweeps call :func:`codesign.robust.solve` per point (cutting planes per point);
:func:`choose_parts_robust` ranks catalog parts on the scenarios of the
continuous robust design and refines the chosen one's by cutting planes.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import replace
from types import MappingProxyType

import numpy as np

from . import robust
from .pareto import (
    OBJECTIVES,
    ParetoFront,
    ParetoPoint,
    front_order,
    hypervolume,
    pareto_front,
)
from .spec import Problem, Requirement

__all__ = ["DEFER_STARTS", "FRONT_SAMPLES", "ROUNDS", "choose_parts_robust", "robust_front", "solution_front_parts", "solution_fronts", "worst_objectives",
           "worst_objectives_many"]

#: Interior samples of each front point's check (besides every vertex).
FRONT_SAMPLES = 100
#: Cutting-plane rounds of a front.
ROUNDS = 3
_TOL = 1e-3


def _augmented(problem: Problem, objectives: Sequence[str]) -> Problem:
    """The problem with one unit-bound row per objective: its margin is the metric (or its inverse)."""
    impedance = problem.requirement("impedance")
    rows = tuple(Requirement(f"objective.{o}", OBJECTIVES[o][0], "min" if OBJECTIVES[o][1] == "max" else "max",
                             1.0, OBJECTIVES[o][2], "1", band=impedance.band if impedance else None)
                 for o in objectives)
    return replace(problem, requirements=problem.requirements + rows, scenarios=())


def _value(margin: float, sense: str) -> float:
    """An objective's metric from its unit-bound row's margin (``sense`` of the objective)."""
    return margin if sense == "max" else (1.0 / margin if margin > 0 else math.inf)


def worst_objectives(problem: Problem, values: Mapping[str, float], objectives: Sequence[str],
                     points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Margins of the requirements and objective values (SI) of a design at box points.

    Returns (requirement margins, points × requirements; objective values, points × objectives).
    """
    return worst_objectives_many(problem, [values], objectives, points)[0]


def worst_objectives_many(problem: Problem, designs, objectives: Sequence[str],
                          points: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """:func:`worst_objectives` of each of several designs, their plants analysed together
    (:func:`codesign.robust.margins_at_many`: each design's figures are its own to the last bit)."""
    aug = _augmented(problem, objectives)
    n = len(problem.requirements)
    senses = [OBJECTIVES[o][1] for o in objectives]
    out = []
    for m in robust.margins_at_many(aug, designs, points):
        vals = np.array([[_value(x, s) for x, s in zip(row, senses)] for row in m[:, n:]])
        out.append((m[:, :n], vals))
    return out


def _worst(vals: np.ndarray, senses) -> np.ndarray:
    return np.array([vals[:, k].min() if s == "max" else vals[:, k].max() for k, s in enumerate(senses)])


def _to_y(values, senses) -> np.ndarray:
    return np.array([math.log(v) if s == "max" else -math.log(v) for v, s in zip(values, senses)])


def robust_front(problem: Problem, objectives: Sequence[str] | None = None, points: int | None = None,
                 progress=None, hold: Mapping[str, float] | None = None, start: Mapping[str, float] | None = None,
                 include=None, scenarios: Sequence[Mapping[str, float]] | None = None,
                 samples: int = FRONT_SAMPLES, seed: int = 0, parallel_ends: bool = False) -> ParetoFront:
    """The front of worst-case metrics of a task with tolerances (module docstring).

    Parameters
    ----------
    problem : Problem
        With ``tolerances``; its ``scenarios`` are ignored.
    objectives, points, progress, hold, start
        As :func:`codesign.pareto.pareto_front`.
    include : Analysis, optional
        The robust recommendation, offered as a point (valued and checked like the others).
    scenarios : sequence of dict, optional
        Box coordinates to start from; by default those of :func:`codesign.robust.solve` of the task.
    samples : int
        Interior samples of each point's check.
    parallel_ends : bool
        Each round's front with its later ends and the upper half of its ε-chain in a forked child
        (:func:`codesign.pareto.pareto_front`'s ``parallel_ends``: the same numbers to the bit), for a
        command's own process (``codesign pareto``); a front with ``start`` is solved in one process.

    Returns
    -------
    ParetoFront
        Its points' ``values`` are worst-case objective values over the checked points of the box, and so are
        the objectives' metrics of their analyses (the rest of each analysis is over the scenarios).
    """
    base = replace(problem, scenarios=())
    objectives = tuple(objectives or problem.pareto_objectives)
    senses = tuple(OBJECTIVES[o][1] for o in objectives)
    if scenarios is None:
        scenarios = _robust_scenarios(base)
        if scenarios is None:
            return ParetoFront(problem.name, objectives, senses, (), (), 0.0, 0)
    scen = [dict(c) for c in scenarios]
    box = robust.box_points(base, samples, seed)
    solves = 0
    for k in range(ROUNDS):
        on = replace(base, scenarios=tuple(scen))
        # From a known design the multi-start's starts are seldom read: found only if they are.
        solver = _deferred_solver(on, objectives) if start is not None else None
        try:
            front = pareto_front(on, objectives, points, progress, hold, start, solver=solver,
                                 parallel_ends=parallel_ends)
        except _NoStarts:  # the one-process route's front solver would have been None: its answer
            front = pareto_front(on, objectives, points, progress, hold, start, parallel_ends=parallel_ends)
        solves += front.solves
        checked, added = [], False
        # Every point on the box and on the scenarios, in one batch (each point's figures its own).
        at = np.vstack([box, _rows(base, scen)])
        figures = worst_objectives_many(base, [pt.design for pt in front.points], objectives, at)
        for pt, (rm_all, ov_all) in zip(front.points, figures):
            rm, ov, ov_s = rm_all[:len(box)], ov_all[:len(box)], ov_all[len(box):]
            checked.append((pt, rm, ov))
            new = [int(np.argmin(rm[:, j])) for j in range(rm.shape[1]) if rm[:, j].min() < 1.0 - _TOL]
            w_box, w_scen = _worst(ov, senses), _worst(ov_s, senses)
            for j, s in enumerate(senses):
                if abs(math.log(w_box[j] / w_scen[j])) > _TOL:
                    new.append(int(np.argmin(ov[:, j]) if s == "max" else np.argmax(ov[:, j])))
            for i in new:
                c = {t.name: float(x) for t, x in zip(base.tolerances, box[i])}
                if c not in scen:
                    scen.append(c)
                    added = True
        if not added or k == ROUNDS - 1:
            break
    found = [(pt.analysis, _worst(ov, senses)) for pt, rm, ov in checked if rm.min() >= 1.0 - _TOL]
    offered = None
    if include is not None:
        rm, ov = worst_objectives(base, include.design.to_dict(), objectives, box)
        if rm.min() >= 1.0 - _TOL:
            offered = len(found)
            found.append((include, _worst(ov, senses)))
    if not found:
        return ParetoFront(problem.name, objectives, senses, (), (), 0.0, solves)
    y = np.array([_to_y(v, senses) for _, v in found])
    order, recommended = front_order(y, offered)
    pts = tuple(ParetoPoint(_valued(found[i][0], objectives, found[i][1]), tuple(float(v) for v in found[i][1]))
                for i in order)
    yk = y[order]
    span = yk.max(axis=0) - yk.min(axis=0)
    reference = tuple(float(v) for v in yk.min(axis=0) - 0.1 * np.where(span > 0, span, 1.0))
    return ParetoFront(problem.name, objectives, senses, pts, reference, hypervolume(yk, reference), solves,
                       tuple(hold or ()), recommended)


#: Whether a front with a ``start`` defers its solver's multi-start starts until they are read
#: (:func:`_deferred_solver`).  False only to check against the solver built as
#: :func:`codesign.pareto.pareto_front` builds it (``tests/test_robust_front_fork.py``): the same fronts to the bit.
DEFER_STARTS = True


class _NoStarts(Exception):
    """The deferred starts found the task infeasible: :func:`codesign.pareto.front_solver` would have
    returned None, and the front is the one :func:`codesign.pareto.pareto_front` gives then."""


class _Centre:
    """A sizing as :class:`codesign.pareto._FrontSolver` reads one: feasible, its start the GP-free centre."""

    feasible = True

    def __init__(self, start):
        self.start = start


class _DeferredStarts(Sequence):
    """A front solver's multi-start starts, found when first read, as its constructor finds them without
    a sizing: the centre replaced by the NLP's feasibility point (:func:`codesign.pareto._nlp_start`),
    or the GP's hypercube should that fail.

    They are found on the refinement slots the solver had when built (the constructor's), and what the
    feasibility solves leave on the NLP (slots, solve count, bound multipliers) is put back, so every
    later solve sees what it sees when the constructor found them: the front is the same to the bit.
    A front from a known design (the report's, from the recommendation) never reads them unless a
    solve from that design fails: the feasibility phase (0.1–0.2 s on the toleranced knee) is skipped.
    """

    def __init__(self, fs, problem: Problem, centre_starts):
        self._fs, self._problem, self._centre = fs, problem, list(centre_starts)
        self._slots = {k: v.copy() for k, v in fs.nlp.extra.items()}
        self._found = None

    def _starts(self) -> list:
        if self._found is None:
            from .optimize import _starts
            from .pareto import _nlp_start
            from .sizing import size

            nlp = self._fs.nlp
            kept = (nlp.extra, nlp.solves, getattr(nlp, "last_lam_x", None))
            nlp.extra = {k: v.copy() for k, v in self._slots.items()}
            try:
                x = _nlp_start(self._problem, nlp, self._centre)
                if x is not None:
                    found = [x] + self._centre[1:]
                else:
                    sizing = size(self._problem)
                    if not sizing.feasible:
                        raise _NoStarts()
                    found = _starts(nlp, sizing)
            finally:
                nlp.extra, nlp.solves = kept[0], kept[1]
                if kept[2] is not None:
                    nlp.last_lam_x = kept[2]
            self._found = found
        return self._found

    def __len__(self) -> int:
        return len(self._starts())

    def __getitem__(self, i):
        return self._starts()[i]


def _deferred_solver(problem: Problem, objectives):
    """:func:`codesign.pareto.front_solver` of ``problem`` as :func:`codesign.pareto.pareto_front` builds
    it (no sizing: the centre's references), its starts deferred (:class:`_DeferredStarts`); None where
    not :data:`DEFER_STARTS` or the centre gives no usable reference (then the constructor asks the GP)."""
    from .metrics import Design, evaluate
    from .pareto import _centre, front_solver

    if not DEFER_STARTS:
        return None
    centre = _centre(problem)
    # The constructor's references, as it takes them: where one is unusable it asks the GP instead.
    at = evaluate(problem, Design.from_mapping(centre))
    if not all(math.isfinite(r) and r > 0.0 for r in (float(at.metrics[OBJECTIVES[o][0]]) for o in objectives)):
        return None
    fs = front_solver(problem, objectives, sizing=_Centre(centre))
    if fs is None:
        return None
    fs.starts = _DeferredStarts(fs, problem, fs.starts)
    return fs


def _robust_scenarios(problem: Problem):
    """The scenarios of the task's robust solve, without its final report (None: no robust design)."""
    from .optimize import solve as solve_nominal

    seed = problem.robust.seed
    if problem.robust.method == "worst_case":
        sol, _, scen, _ = robust._worst_case(problem, solve_nominal, seed)
    else:
        from .robust_yield import solve_yield

        nominal = solve_nominal(problem)
        if nominal.status != "optimal":
            return None
        sol, scen, _ = solve_yield(problem, solve_nominal, seed, nominal)
    return scen if sol.status == "optimal" else None


def _valued(analysis, objectives, worst):
    """The analysis with each objective's metric at its worst over the box (what the front shows)."""
    metrics = dict(analysis.metrics)
    metrics.update({OBJECTIVES[o][0]: float(v) for o, v in zip(objectives, worst)})
    return replace(analysis, metrics=MappingProxyType(metrics))


def _rows(problem: Problem, scen) -> np.ndarray:
    return np.array([[c[t.name] for t in problem.tolerances] for c in scen], dtype=float).reshape(
        -1, len(problem.tolerances))


def choose_parts_robust(problem: Problem, progress=None):
    """Catalog parts for a task with tolerances: ranked on the continuous robust design's scenarios.

    Every combination is solved with the requirements imposed on the scenarios of
    :func:`codesign.robust.solve` of the continuous task; the best is then refined by cutting planes
    over the box (its own worst scenarios added until none is worse) and reported like a robust solve.

    Returns
    -------
    (codesign.catalog.PartsChoice, codesign.optimize.Solution)
        The choice (continuous: the robust continuous design) and the chosen parts' robust solution.
    """
    from .catalog import _variant, choose_parts

    continuous = robust.solve(problem)
    if continuous.status != "optimal":
        return None, continuous
    scen = continuous.robust.coords
    choice = choose_parts(replace(problem, scenarios=scen), progress=progress)
    choice = replace(choice, continuous=continuous)
    if choice.best is None:
        return choice, choice.solution()
    variant = replace(_variant(problem, choice.best.candidate), scenarios=())
    refined = robust.solve(variant, start=scen)
    if refined.status == "optimal":
        refined = replace(refined, parts=choice)
    return choice, refined


def solution_fronts(solution, progress=None):
    """:func:`codesign.review.fronts` of a robust solution: the worst-case front through it, and the plain one.

    As there, the weighted requirements that are not objectives are held at the solution's (worst-case)
    margins so that the recommendation lies on the first front; both start from its scenarios, their ends
    from its design (the multi-start only should that fail).
    """
    main, beside = solution_front_parts(solution, progress)
    through, plain = main()
    for part in beside:
        plain = part[1]()
    return through, plain


def solution_front_parts(solution, progress=None):
    """:func:`solution_fronts` as :func:`codesign.review.front_parts` gives it: ``(main, beside)``,
    ``main()`` the front through the solution (and None), ``beside`` ``[("context_front", compute)]``
    the plain front where there is one.  Each robust front solves on front solvers of its own, built
    from the task alone (:func:`robust_front`), so neither reads what the other leaves behind.
    """
    if solution.status != "optimal":
        return (lambda: (None, None)), []
    problem = solution.problem
    objectives = set(problem.pareto_objectives)
    weights = dict(problem.weights)
    hold = {n: w * lvl - 1e-7 for n, lvl in solution.levels.items() if n not in objectives
            for w in [weights[n]] if w * lvl > 1e-6}
    scen = solution.robust.coords
    start = solution.analysis.design.to_dict()
    _prebuild(problem, scen)

    def main():
        return robust_front(problem, progress=progress, hold=hold, start=start, include=solution.analysis,
                            scenarios=scen), None

    # The plain front's ends start from the recommendation too (it meets every requirement on the
    # scenarios, and more: the plain front drops the holds), the multi-start only should that fail.
    beside = [("context_front", lambda: robust_front(problem, points=12, scenarios=scen, start=start))] if hold else []
    return main, beside


def _prebuild(problem: Problem, scen) -> None:
    """Build (or find built) the NLP both fronts of :func:`solution_front_parts` solve their first
    round on: the task on its robust solve's scenarios with the fronts' objective rows (their
    reference values are parameters or, in the completed plant's key, only their sign).  Built
    here, before a child is forked beside the first front, the child inherits the build instead
    of building it again; either front then takes it from the cache as built
    (:data:`codesign.nlp_structure.BUILT`), so nothing it computes changes.
    """
    from .nlp import CoDesignNLP
    from .nlp_structure import front_rows

    base = replace(problem, scenarios=())
    on = replace(base, scenarios=tuple(dict(c) for c in scen))  # as robust_front's first round has it
    CoDesignNLP(on, front_rows(on, tuple(problem.pareto_objectives)))
