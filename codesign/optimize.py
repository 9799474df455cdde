"""The co-design driver: leximin stages, feasibility phase and relaxations on one NLP.

The NLP itself (variables, rows, IPOPT) is built by :mod:`codesign.nlp`; its
parameters ``a, b, c, ρ`` and the slack bounds turn the same solver into a
leximin stage (push the weighted requirements, hold the rest), the
feasibility phase, a single requirement's relaxation and the joint relaxation
of an infeasible task.  After each leximin the design is checked on a dense
frequency grid and the grids refined where the check fails.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Mapping

import numpy as np

from . import plant
from .leximin import LEVEL_CAP, leximin
from .metrics import Analysis, Design, evaluate
from .diagnosis import Infeasibility, Relaxation, relaxed_bound
from .nlp import BACKOFF, INACTIVE, CoDesignNLP, SolveError
from .stages import _HOLD_RETRY, _HOLD_TOL, _feasibility, _StageFailed, _Stager  # noqa: F401 - used here and re-exported
from .sizing import Sizing, size
from .spec import Problem, Requirement
from .window import SpringWindow, spring_window

__all__ = [
    "Deferred",
    "Relaxation",
    "Infeasibility",
    "Sensitivity",
    "Solution",
    "SolveError",
    "SpringWindow",
    "spring_window",
    "CoDesignNLP",
    "solve",
    "relaxed_bound",
    "BACKOFF",
    "INACTIVE",
]

_N_STARTS = 8  # Latin hypercube starts besides the GP's
_SEED = 20000  # fixed: the same task gives the same answer


@dataclass(frozen=True)
class Solution:
    """The answer of :func:`solve`.

    Attributes
    ----------
    problem : Problem
    status : {"optimal", "infeasible"}
    analysis : Analysis or None
        The recommended design, re-analysed by :mod:`codesign.metrics`; for an
        infeasible task, the closest design (the largest smallest log-margin
        over all requirements), which fails some requirement.
    levels : Mapping[str, float]
        ``ln(margin)/weight`` of each weighted requirement at the
        recommendation (from the analysis, not the solver).
    sensitivities : Mapping[str, Sensitivity]
        For each requirement active in some leximin stage: the gain of that
        stage's level per 1 % relaxation of the requirement.
    sizing : Sizing
        The GP's windows and start.
    gains : Mapping[str, float]
        Physical PI gains ``K`` (A/N) and ``K_i`` (rad/s) when the task gives
        the valve's rated current.
    infeasibility : Infeasibility or None
    solves : int
        NLP solves used.
    parts : codesign.catalog.PartsChoice or None
        The catalog search that chose this design, when the task has catalogs.
    """

    problem: Problem
    status: str
    analysis: Analysis | None
    levels: Mapping[str, float]
    sensitivities: Mapping[str, "Sensitivity"]
    sizing: Sizing
    gains: Mapping[str, float] = field(default_factory=dict)
    infeasibility: Infeasibility | None = None
    solves: int = 0
    parts: object | None = None
    robust: object | None = None  # codesign.robust.RobustReport, with tolerances

    @property
    def leximin(self) -> tuple[float, ...]:
        """The weighted log-margins, smallest first."""
        return tuple(sorted(self.levels.values()))

    def to_json(self) -> dict:
        """``design.json``: DESIGN.md's shape plus status, windows, sensitivities."""
        out = {"problem": self.problem.name, "status": self.status}
        if self.analysis is not None:
            out.update({k: v for k, v in self.analysis.to_json().items() if k != "problem"})
        out["leximin"] = {"levels": dict(self.levels), "sorted": list(self.leximin),
                          "weights": dict(self.problem.weights)}
        out["sensitivities"] = {
            name: {"stage": v.stage, "level_gain_per_percent": v.level_gain,
                   "margin_gain_percent": v.margin_gain_percent, "holds": list(v.holds)}
            for name, v in self.sensitivities.items()
        }
        out["window"] = {k: {"min": lo, "max": hi} for k, (lo, hi) in self.sizing.windows.items()}
        if self.status == "optimal" and "spring_rate" in out["window"]:
            # The one spring window (every requirement), as the report and the CLI show it.
            out["window"]["spring_rate"] = spring_window(self.problem, self.analysis, self.sizing).to_json()
        from .review import provenance  # the version and the task's SHA-256 travel with every result

        out["provenance"] = provenance(self.problem)
        if self.gains:
            out["gains"] = dict(self.gains)
        if self.infeasibility is not None:
            # DESIGN.md's infeasible object at the top level, the whole diagnosis beside it.
            diagnosis = self.infeasibility.to_json()
            diagnosis["sentences"] = self.infeasibility.summary(self.analysis)  # with the closest design's line
            out["relaxations"] = diagnosis["relaxations"]
            out["closest_design"] = diagnosis["closest_design"]
            out["infeasibility"] = diagnosis
        if self.robust is not None:
            out["robust"] = self.robust.to_json()
        if self.parts is not None:
            out.update(self.parts.parts_json())
            out["catalog"] = self.parts.catalog_json()
        return out


@dataclass(frozen=True)
class Sensitivity:
    """What relaxing one requirement by 1 % of its bound buys.

    Attributes
    ----------
    stage : int
        The leximin level (1 = the smallest weighted log-margin) it moves first.
    level_gain : float
        Gain of that level, in ``ln(margin)/weight``, per 1 % relaxation
        (from the NLP's multipliers).
    holds : tuple of str
        The weighted requirements whose margins sit at that level.
    """

    stage: int
    level_gain: float
    holds: tuple[str, ...]

    @property
    def margin_gain_percent(self) -> float:
        """The same gain as a percentage of margin (for weight 1)."""
        return 100.0 * math.expm1(self.level_gain)


# ---------------------------------------------------------------------------
# Sensitivities: a 1 % move of a requirement's bound, in log-margin.
# ---------------------------------------------------------------------------

def _percent_delta(req: Requirement) -> float:
    """The log-margin gained by relaxing ``req``'s bound by 1 % of its value."""
    if req.dimension == "decibel":
        return 0.01 * abs(req.required) * math.log(10.0) / 20.0
    return -math.log(0.99) if req.sense == "min" else math.log(1.01)


# ---------------------------------------------------------------------------
# Solving.
# ---------------------------------------------------------------------------


def _lhs(n: int, dim: int, seed: int) -> np.ndarray:
    """``scipy.stats.qmc.LatinHypercube(d=dim, seed=seed).random(n)``, bit for bit, without scipy.stats.

    scipy.stats costs 0.5–0.8 s to import; its base LHS (scrambled, strength 1) is
    a uniform draw and one shuffle per dimension from ``default_rng(seed)``.
    """
    if dim == 0:
        return np.zeros((0, 0))
    rng = np.random.default_rng(seed)
    jitter = rng.uniform(size=(n, dim))
    perms = np.tile(np.arange(1, n + 1), (dim, 1))
    for i in range(dim):
        rng.shuffle(perms[i, :])
    return (perms.T - jitter) / n


def _starts(nlp: CoDesignNLP, sizing: Sizing, seed: int = _SEED, n: int = _N_STARTS) -> list[np.ndarray]:
    starts = [nlp.x0(sizing.start)]
    for row in _lhs(n, nlp.n_free, seed):
        values = dict(sizing.start)
        for p, ui in zip(nlp.free, row):
            values[p.name] = math.exp(math.log(p.lower) + ui * (math.log(p.upper) - math.log(p.lower)))
        starts.append(nlp.x0(values))
    return starts


def _gains(problem: Problem, analysis: Analysis) -> dict[str, float]:
    if problem.valve_rated_current is None:
        return {}
    d = analysis.design
    K_v = d.valve_rated_flow / problem.valve_rated_current
    K, K_i = plant.physical_gains(d.kappa, d.I, analysis.metrics["omega_o"], d.spring_rate, d.piston_area, K_v)
    return {"K": K, "K_i": K_i, "K_v": K_v}


def _levels(problem: Problem, analysis: Analysis, weights) -> dict[str, float]:
    return {n: math.log(analysis.requirements[n].margin) / w for n, w in weights.items()}


def _optimise(problem: Problem, nlp: CoDesignNLP, weights, starts, rounds: int, stager: "_Stager | None" = None,
              feasibility_first: bool = False):
    """The leximin, refined until the design passes the independent dense check.

    Each round's design is analysed by :mod:`codesign.metrics`; a grid row the
    dense check finds violated gets the missing point, and a requirement the
    analysis still finds short after a refinement gets its shortfall (twice
    over) as extra back-off, so the next round clears it.  A first stage that
    fails from every start is the feasibility phase's question: a negative
    level is the certificate of infeasibility, a non-negative one gives a point
    meeting every requirement from which the leximin restarts.

    ``stager`` replaces the plain multi-started one (:mod:`codesign.optimize_warm`'s,
    started from a neighbouring solution).  ``feasibility_first``: the first round asks the
    feasibility phase at once, as if its first stage had failed from every start (see :func:`solve`).

    Returns ``("optimal", analysis, result, stage sensitivities)``,
    ``("infeasible", (level, x, lam_g, params, lam_x, ends))`` (:func:`_feasibility`'s) or None when IPOPT gave no answer.
    """
    stager = stager if stager is not None else _Stager(nlp, weights, starts)
    verified, restored = None, False
    for rnd in range(rounds + 1):
        try:
            if feasibility_first and rnd == 0:  # the branch below, as a first stage failing from every start
                raise _StageFailed("the feasibility phase asked first")
            result = leximin(stager, weights)
        except _StageFailed:
            if verified is not None:
                break
            if restored:
                return None
            # Every start after the first is stopped when lost in restoration, as in the first stage.
            found = _feasibility(nlp, list(starts) + stager.starts[:1], hypercube=[k > 0 for k in range(len(starts))])
            if found is None:
                return None
            if found[0] < 0.0:
                return ("infeasible", found)
            stager.starts, restored = [found[1]] + list(starts), True
            continue
        x, lam_g, params = result.solution
        analysis = evaluate(problem, Design.from_mapping(nlp.design(x)))
        refined = nlp.refine(x, params)
        if analysis.feasible:
            verified = (analysis, result, list(stager.stage_sensitivities))
            if not refined:
                break
        elif rnd >= 1:
            for name, m in analysis.requirements.items():
                if not m.met:
                    short = -math.log(m.margin) if m.margin and m.margin > 0 else 1e-3
                    stager.extra[nlp.index(name)] += 2.0 * short + 1e-9
        stager.starts = [x]
    return ("optimal",) + verified if verified is not None else None


@dataclass(frozen=True)
class Deferred:
    """An infeasible task's verdict, its diagnosis not yet computed (:func:`solve` with ``defer``).

    Attributes
    ----------
    solution : Solution
        ``status == "infeasible"``: the closest design's analysis and the certificate (the
        feasibility phase's level and the binding requirements), no relaxations.
    finish : callable
        ``finish()`` computes the diagnosis and returns the Solution :func:`solve` returns
        without ``defer``, to the bit: it runs on the NLP exactly as the solve left it.
    """

    solution: Solution
    finish: object


def solve(problem: Problem, *, seed: int = _SEED, refine_rounds: int = 8, sizing: Sizing | None = None,
          diagnose: bool = True, first=None, defer: bool = False, feasibility_first: bool = False) -> Solution:
    """Recommend a design: the leximin of weighted log-margins with every requirement met.

    The answer is always optimal (the design passing the independent dense
    check of :mod:`codesign.metrics`) or infeasible with a certificate: the
    GP's, or a feasibility phase whose largest smallest log-margin is negative.
    When a round fails, the grids are refined; then the leximin restarts from
    other starts; then from the feasibility phase's point.

    Parameters
    ----------
    problem : Problem
    seed : int
        Seed of the Latin hypercube of starting points (fixed by default, so
        the same task gives the same answer; the answer should not depend on it).
    refine_rounds : int
        How many times the frequency grids may be refined after the dense check.
    sizing : Sizing, optional
        The GP sizing of this very problem, when the caller has it already.
    diagnose : bool
        Compute the relaxations of an infeasible task (each re-solved); without,
        the verdict carries its certificate and the closest design only.
    first : tuple, optional
        The first leximin stage from the GP's start of ``sizing``, already run
        (``(x, lam_g, params)``, a catalog screen's,
        :func:`codesign.catalog_screen.first_stage`): the multi-start is then
        guarded by its hypercube's first point instead of run from all eight
        (:func:`codesign.optimize_warm.solve_seeded`), cold should the guard refuse.
    defer : bool
        An infeasible verdict of the NLP (a dynamic conflict, ``diagnose`` on) is returned as a
        :class:`Deferred` at once, its diagnosis left to ``finish()`` (a sweep computes it beside
        its next points, :mod:`codesign.sweep_local`).
    feasibility_first : bool
        The task is expected to be infeasible (a sweep point where a neighbour's design, re-solved
        here, met no design: :func:`codesign.optimize_warm.solve_near`): the feasibility phase is
        asked before the first leximin stage, not after it has failed from every start.  Its starts
        and its NLP are the same, so an infeasible verdict, its closest design and its diagnosis are
        those of the default route, to the bit, without the first stage's nine runs.  Where the
        phase meets every requirement, the leximin restarts from its point, then from the default
        route's starts, as it does when a first stage fails from every start: an optimum verified
        by the dense check, as always.

    Returns
    -------
    Solution
        ``status == "infeasible"`` with a diagnosis when no design meets every
        requirement.

    Raises
    ------
    SolveError
        IPOPT gave no answer from any start, nor did the feasibility phase
        (not seen on any task tested; never an infeasibility).
    """
    from .diagnosis import diagnose as _diagnose

    if sizing is None and first is None:
        # The GP asked first and read after the NLP's build, which does not depend on it: with the
        # command's sizing child (codesign.sizing_child) the two run side by side, else in turn here.
        from .sizing_child import later

        read_sizing = later(problem)
        nlp = CoDesignNLP(problem)
        sizing = read_sizing()
    else:
        sizing = sizing if sizing is not None else size(problem)
        if first is not None and sizing.feasible:
            from .optimize_warm import solve_seeded

            seeded = solve_seeded(problem, sizing, first, seed=seed, refine_rounds=refine_rounds)
            if seeded is not None:
                return seeded
        nlp = CoDesignNLP(problem)
    starts = _starts(nlp, sizing, seed)
    weights = dict(problem.weights)

    def infeasible(static, found=None, relax=diagnose):
        diagnosis, closest = _diagnose(problem, nlp, starts, static=static, found=found, relax=relax)
        analysis = evaluate(problem, Design.from_mapping(closest)) if closest is not None else None
        return Solution(problem, "infeasible", analysis, {}, {}, sizing, infeasibility=diagnosis,
                        solves=nlp.solves)

    if not sizing.feasible:
        return infeasible(static=True)
    out = _optimise(problem, nlp, weights, starts, refine_rounds, feasibility_first=feasibility_first)
    if out is None:  # restarts: a fresh Latin hypercube, twice as many points
        out = _optimise(problem, nlp, weights, _starts(nlp, sizing, seed + 1, 2 * _N_STARTS)[1:], refine_rounds)
    if out is None:
        raise SolveError("IPOPT gave no answer from any start, nor did the feasibility phase")
    if out[0] == "infeasible":
        if defer and diagnose:
            # The verdict without the relaxations touches nothing the diagnosis reads (the closest
            # design and the binding rows are read off the feasibility phase's point, no NLP solved).
            return Deferred(infeasible(static=False, found=out[1], relax=False),
                            lambda: infeasible(static=False, found=out[1]))
        return infeasible(static=False, found=out[1])
    return _optimal(problem, nlp, weights, out, sizing)


def _optimal(problem: Problem, nlp: CoDesignNLP, weights, out, sizing: Sizing) -> Solution:
    """The optimal Solution from :func:`_optimise`'s ``("optimal", analysis, result, per_stage)``
    (the cold solve's and the warm start's, :func:`codesign.optimize_warm.solve_from`)."""
    _, analysis, result, per_stage = out
    return Solution(problem, "optimal", analysis, MappingProxyType(_levels(problem, analysis, weights)),
                    MappingProxyType(_sensitivities(problem, result, per_stage)), sizing,
                    gains=MappingProxyType(_gains(problem, analysis)), solves=nlp.solves)


def _sensitivities(problem: Problem, result, per_stage) -> dict[str, Sensitivity]:
    """Each requirement's first leximin stage with a multiplier, and the gain per 1 %."""
    out: dict[str, Sensitivity] = {}
    fixed_before: set[str] = set()
    for k, (stage, sens) in enumerate(zip(result.stages, per_stage)):
        held = tuple(n for n, lvl in result.levels.items() if n not in fixed_before and
                     math.isclose(lvl, min(stage.level, LEVEL_CAP), abs_tol=1e-9))
        fixed_before.update(held)
        for name, value in sens.items():
            gain = value * _percent_delta(problem.requirement(name))
            if name not in out and gain > 1e-6:
                out[name] = Sensitivity(k + 1, gain, held)
    return out
