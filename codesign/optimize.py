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
from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import Mapping

import numpy as np

from . import plant
from .leximin import LEVEL_CAP, Stage, leximin
from .metrics import Analysis, Design, evaluate
from .nlp import BACKOFF, INACTIVE, CoDesignNLP, SolveError
from .sizing import Sizing, size
from .spec import Problem, Requirement
from .units import format_quantity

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

_N_STARTS = 8  # Latin hypercube starts besides the GP's
_SEED = 20000  # fixed: the same task gives the same answer


class _StageFailed(Exception):
    """A leximin stage found no design: either the task is infeasible or IPOPT failed."""


@dataclass(frozen=True)
class Relaxation:
    """How far one requirement must move for the task to become feasible.

    Attributes
    ----------
    requirement : str
    field : str
        Task-file field that moves (``"impedance.max"``).
    required : float
        The bound now (SI).
    relaxed : float
        The bound that would be feasible (SI).
    sentence : str
        ``"impedance.max would have to rise from 500 N/m to 4.1 kN/m"``.
    """

    requirement: str
    field: str
    required: float
    relaxed: float
    sentence: str


@dataclass(frozen=True)
class Infeasibility:
    """Diagnosis of an infeasible task.

    Attributes
    ----------
    alone : tuple of Relaxation
        Each requirement that, relaxed alone, makes the task feasible.
    joint : tuple of Relaxation
        The smallest joint relaxation (least total log-relaxation), the
        requirements that move in it.
    conflicting : tuple of str
        The requirements in conflict (those the joint relaxation moves, and
        any that fixes the task alone).
    static : bool
        True when the static requirements alone conflict (the GP's
        certificate).
    """

    alone: tuple[Relaxation, ...]
    joint: tuple[Relaxation, ...]
    conflicting: tuple[str, ...]
    static: bool
    note: str | None = None

    def sentences(self) -> list[str]:
        """Readable lines for the terminal."""
        out = [self.note] if self.note else []
        out.append(f"the requirements in conflict: {', '.join(self.conflicting)}")
        if self.alone:
            out.append("any one of these alone would do: " + ", or ".join(r.sentence for r in self.alone))
        if self.joint:
            out.append("the smallest joint change: " + "; ".join(r.sentence for r in self.joint))
        return out

    def to_json(self) -> dict:
        row = lambda r: {"requirement": r.requirement, "field": r.field, "required": r.required,
                         "relaxed": r.relaxed, "sentence": r.sentence}
        return {"conflicting": list(self.conflicting), "alone": [row(r) for r in self.alone],
                "joint": [row(r) for r in self.joint], "static": self.static, "note": self.note}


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
            out["infeasibility"] = self.infeasibility.to_json()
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
# Bounds moved by a log-relaxation, for sentences and tests.
# ---------------------------------------------------------------------------

_FIELDS = {"power": "power.speed", "impedance": "impedance.max"}


def relaxed_bound(req: Requirement, delta: float) -> float:
    """The bound of ``req`` after relaxing its log-margin by ``delta`` (> 0 loosens)."""
    if req.dimension == "decibel":
        return req.required + 20.0 * delta / math.log(10.0)
    if req.sense == "min":
        return req.required * math.exp(-delta)
    return req.required * math.exp(delta)


def _percent_delta(req: Requirement) -> float:
    """The log-margin gained by relaxing ``req``'s bound by 1 % of its value."""
    if req.dimension == "decibel":
        return 0.01 * abs(req.required) * math.log(10.0) / 20.0
    return -math.log(0.99) if req.sense == "min" else math.log(1.01)


def _sentence(req: Requirement, relaxed: float) -> str:
    verb = "rise" if relaxed > req.required else "fall"
    shown = lambda v: format_quantity(v, req.dimension, req.unit)
    return f"{_FIELDS.get(req.name, req.name)} would have to {verb} from {shown(req.required)} to {shown(relaxed)}"


# ---------------------------------------------------------------------------
# Solving.
# ---------------------------------------------------------------------------


def _lhs(n: int, dim: int, seed: int) -> np.ndarray:
    from scipy.stats import qmc

    if dim == 0:
        return np.zeros((0, 0))
    return qmc.LatinHypercube(d=dim, seed=seed).random(n)


def _starts(nlp: CoDesignNLP, sizing: Sizing, seed: int = _SEED) -> list[np.ndarray]:
    starts = [nlp.x0(sizing.start)]
    for row in _lhs(_N_STARTS, nlp.n_free, seed):
        values = dict(sizing.start)
        for p, ui in zip(nlp.free, row):
            values[p.name] = math.exp(math.log(p.lower) + ui * (math.log(p.upper) - math.log(p.lower)))
        starts.append(nlp.x0(values))
    return starts


class _Stager:
    """Leximin stages on the NLP: the first multi-started, the rest warm."""

    def __init__(self, nlp: CoDesignNLP, weights: Mapping[str, float], starts: list[np.ndarray]):
        self.nlp, self.weights, self.starts = nlp, dict(weights), starts
        self.stage_sensitivities: list[dict[str, float]] = []

    def ab(self, fixed, active):
        nlp = self.nlp
        a, b = nlp.base_ab()
        for j, req in enumerate(nlp.requirements):
            if req.name in active:
                a[j] = self.weights[req.name]
            elif req.name in fixed:
                # Held at the log-margin its stage reached (w t + BACKOFF, the
                # push rows' own form) to within the solver's accuracy: a hold
                # any looser lets a flat optimum drift and the next level gain.
                b[j] = self.weights[req.name] * fixed[req.name] + BACKOFF - _HOLD_TOL
        return a, b

    def __call__(self, fixed, active, warm):
        a, b = self.ab(fixed, active)
        candidates = self.starts if warm is None else [warm[0]]
        best = None
        statuses = []
        for x0 in candidates:
            lam = warm[1] if warm is not None else None
            ok, status, x, lam_g, fval, params = self.nlp.run(x0, a, b, lam=lam)
            statuses.append(status)
            if ok and (best is None or x[self.nlp.n_free] > best[0][self.nlp.n_free] + 1e-9):
                best = (x, lam_g, params)
        if best is None:
            raise _StageFailed(", ".join(sorted(set(statuses))))
        x, lam_g, params = best
        if warm is None and x[self.nlp.n_free] < 0.0:
            raise _StageFailed("a weighted requirement cannot be met")
        share, sens = self.nlp.requirement_multipliers(x, lam_g, params)
        if warm is None:
            self.stage_sensitivities = []
        self.stage_sensitivities.append(sens)
        return Stage(float(x[self.nlp.n_free]), {r: share[r] for r in active}, (x, lam_g, params))


def _feasibility(nlp: CoDesignNLP, starts, push: str | None = None):
    """max t with every requirement (or only ``push``) at ``ln m ≥ t``: t* ≥ 0 iff feasible.

    Returns the level and the maximiser, or (None, None) when no start converged.
    """
    a, b = nlp.base_ab()
    for j, r in enumerate(nlp.requirements):
        if nlp.real(j) and (push is None or r.name == push):
            a[j], b[j] = 1.0, 0.0
    best = None
    for x0 in starts:
        ok, status, x, lam_g, fval, params = nlp.run(x0, a, b)
        if ok and (best is None or x[nlp.n_free] > best[nlp.n_free]):
            best = x
    return (None, None) if best is None else (float(best[nlp.n_free]), best)


def _diagnose(nlp: CoDesignNLP, starts, static: bool) -> tuple[Infeasibility, dict | None]:
    """The diagnosis, and the closest design (largest smallest log-margin of all requirements)."""
    reqs = [r for j, r in enumerate(nlp.requirements) if nlp.real(j)]
    _, closest = _feasibility(nlp, starts)
    # The relaxations start from the design closest to feasible and a few others.
    starts = ([closest] if closest is not None else []) + starts[:3]
    alone = []
    for req in reqs:
        level, _ = _feasibility(nlp, starts, push=req.name)
        if level is not None and level < 0.0:
            relaxed = relaxed_bound(req, -level + BACKOFF)
            alone.append(Relaxation(req.name, _FIELDS.get(req.name, req.name), req.required, relaxed,
                                    _sentence(req, relaxed)))
    # Smallest joint relaxation: minimise the sum of log-relaxations, t held at 0.
    best = None
    for x0 in starts:
        a, b = nlp.base_ab()
        real = np.array([nlp.real(j) for j in range(nlp.n_req)], dtype=float)
        ok, status, x, lam_g, fval, params = nlp.run(
            x0, a, b, rho=real, c_t=0.0, t_bounds=(0.0, 0.0), slack_ub=50.0 * real)
        if ok and (best is None or fval < best[1]):
            best = (x, fval)
    joint = []
    if best is not None:
        slacks = [sl for j, sl in enumerate(best[0][nlp.n_free + 2:nlp.n_free + 2 + nlp.n_req]) if nlp.real(j)]
        for req, sl in zip(reqs, slacks):
            if sl > 1e-6:
                relaxed = relaxed_bound(req, float(sl))
                joint.append(Relaxation(req.name, _FIELDS.get(req.name, req.name), req.required, relaxed,
                                        _sentence(req, relaxed)))
    names = []
    for r in joint + alone:
        if r.requirement not in names:
            names.append(r.requirement)
    closest_design = nlp.design(closest) if closest is not None else None
    return Infeasibility(tuple(alone), tuple(joint), tuple(names), static), closest_design


def _gains(problem: Problem, analysis: Analysis) -> dict[str, float]:
    if problem.valve_rated_current is None:
        return {}
    d = analysis.design
    K_v = d.valve_rated_flow / problem.valve_rated_current
    K, K_i = plant.physical_gains(d.kappa, d.I, analysis.metrics["omega_o"], d.spring_rate, d.piston_area, K_v)
    return {"K": K, "K_i": K_i, "K_v": K_v}


def _levels(problem: Problem, analysis: Analysis, weights) -> dict[str, float]:
    return {n: math.log(analysis.requirements[n].margin) / w for n, w in weights.items()}


def solve(problem: Problem, *, seed: int = _SEED, refine_rounds: int = 4, sizing: Sizing | None = None) -> Solution:
    """Recommend a design: the leximin of weighted log-margins with every requirement met.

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

    Returns
    -------
    Solution
        ``status == "infeasible"`` with a diagnosis when no design meets every
        requirement.

    Raises
    ------
    SolveError
        IPOPT failed from every start (not an infeasibility).
    """
    sizing = sizing if sizing is not None else size(problem)
    nlp = CoDesignNLP(problem)
    starts = _starts(nlp, sizing, seed)
    weights = dict(problem.weights)

    def infeasible(static):
        diagnosis, closest = _diagnose(nlp, starts, static=static)
        analysis = evaluate(problem, Design.from_mapping(closest)) if closest is not None else None
        return Solution(problem, "infeasible", analysis, {}, {}, sizing, infeasibility=diagnosis,
                        solves=nlp.solves)

    if not sizing.feasible:
        return infeasible(static=True)
    stager = _Stager(nlp, weights, starts)
    for _ in range(refine_rounds + 1):
        try:
            result = leximin(stager, weights)
        except _StageFailed as failed:
            # Either no design meets the requirements or IPOPT failed: the
            # feasibility phase (always feasible itself) tells which.
            level, _ = _feasibility(nlp, starts)
            if level is not None and level < 0.0:
                return infeasible(static=False)
            raise SolveError(f"no start converged in a leximin stage (IPOPT: {failed})") from None
        x, lam_g, params = result.solution
        if not nlp.refine(x, params):
            break
        stager.starts = [x]
    analysis = evaluate(problem, Design.from_mapping(nlp.design(x)))
    if not analysis.feasible:
        failed = [n for n, m in analysis.requirements.items() if not m.met]
        raise SolveError(f"the optimum fails the independent check on: {', '.join(failed)}")
    sens = _sensitivities(problem, result, stager.stage_sensitivities)
    return Solution(problem, "optimal", analysis, MappingProxyType(_levels(problem, analysis, weights)),
                    MappingProxyType(sens), sizing, gains=MappingProxyType(_gains(problem, analysis)),
                    solves=nlp.solves)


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
        nlp = CoDesignNLP(problem, targets)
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
