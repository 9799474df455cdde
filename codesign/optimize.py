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
from .leximin import LEVEL_CAP, Stage, leximin
from .metrics import Analysis, Design, evaluate
from .diagnosis import Infeasibility, Relaxation, relaxed_bound
from .nlp import BACKOFF, INACTIVE, CoDesignNLP, SolveError
from .nlp_structure import shared_window_rows
from .sizing import Sizing, size
from .spec import Problem, Requirement

__all__ = [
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

#: How far below its own stage's level a requirement may be held later.
_HOLD_TOL = 1e-9
#: Looser holds tried when a warm stage fails at ``_HOLD_TOL`` (log-margin).
_HOLD_RETRY = (1e-7, 1e-5)

_N_STARTS = 8  # Latin hypercube starts besides the GP's
_SEED = 20000  # fixed: the same task gives the same answer


class _StageFailed(Exception):
    """A leximin stage found no design: either the task is infeasible or IPOPT failed."""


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


class _Stager:
    """Leximin stages on the NLP: the first multi-started, the rest warm.

    A warm stage that fails (IPOPT finding the holds of the earlier stages
    infeasible, which they are not: the previous stage's point meets them) is
    retried with the holds loosened a little and from the previous point; if
    it still fails, the previous stage's point is the answer for the rest.
    ``extra`` is a further per-row back-off, learned from the dense check.
    """

    def __init__(self, nlp: CoDesignNLP, weights: Mapping[str, float], starts: list[np.ndarray]):
        self.nlp, self.weights, self.starts = nlp, dict(weights), starts
        self.stage_sensitivities: list[dict[str, float]] = []
        self.extra = np.zeros(nlp.n_req)

    def ab(self, fixed, active, hold_tol=_HOLD_TOL):
        nlp = self.nlp
        a, b = nlp.base_ab()
        for j, req in enumerate(nlp.requirements):
            if not nlp.real(j):
                continue
            b[j] += self.extra[j]
            if req.name in active:
                a[j] = self.weights[req.name]
            elif req.name in fixed:
                # Held at the log-margin its stage reached (w t + BACKOFF, the
                # push rows' own form) to within the solver's accuracy: a hold
                # any looser lets a flat optimum drift and the next level gain.
                b[j] += self.weights[req.name] * fixed[req.name] - hold_tol
        return a, b

    def first_level(self, start: np.ndarray):
        """The first leximin stage (every weighted requirement pushed, nothing held) from ``start``
        alone, as the multi-start runs it from each of its starts.

        Returns ``(x, lam_g, params)`` of a solved run (IPOPT's status checked), or None; the
        level is ``x[nlp.n_free]``.
        """
        a, b = self.ab({}, tuple(self.weights))
        best, _ = self._best([(start, None)], a, b)
        return best

    def _best(self, candidates, a, b):
        best, statuses = None, []
        for x0, lam in candidates:
            ok, status, x, lam_g, fval, params = self.nlp.run(x0, a, b, lam=lam)
            statuses.append(status)
            if ok and (best is None or x[self.nlp.n_free] > best[0][self.nlp.n_free] + 1e-9):
                best = (x, lam_g, params)
        return best, statuses

    def __call__(self, fixed, active, warm):
        nlp = self.nlp
        a, b = self.ab(fixed, active)
        if warm is None:
            # The GP's start first: if even it fails, the feasibility phase decides
            # (infeasible, or a point to restart from) before the other starts are spent.
            best, statuses = self._best([(self.starts[0], None)], a, b)
            if best is not None:
                rest, more = self._best([(x0, None) for x0 in self.starts[1:]], a, b)
                statuses += more
                if rest is not None and rest[0][nlp.n_free] > best[0][nlp.n_free] + 1e-9:
                    best = rest
            if best is None:
                raise _StageFailed(", ".join(sorted(set(statuses))))
            if best[0][nlp.n_free] < 0.0:
                raise _StageFailed("a weighted requirement cannot be met")
            self.stage_sensitivities = []
        else:
            best, _ = self._best([(warm[0], warm[1])], a, b)
            for tol in _HOLD_RETRY:
                if best is not None:
                    break
                a, b = self.ab(fixed, active, hold_tol=tol)
                best, _ = self._best([(warm[0], None)] + [(x0, None) for x0 in self.starts[:2]], a, b)
            if best is None:
                # The previous point meets every hold and puts each active row at
                # or above the previous level: keep it, fixing the rest there.
                x = warm[0]
                self.stage_sensitivities.append({})
                return Stage(float(x[nlp.n_free]), {r: 1.0 for r in active}, warm)
        x, lam_g, params = best
        share, sens = nlp.requirement_multipliers(x, lam_g, params)
        self.stage_sensitivities.append(sens)
        return Stage(float(x[nlp.n_free]), {r: share[r] for r in active}, (x, lam_g, params))


def _feasibility(nlp: CoDesignNLP, starts):
    """max t with every requirement at ``ln m ≥ t``: t* ≥ 0 iff feasible (the feasibility phase).

    Returns the best ``(level, x, lam_g, params, lam_x)``, or None when no start converged.
    """
    a, b = nlp.base_ab()
    for j in range(nlp.n_req):
        if nlp.real(j):
            a[j], b[j] = 1.0, 0.0
    best = None
    for x0 in starts:
        ok, status, x, lam_g, fval, params = nlp.run(x0, a, b)
        if ok and (best is None or x[nlp.n_free] > best[0]):
            best = (float(x[nlp.n_free]), x, lam_g, params, nlp.last_lam_x.copy())
    return best


def _gains(problem: Problem, analysis: Analysis) -> dict[str, float]:
    if problem.valve_rated_current is None:
        return {}
    d = analysis.design
    K_v = d.valve_rated_flow / problem.valve_rated_current
    K, K_i = plant.physical_gains(d.kappa, d.I, analysis.metrics["omega_o"], d.spring_rate, d.piston_area, K_v)
    return {"K": K, "K_i": K_i, "K_v": K_v}


def _levels(problem: Problem, analysis: Analysis, weights) -> dict[str, float]:
    return {n: math.log(analysis.requirements[n].margin) / w for n, w in weights.items()}


def _optimise(problem: Problem, nlp: CoDesignNLP, weights, starts, rounds: int, stager: "_Stager | None" = None):
    """The leximin, refined until the design passes the independent dense check.

    Each round's design is analysed by :mod:`codesign.metrics`; a grid row the
    dense check finds violated gets the missing point, and a requirement the
    analysis still finds short after a refinement gets its shortfall (twice
    over) as extra back-off, so the next round clears it.  A first stage that
    fails from every start is the feasibility phase's question: a negative
    level is the certificate of infeasibility, a non-negative one gives a point
    meeting every requirement from which the leximin restarts.

    ``stager`` replaces the plain multi-started one (:mod:`codesign.optimize_warm`'s,
    started from a neighbouring solution).

    Returns ``("optimal", analysis, result, stage sensitivities)``,
    ``("infeasible", (level, x, lam_g, params))`` or None when IPOPT gave no answer.
    """
    stager = stager if stager is not None else _Stager(nlp, weights, starts)
    verified, restored = None, False
    for rnd in range(rounds + 1):
        try:
            result = leximin(stager, weights)
        except _StageFailed:
            if verified is not None:
                break
            if restored:
                return None
            found = _feasibility(nlp, list(starts) + stager.starts[:1])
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


def solve(problem: Problem, *, seed: int = _SEED, refine_rounds: int = 8, sizing: Sizing | None = None,
          diagnose: bool = True, first=None) -> Solution:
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

    sizing = sizing if sizing is not None else size(problem)
    if first is not None and sizing.feasible:
        from .optimize_warm import solve_seeded

        seeded = solve_seeded(problem, sizing, first, seed=seed, refine_rounds=refine_rounds)
        if seeded is not None:
            return seeded
    nlp = CoDesignNLP(problem)
    starts = _starts(nlp, sizing, seed)
    weights = dict(problem.weights)

    def infeasible(static, found=None):
        diagnosis, closest = _diagnose(problem, nlp, starts, static=static, found=found, relax=diagnose)
        analysis = evaluate(problem, Design.from_mapping(closest)) if closest is not None else None
        return Solution(problem, "infeasible", analysis, {}, {}, sizing, infeasibility=diagnosis,
                        solves=nlp.solves)

    if not sizing.feasible:
        return infeasible(static=True)
    out = _optimise(problem, nlp, weights, starts, refine_rounds)
    if out is None:  # restarts: a fresh Latin hypercube, twice as many points
        out = _optimise(problem, nlp, weights, _starts(nlp, sizing, seed + 1, 2 * _N_STARTS)[1:], refine_rounds)
    if out is None:
        raise SolveError("IPOPT gave no answer from any start, nor did the feasibility phase")
    if out[0] == "infeasible":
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


#: A requirement whose margin is below this at a window's end binds that end.
_WINDOW_BINDING = 1.0 + 1e-4


@dataclass(frozen=True)
class SpringWindow:
    """The spring rates for which the task can be met at all (the paper's steps 2–4, completed).

    The window is the projection of the feasible set onto ``k_s``: a spring
    rate is inside when *some* design with that spring — every other free
    parameter within its bounds, the PI gains re-tuned — meets every
    requirement, static and dynamic.  It depends on the task alone, not on
    the recommendation, so a design that meets every requirement (the
    baseline, say) always lies inside it.

    Attributes
    ----------
    lower, upper : float
        The ends, N/m: each the spring rate of a design found by the NLP and
        verified by direct analysis (so the window certainly reaches them).
    binding : Mapping[str, tuple of str]
        ``"lower"``/``"upper"`` → the requirements at margin 1 in the design at
        that end (what ends the window), or ``("spring_rate bound",)`` when the
        task's own bound on the spring ends it.
    ends : Mapping[str, Mapping[str, float]]
        The design (SI) at each end.
    static : tuple of (float, float) or None
        The static requirements' window of the GP (other parameters free): an
        outer bound, since it leaves the dynamic requirements out.
    chosen : float
        The recommendation's spring rate, N/m.
    limits : tuple of (float, float)
        The task's own bounds on the spring rate, N/m.
    """

    lower: float
    upper: float
    binding: Mapping[str, tuple[str, ...]]
    ends: Mapping[str, Mapping[str, float]]
    static: tuple[float, float] | None
    chosen: float
    limits: tuple[float, float]

    @property
    def bounds(self) -> tuple[tuple[str, str, float], ...]:
        """``(requirement, "lower" or "upper", spring rate N/m)`` for each requirement binding an end."""
        return tuple((name, kind, self.lower if kind == "lower" else self.upper)
                     for kind in ("lower", "upper") for name in self.binding[kind])

    @property
    def exact(self) -> bool:
        """Both ends meet the GP's outer bound (or the task's bounds): the window is exact."""
        if self.static is None:
            return False
        return (math.isclose(self.lower, self.static[0], rel_tol=1e-4)
                and math.isclose(self.upper, self.static[1], rel_tol=1e-4))

    def to_json(self) -> dict:
        return {"min": self.lower, "max": self.upper, "binding": {k: list(v) for k, v in self.binding.items()},
                "static_min": self.static[0] if self.static else None,
                "static_max": self.static[1] if self.static else None, "exact": self.exact}


# key -> (problem, sizing, window); holding the objects keeps their ids from being reused.
_WINDOW_CACHE: dict[tuple, tuple] = {}


def spring_window(problem: Problem, analysis: Analysis, sizing: Sizing | None = None) -> SpringWindow:
    """The spring window of ``problem`` (see :class:`SpringWindow`).

    Each end is an NLP: the smallest (largest) spring rate subject to every
    requirement, started from the recommendation and from the GP's start, each
    answer re-analysed by :func:`codesign.metrics.evaluate`; the best verified
    design gives the end.  Cached per (problem, recommendation), so the CLI,
    ``design.json`` and the report compute it once and show the same one.
    """
    design = analysis.design.to_dict()
    key = (id(problem), tuple(sorted(design.items())), id(sizing))
    hit = _WINDOW_CACHE.get(key)
    if hit is not None and hit[0] is problem and hit[1] is sizing:
        return hit[2]
    p = problem.parameter("spring_rate")
    static = tuple(sizing.windows["spring_rate"]) if sizing is not None else None
    if p.fixed:
        k = p.value
        window = SpringWindow(k, k, MappingProxyType({"lower": ("spring_rate bound",), "upper": ("spring_rate bound",)}),
                              MappingProxyType({"lower": design, "upper": design}), static, k, (k, k))
    else:
        starts = [design] + ([dict(sizing.start)] if sizing is not None and sizing.feasible else [])
        ends, binding, values = {}, {}, {}
        refs = static if static else (design["spring_rate"], design["spring_rate"])
        # One NLP, two virtual rows (push the spring down / up); the unused one stays inactive.
        targets = (Requirement("window.lower", "spring_rate", "max", refs[0], "stiffness", ""),
                   Requirement("window.upper", "spring_rate", "min", refs[1], "stiffness", ""))
        # Behind the report front's rows (inactive), so that it is the solve's built solver.
        nlp = CoDesignNLP(problem, shared_window_rows(problem, sizing, targets))
        for kind, target, better in (("lower", targets[0], min), ("upper", targets[1], max)):
            a, b = nlp.base_ab()
            j = nlp.index(target.name)
            a[j], b[j] = 1.0, 0.0
            found = [design]  # the recommendation meets every requirement: the window reaches it
            # and, should neither start converge, the recommendation moved to the GP's end of the window
            extra = [dict(design, spring_rate=target.required)] if static else []
            converged = False
            for group in (starts, extra):
                for start in group:
                    ok, _, x, *_ = nlp.run(nlp.x0(start), a, b, t_bounds=(INACTIVE, 40.0))
                    if ok:
                        cand = nlp.design(x)
                        if evaluate(problem, Design.from_mapping(cand)).feasible:
                            found.append(cand)
                            converged = True
                if converged:
                    break
            end = better(found, key=lambda d: d["spring_rate"])
            values[kind], ends[kind] = end["spring_rate"], MappingProxyType(dict(end))
            limit = p.lower if kind == "lower" else p.upper
            if not converged:
                binding[kind] = ("unknown: the optimizer found no design beyond the recommendation",)
            elif math.isclose(end["spring_rate"], limit, rel_tol=1e-5):
                binding[kind] = ("spring_rate bound",)
            else:
                an = evaluate(problem, Design.from_mapping(end))
                binding[kind] = tuple(n for n, m in an.requirements.items()
                                      if m.margin is not None and m.margin < _WINDOW_BINDING)
        window = SpringWindow(values["lower"], values["upper"], MappingProxyType(binding), MappingProxyType(ends),
                              static, analysis.design.spring_rate, (p.lower, p.upper))
    if len(_WINDOW_CACHE) > 32:
        _WINDOW_CACHE.clear()
    _WINDOW_CACHE[key] = (problem, sizing, window)
    return window
