"""Pareto fronts by the ε-constraint method on the co-design NLP.

Each objective is a *virtual* row of :class:`codesign.optimize.CoDesignNLP`
(a log-margin against a reference value, inactive unless used), so every
requirement of the task stays a hard constraint and one solver serves every
point.  Two objectives: the two ends are found first, each lexicographically
(the best of one objective, then the best of the other at that value), and ε
runs on a log grid between them, from both ends toward the middle, each point
warm-started from its neighbour (from the secant of the last two, once there are
two; :mod:`codesign.pareto_chain`).  An end's multi-start
solves its first start in full and screens the others (a dozen iterations):
only a start whose screen may beat the best is solved in full, from the same
point (``_FrontSolver._best_start``; the screen is local, see :mod:`codesign.multistart`).
The command's own front (``parallel_ends``) solves the ends after the first in a forked child
beside it, taking its answers only where they are the sequential ones (:mod:`codesign.pareto_ends`);
that child then walks the grid's upper half while this process walks the lower half.
Three objectives: a grid of ε pairs between the extremes of the payoff table.
Every point is a KKT point of the NLP, checked on a dense frequency grid (and
re-solved after refinement) and re-analysed by :mod:`codesign.metrics`; then a
non-dominated filter.  Where another requirement stops the front (a resolution
cap, an area bound) the lexicographic ends stop it there: no dominated tail.

The hypervolume is measured in log space, ``y = ±ln(metric)`` (``+`` for an
objective maximised), from a reference point stated with the front.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from .metrics import Analysis, Design, evaluate
from .multistart import best_start
from .nlp import INACTIVE, CoDesignNLP, SolveError
from .nlp_structure import front_rows
from .pareto_chain import walk_halves
from .pareto_ends import LaterEnds, forkable
from .optimize import _starts
from .sizing import size
from .spec import PARETO_OBJECTIVES, Problem, Requirement

__all__ = ["OBJECTIVES", "ParetoPoint", "ParetoFront", "pareto_front", "front_solver", "nondominated", "front_order",
           "hypervolume", "objective_value"]

#: Objective → (metric key, "max" or "min", dimension of the metric).
OBJECTIVES: dict[str, tuple[str, str, str]] = {
    "large_force_bandwidth": ("omega_o", "max", "frequency"),
    "impedance": ("impedance_peak", "min", "stiffness"),
    "hydraulic_power": ("hydraulic_power", "min", "power"),
    "force_bandwidth": ("closed_loop_bandwidth", "max", "frequency"),
    "duty_mean_power": ("duty_mean_power", "min", "power"),  # issue 15: needs requirements.duty_cycle
}

_LEX_TOL = 1e-9  # how far the first objective may give at a lexicographic end


@dataclass(frozen=True)
class ParetoPoint:
    """One point of a front: a design, its analysis and its objective values (SI)."""

    analysis: Analysis
    values: tuple[float, ...]

    @property
    def design(self) -> Mapping[str, float]:
        return self.analysis.design.to_dict()


@dataclass(frozen=True)
class ParetoFront:
    """A Pareto front.

    Attributes
    ----------
    problem : str
    objectives : tuple of str
        Names from :data:`OBJECTIVES`.
    senses : tuple of str
        ``"max"`` or ``"min"`` per objective.
    points : tuple of ParetoPoint
        Non-dominated, ordered along the first objective (best last).
    reference : tuple of float
        The hypervolume's reference point, in ``y = ±ln(metric in SI)``.
    hypervolume : float
        Of ``points`` in ``y`` space from ``reference``.
    solves : int
        NLP solves used.
    held : tuple of str
        Requirements held above their bounds (see ``hold`` of :func:`pareto_front`).
    recommended : int or None
        Index in ``points`` of the design offered as ``include`` (the
        recommendation), when it is on the front.
    """

    problem: str
    objectives: tuple[str, ...]
    senses: tuple[str, ...]
    points: tuple[ParetoPoint, ...]
    reference: tuple[float, ...]
    hypervolume: float
    solves: int
    held: tuple[str, ...] = ()
    recommended: int | None = None

    def y(self) -> np.ndarray:
        """Points in log space, larger is better on every axis."""
        return np.array([_to_y(p.values, self.senses) for p in self.points])

    def slope(self) -> float | None:
        """d ln(objective 2)/d ln(objective 1) along a two-objective front (least squares)."""
        if len(self.objectives) != 2 or len(self.points) < 3:
            return None
        v = np.log(np.array([p.values for p in self.points]))
        return float(np.polyfit(v[:, 0], v[:, 1], 1)[0])


def objective_value(analysis: Analysis, objective: str) -> float:
    """The value (SI) of one objective at an analysed design."""
    return float(analysis.metrics[OBJECTIVES[objective][0]])


def _to_y(values, senses) -> np.ndarray:
    return np.array([math.log(v) if s == "max" else -math.log(v) for v, s in zip(values, senses)])


def nondominated(y: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """Indices of the rows of ``y`` (larger is better) that no other row dominates."""
    keep = []
    for i in range(len(y)):
        dominated = np.any(np.all(y >= y[i] - tol, axis=1) & np.any(y > y[i] + tol, axis=1))
        if not dominated:
            keep.append(i)
    return np.array(keep, dtype=int)


def front_order(y: np.ndarray, offered: int | None = None, same: float = 1e-7) -> tuple[list[int], int | None]:
    """The front's rows of ``y`` (larger is better, ln values) from left to right: the non-dominated ones
    in order of the first objective; and the place of row ``offered`` (the recommendation) among them.

    A row within ``same`` of the offered one in every objective is the same design found twice (an end of
    the front that is the recommendation, to the solver's tolerance): the offered row stands for it, so the
    front lists each design once.
    """
    keep = nondominated(y)
    if offered is not None and offered in keep:
        keep = [i for i in keep if i == offered or not np.all(np.abs(y[i] - y[offered]) <= same)]
    order = sorted(keep, key=lambda i: y[i, 0])
    return order, (order.index(offered) if offered is not None and offered in order else None)


def hypervolume(y: np.ndarray, reference: Sequence[float]) -> float:
    """Exact hypervolume (larger is better) of 2 or 3 objectives above ``reference``."""
    ref = np.asarray(reference, dtype=float)
    y = np.asarray(y, dtype=float)
    y = y[np.all(y > ref, axis=1)]
    if len(y) == 0:
        return 0.0
    if y.shape[1] == 2:
        order = np.argsort(-y[:, 0])
        area, top = 0.0, ref[1]
        for i in order:
            if y[i, 1] > top:
                area += (y[i, 0] - ref[0]) * (y[i, 1] - top)
                top = y[i, 1]
        return float(area)
    if y.shape[1] == 3:
        levels = np.sort(np.unique(y[:, 2]))[::-1]
        volume = 0.0
        for k, z in enumerate(levels):
            below = levels[k + 1] if k + 1 < len(levels) else ref[2]
            volume += hypervolume(y[y[:, 2] >= z][:, :2], ref[:2]) * (z - below)
        return float(volume)
    raise ValueError("hypervolume: two or three objectives")


class _FrontSolver:
    """The NLP with one virtual row per objective, and ε-constraint solves on it."""

    def __init__(self, problem: Problem, objectives: Sequence[str], hold: Mapping[str, float] | None = None,
                 sizing=None, extra: Sequence[Requirement] = ()):
        self.problem = problem
        self.hold = dict(hold or {})
        self.objectives = tuple(objectives)
        self.senses = tuple(OBJECTIVES[o][1] for o in objectives)
        if sizing is not None and not sizing.feasible:
            raise _Infeasible()
        centre = dict(sizing.start) if sizing is not None else _centre(problem)
        start = evaluate(problem, Design.from_mapping(centre))
        refs = [float(start.metrics[OBJECTIVES[obj][0]]) for obj in self.objectives]
        if sizing is None and not all(math.isfinite(r) and r > 0.0 for r in refs):
            sizing = size(problem)  # no usable centre: the GP's start
            if not sizing.feasible:
                raise _Infeasible()
            centre = dict(sizing.start)
            start = evaluate(problem, Design.from_mapping(centre))
            refs = [float(start.metrics[OBJECTIVES[obj][0]]) for obj in self.objectives]
        # One row per objective; its reference only sets the zero of the row's log-margin.
        virtual = list(front_rows(problem, self.objectives, refs))
        self.virtual = virtual
        # ``extra``: further virtual rows after the objectives' (a solve's, so that its built solver serves).
        self.nlp = CoDesignNLP(problem, tuple(virtual) + tuple(extra))
        self.rows = [self.nlp.index(v.name) for v in virtual]
        self.starts = _starts(self.nlp, sizing if sizing is not None else _Start(centre))
        if sizing is None:
            # No GP (nor cvxpy's import, about a second) unless the NLP's own feasibility phase fails.
            x = _nlp_start(problem, self.nlp, self.starts)
            if x is not None:
                self.starts = [x] + self.starts[1:]
            else:
                sizing = size(problem)
                if not sizing.feasible:
                    raise _Infeasible()
                self.starts = _starts(self.nlp, sizing)

    def margin(self, k: int, analysis: Analysis) -> float:
        """Objective k as the log-margin of its virtual row (larger is better)."""
        v = self.virtual[k]
        value = float(analysis.metrics[v.metric])
        return math.log(value / v.required) if v.sense == "min" else math.log(v.required / value)

    def maximise(self, k: int, holds: Mapping[int, float], x0s, warm: bool = False, guess=None
                 ) -> tuple[np.ndarray, Analysis] | None:
        """max objective k with objective j ≥ holds[j] (log-margins); every requirement hard.

        ``warm``: start IPOPT from the multipliers of the last solve here too (a
        front's next point beside the last); a failed warm solve is re-run cold.
        ``guess`` (x, (lam_g, lam_x)): the warm solve's primal and dual start instead
        (predicted from the front's last two points), the cold one still from ``x0s``.
        """
        nlp = self.nlp
        for round_ in range(4):
            a, b = nlp.base_ab()
            for name, level in self.hold.items():
                b[nlp.index(name)] = max(level, b[nlp.index(name)])
            a[self.rows[k]], b[self.rows[k]] = 1.0, 0.0
            for j, level in holds.items():
                b[self.rows[j]] = level
            dual = getattr(self, "_dual", None) if warm and len(x0s) == 1 else None
            predicted = guess if dual is not None and round_ == 0 else None
            best = self._best_start(x0s, a, b, dual, predicted)
            if best is None:
                return None
            x, params, self._dual = best
            if not nlp.refine(x, params):
                break
            x0s = [x]
        analysis = evaluate(self.problem, Design.from_mapping(nlp.design(x)))
        if not analysis.feasible:
            return None
        return x, analysis

    def _best_start(self, x0s, a, b, dual, guess=None):
        """The best full solve over the starts ``x0s``: (x, params, (lam_g, lam_x)), or None.

        ``dual`` warm-starts each full solve (:meth:`codesign.nlp.CoDesignNLP.run`'s
        ``warm``); ``guess`` (x, dual) replaces it and the warm solve's primal start.

        The first start is solved in full; each further start is screened
        (:meth:`codesign.nlp.CoDesignNLP.run` with ``screen``) and solved in full
        from the same point only if the screen may beat the best so far: it
        converged, or is still on its way, at a level above the best's by more
        than :data:`codesign.multistart.SCREEN_MARGIN` (:func:`codesign.multistart.best_start`).
        The screen is local: a start it drops could still have ended higher (see
        :mod:`codesign.multistart`).  Should the first start fail, every start is
        solved in full, as without the screen.
        """
        nlp = self.nlp
        bounds = (INACTIVE, 40.0)

        def full(x0):
            warm, warm_x = (guess[1], guess[0]) if guess is not None else (dual, None)
            ok, _, x, lam_g, _, params = nlp.run(x0, a, b, t_bounds=bounds, warm=warm, warm_x=warm_x)
            return (x, params, (lam_g, nlp.last_lam_x.copy())) if ok else None

        return best_start(x0s, full, lambda x0: nlp.run(x0, a, b, t_bounds=bounds, screen=True),
                          lambda got: got[0][nlp.n_free], nlp.n_free)


@dataclass(frozen=True)
class _Start:
    """What :func:`codesign.optimize._starts` reads of a sizing: the design the hypercube is drawn around."""

    start: Mapping[str, float]


def _centre(problem: Problem) -> dict[str, float]:
    """The GP-free start: every free parameter at its bounds' geometric mean, the paper's PI loop."""
    from .sizing import _PAPER_I, _PAPER_KAPPA

    out = {p.name: (p.value if p.fixed else math.sqrt(p.lower * p.upper)) for p in problem.parameters}
    for name, default in (("kappa", _PAPER_KAPPA), ("I", _PAPER_I)):
        p = problem.parameter(name)
        if not p.fixed:
            out[name] = min(max(default, p.lower), p.upper)
    return out


def _nlp_start(problem: Problem, nlp: CoDesignNLP, starts):
    """A start meeting every requirement from the NLP's feasibility phase, or None (then the GP decides).

    The centre is tried first, the hypercube only if it fails; the design
    found, at the largest smallest log-margin, starts the front's ends.
    """
    from .optimize import _feasibility

    for group in (starts[:1], starts[1:]):
        got = _feasibility(nlp, group)
        if got is not None and got[0] >= 0.0:
            x = got[1]
            if evaluate(problem, Design.from_mapping(nlp.design(x))).feasible:
                return nlp.x0(nlp.design(x))
    return None


def front_solver(problem: Problem, objectives: Sequence[str], sizing=None,
                 extra: Sequence[Requirement] = ()) -> "_FrontSolver | None":
    """The NLP for fronts of ``objectives``, to share between calls; None if the task is infeasible.

    ``sizing``: the problem's GP sizing when the caller has it (a solve's).  ``extra``: virtual
    rows after the objectives', inactive (a solve's window rows: its built solver then serves).
    """
    try:
        return _FrontSolver(problem, tuple(objectives), sizing=sizing, extra=extra)
    except _Infeasible:
        return None


class _Infeasible(Exception):
    pass


def _end(fs: _FrontSolver, first: int, others: Sequence[int], x0s):
    """Best of objective ``first``, then lexicographically the others at that value."""
    got = fs.maximise(first, {}, x0s)
    if got is None:
        return None
    x, analysis = got
    holds = {first: _level(fs, first, x, analysis)}
    for j in others:
        nxt = fs.maximise(j, holds, [x])
        if nxt is None:
            break
        x, analysis = nxt
        holds[j] = _level(fs, j, x, analysis)
    return x, analysis


def _level(fs: _FrontSolver, k: int, x: np.ndarray, analysis: Analysis) -> float:
    """The log-margin of objective ``k`` a lexicographic end holds: the NLP's own level at ``x``
    (it maximised objective k), or the analysis' where that is lower, less :data:`_LEX_TOL`.

    Where the NLP's row is a conservative form of the metric (a duty cycle's energy on its
    quadrature) the analysis finds a little more margin than the NLP can reach: held at
    the analysis' value, the next stage is infeasible and IPOPT says so only after a long
    restoration (226 iterations, 3.7 s, on the hopping leg).
    """
    return min(float(x[fs.nlp.n_free]), fs.margin(k, analysis)) - _LEX_TOL


def pareto_front(problem: Problem, objectives: Sequence[str] | None = None, points: int | None = None,
                 progress=None, hold: Mapping[str, float] | None = None, start: Mapping[str, float] | None = None,
                 solver: "_FrontSolver | None" = None, include: Analysis | None = None,
                 parallel_ends: bool = False) -> ParetoFront:
    """The Pareto front of ``problem`` over two or three objectives.

    Parameters
    ----------
    problem : Problem
    objectives : sequence of str, optional
        Names from :data:`OBJECTIVES`; the task file's ``pareto.objectives`` by default.
    points : int, optional
        ε values (two objectives) or ε pairs (three); ``pareto.points`` by default.
    progress : callable, optional
        Called with ``(done, total)`` after each point.
    hold : mapping, optional
        Requirement name → a log-margin it must keep (beyond merely being met):
        the front *through* a design, at that design's margins of the weighted
        requirements that are not objectives.
    start : mapping, optional
        A design to start the front's ends from before the multi-start (one
        known to be on or near the front).
    solver : optional
        A front solver of an earlier call with the same problem and
        objectives, reused so the NLP is built once (:func:`front_solver`).
    include : Analysis, optional
        A design that meets every requirement (the recommendation) to offer
        to the front as a point; it is kept if nothing found dominates it, and
        :attr:`ParetoFront.recommended` then gives its index.
    parallel_ends : bool, optional
        Solve the ends after the first in a forked child beside it, and (two
        objectives) the upper half of the ε grid there too (Linux; the same
        numbers, see :mod:`codesign.pareto_ends` and :mod:`codesign.pareto_chain`):
        for a command's own process, not for a library caller's (a sweep's
        worker, a thread).

    Returns
    -------
    ParetoFront
        Empty (no points) when no design meets every requirement.

    Raises
    ------
    ValueError
        An unknown objective, or not two or three.
    SolveError
        IPOPT failed at a front's end from every start.
    """
    objectives = tuple(objectives or problem.pareto_objectives)
    points = int(points or problem.pareto_points)
    unknown = [o for o in objectives if o not in PARETO_OBJECTIVES]
    if unknown or not 2 <= len(objectives) <= 3 or len(set(objectives)) != len(objectives):
        raise ValueError(f"objectives: expected two or three of {', '.join(PARETO_OBJECTIVES)}, got {list(objectives)}")
    senses = tuple(OBJECTIVES[o][1] for o in objectives)
    if solver is not None and solver.objectives == objectives:
        fs = solver
    else:
        fs = front_solver(problem, objectives)
        if fs is None:
            return ParetoFront(problem.name, objectives, senses, (), (), 0.0, 0)
    fs.hold = dict(hold or {})
    solves_before = fs.nlp.solves
    n = len(objectives)
    ends = []
    # A known design near the front is tried first; the multi-start only if it fails.
    first = [fs.nlp.x0(start)] if start is not None else []

    def solve_end(k):
        others = [j for j in range(n) if j != k]
        end = _end(fs, k, others, first) if first else None
        return end if end is not None else _end(fs, k, others, fs.starts)

    later = None
    if parallel_ends and not first and n > 1 and forkable():
        # The screening and warm-start variants (used here too) built before the fork, not again in
        # the child: its core also imports the figure's matplotlib, this one waits for its end.
        fs.nlp.screen_solver(), fs.nlp.warm_solver()
        later = LaterEnds(fs, n, solve_end, chain=True)
    walker = None  # the child that solved end 1, waiting to walk the chain's upper half
    try:
        for k in range(n):
            if k == 1 and later is not None:
                xs, child, later = later.result(fs), later, None
                if xs is not None:  # the sequential answers (codesign.pareto_ends), solved beside end 0
                    walker = child
                    for j, x in enumerate(xs, start=1):
                        if x is None:
                            raise SolveError(f"the front's end for '{objectives[j]}' did not converge from any start")
                        ends.append((x, evaluate(problem, Design.from_mapping(fs.nlp.design(x)))))
                    break
            end = solve_end(k)
            if end is None:
                if k == 0:
                    return ParetoFront(problem.name, objectives, senses, (), (), 0.0, fs.nlp.solves - solves_before)
                raise SolveError(f"the front's end for '{objectives[k]}' did not converge from any start")
            ends.append(end)
        found: list[Analysis] = [a for _, a in ends]
        margins = np.array([[fs.margin(j, a) for j in range(n)] for a in found])
        if n == 2:
            lo, hi = margins[0, 1], margins[1, 1]
            grid = np.linspace(lo, hi, points)[1:-1] if hi > lo + 1e-9 else np.array([])
            # From both ends toward the middle, the upper half in the ends' child where it waits.
            found += walk_halves(fs, grid, ends, walker, progress)
    finally:
        for child in (later, walker):
            if child is not None:
                child.cancel()
    if n == 3:
        lo, hi = margins[:, 1:].min(axis=0), margins[:, 1:].max(axis=0)
        side = max(2, int(round(math.sqrt(points))))
        g1, g2 = np.linspace(lo[0], hi[0], side), np.linspace(lo[1], hi[1], side)
        x = ends[0][0]
        done, total = 0, side * side
        for i, e1 in enumerate(g1):
            row = g2 if i % 2 == 0 else g2[::-1]  # a snake, so each point starts beside the last
            for e2 in row:
                got = fs.maximise(0, {1: e1, 2: e2}, [x], warm=True)
                if got is not None:
                    x, analysis = got
                    found.append(analysis)
                done += 1
                if progress:
                    progress(done, total)
    offered = None
    if include is not None and include.feasible:
        offered = len(found)
        found.append(include)
    values = [tuple(objective_value(a, o) for o in objectives) for a in found]
    y = np.array([_to_y(v, senses) for v in values])
    order, recommended = front_order(y, offered)
    pts = tuple(ParetoPoint(found[i], values[i]) for i in order)
    yk = y[order]
    span = yk.max(axis=0) - yk.min(axis=0)
    reference = tuple(float(v) for v in yk.min(axis=0) - 0.1 * np.where(span > 0, span, 1.0))
    return ParetoFront(problem.name, objectives, senses, pts, reference, hypervolume(yk, reference),
                       fs.nlp.solves - solves_before, tuple(fs.hold), recommended)
