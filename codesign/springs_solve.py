"""Analyse and solve a task with a nonlinear spring: operating forces are plants.

Each requirement holds at the operating forces of :func:`codesign.springs.operating_forces`
(its ``force_range`` or ``at_force``; loop-shape requirements over ``|F| ≤ max_force``),
each force the linear plant of :func:`codesign.springs.design_at_force`, evaluated by
:func:`codesign.metrics.evaluate` (the first wave's exact polynomial metrics, every force at once by
:func:`codesign.robust_batch.metrics_of`; or the completed plant's on each direction), in
:mod:`codesign.springs_analysis`.  A requirement's margin is the worst over its forces.

:func:`solve_profile` is the lexicographic max–min of weighted log-margins over the
profile's and the design's free parameters (scaled logarithms), every (requirement, force)
a row ``ln margin ≥ w t``, with SciPy's SLSQP on the *smoothed* transition.  The first
stage runs from a few starts and checks the *exact* piecewise profile on a dense grid of
forces, adding the worst failing force as an operating point and solving again; each later
stage holds the requirements SLSQP's multipliers name at their level and pushes the rest
(:func:`codesign.leximin.leximin`, the linear spring's driver).  The best linear spring of the
same task, solved by :func:`codesign.optimize.solve`, is the comparison the paper asked
for ("nonlinear stiffening springs may ease the design tradeoffs").
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from . import springs
from .spec import Parameter, Problem

# The analysis at operating forces lives in codesign.springs_analysis; its names are this module's too.
from .springs_analysis import (
    _FLOOR,
    _WHOLE_RANGE,
    DENSE_FORCES,
    OperatingAnalyses,
    ProfileAnalysis,
    _max_force,
    analyze_profile,
    analyze_profiles,
)

# The best linear spring of the same task lives in codesign.springs_linear; its names are this module's too.
from .springs_linear import LinearAhead, linear_ahead, linear_comparison, linear_problem

__all__ = [
    "DENSE_FORCES",
    "SPRING_FREE",
    "ProfileAnalysis",
    "ProfileSolution",
    "analyze_profile",
    "analyze_profiles",
    "linear_comparison",
    "linear_problem",
    "profile_parameters",
    "solve_profile",
    "summary_lines",
    "worst_force_text",
]

_LEVEL_CAP = 10.0  # as codesign.leximin.LEVEL_CAP: a factor 22 000 is as good as unbounded
_ROWS = 12  # rows per requirement in the SLSQP


def profile_parameters(problem: Problem) -> list[Parameter]:
    """The parameters searched: the design's (without ``spring_rate``, which the profile sets) and the profile's."""
    out = [p for p in problem.parameters if p.name != "spring_rate"]
    if problem.spring and problem.spring["type"] == "dual_rate":
        for key in springs.SPRING_KEYS:
            lo, hi, text = problem.spring[key]
            out.append(Parameter(key, lo, hi, text))
    return out


@dataclass(frozen=True)
class ProfileSolution:
    """The answer of :func:`solve_profile`.

    Attributes
    ----------
    status : {"optimal", "infeasible"}
    analysis : ProfileAnalysis
        The exact, dense check of the design returned (the closest design when infeasible).
    levels : Mapping[str, float]
        ``ln(margin)/weight`` of each weighted requirement, on the exact dense check, after
        every leximin stage.
    forces : Mapping[str, tuple]
        The operating forces each requirement was imposed at in the last solve.
    linear : dict or None
        The best linear spring on the same task: ``{"status", "leximin", "spring_rate"}``.
    solver : dict or None
        SLSQP's record: starts, how many converged (status 0), rounds of force refinement.
    parts : dict or None
        The catalog stack (:mod:`codesign.springs_catalog`): each stage's part, count, rate and travel.
    """

    problem: Problem
    status: str
    analysis: ProfileAnalysis
    levels: Mapping[str, float]
    forces: Mapping[str, tuple]
    linear: dict | None = None
    solver: dict | None = None
    parts: dict | None = None

    @property
    def leximin(self) -> tuple[float, ...]:
        return tuple(sorted(self.levels.values()))

    def to_json(self) -> dict:
        a = self.analysis
        design = {k: v for k, v in a.values.items() if k not in springs.SPRING_KEYS}
        out = {"problem": self.problem.name, "status": self.status, "design": design,
               "spring": a.profile.to_json(_max_force(a.values)),
               "requirements": {n: {"required": m.required, "achieved": m.achieved, "margin": m.margin,
                                    "met": m.met, "worst_at_force": a.worst_force[n]}
                                for n, m in a.margins.items()},
               "leximin": {"levels": dict(self.levels), "sorted": list(self.leximin),
                           "weights": dict(self.problem.weights)},
               "operating_forces": {n: list(f) for n, f in self.forces.items()}}
        if self.linear is not None:
            out["linear_comparison"] = dict(self.linear)
        if self.solver is not None:
            out["solver"] = dict(self.solver)
        if self.parts is not None:
            out["parts"] = dict(self.parts)
        return out


def _levels(problem, analysis):
    logs = analysis.log_margins()
    return {n: logs[n] / w for n, w in problem.weights}


class _Search:
    """SLSQP on the operating-force rows of one task (shared by the leximin and the fronts): the free
    parameters in scaled logarithms ``u ∈ [0, 1]``, then the level ``t``."""

    def __init__(self, problem: Problem, weights: Mapping[str, float] | None = None):
        self.problem = problem
        params = profile_parameters(problem)
        self.free = [p for p in params if not p.fixed]
        self.fixed_values = {p.name: p.value for p in params if p.fixed}
        self.lo = np.array([math.log(p.lower) for p in self.free])
        self.hi = np.array([math.log(p.upper) for p in self.free])
        self.weights = dict(problem.weights if weights is None else weights)
        self.names = [r.name for r in problem.requirements]
        self.extra: dict[str, tuple] = {}
        self.record = {"runs": 0, "converged": 0}
        # A dual rate's stiff stage must be at least its soft one (spec refuses ranges wholly below);
        # where the ranges overlap it is one more row, ln k_stiff − ln k_soft ≥ 0, after the requirements'.
        spring = problem.spring or {}
        self.ordered = spring.get("type") == "dual_rate" and spring["stiff_rate"][0] < spring["soft_rate"][1]
        # Each point's smoothed analysis once, however often SLSQP and its differences ask for it.
        self.analyses = OperatingAnalyses(problem, self.values_of, lambda: self.extra)

    def values_of(self, u) -> dict:
        v = dict(self.fixed_values)
        v.update({p.name: float(math.exp(self.lo[i] + u[i] * (self.hi[i] - self.lo[i])))
                  for i, p in enumerate(self.free)})
        return v

    def levels(self, analysis) -> dict:
        logs = analysis.log_margins()
        return {n: logs[n] / self.weights.get(n, 1.0) for n in self.names}

    def rows(self, z, held, active):
        return self._rows_of(self.analyses([z[:-1]])[0], z, held, active)

    def rows_many(self, zs, held, active) -> list:
        """:meth:`rows` at several points, their plants analysed together (a finite-difference Jacobian's)."""
        analyses = self.analyses([z[:-1] for z in zs])
        return [self._rows_of(a, z, held, active) for a, z in zip(analyses, zs)]

    def _rows_of(self, a, z, held, active):
        # Active requirements must reach w t, held ones their level, the others (loop-shape constraints,
        # unweighted requirements) must hold.
        out = []
        for n in self.names:
            per = sorted(math.log(m.margin) if m.margin and m.margin > 0 else _FLOOR for _, m in a.per_force[n])
            # SLSQP needs a fixed number of rows: the _ROWS smallest, the smallest repeated when fewer
            # (the set of forces changes with the design: the transition's sides, the largest force).
            per = (per + [per[0]] * _ROWS)[:_ROWS]
            if n in active:
                out += [x - self.weights[n] * z[-1] for x in per]
            elif n in held:
                out += [x - self.weights[n] * held[n] + _HOLD for x in per]
            else:
                out += [x - 1e-4 for x in per]
        if self.ordered:
            v = self.values_of(z[:-1])
            out.append(math.log(v["stiff_rate"] / v["soft_rate"]))
        return np.array(out)

    def run(self, u0, held, active):
        """Maximise ``t`` from ``u0``; SLSQP's result (its status is counted, the exact check decides)."""
        from scipy.optimize import minimize

        a0 = self.analyses([np.asarray(u0, dtype=float)])[0]
        t0 = min(self.levels(a0)[n] for n in active)
        z0 = np.concatenate([u0, [max(min(t0, _LEVEL_CAP), -30.0)]])
        from .springs_jacobian import slsqp_jacobian

        nf = len(self.free)
        bounds = [(0.0, 1.0)] * nf + [(-30.0, _LEVEL_CAP)]
        fun = lambda z: self.rows(z, held, active)
        jac = slsqp_jacobian(fun, lambda zs: self.rows_many(zs, held, active), bounds)
        res = minimize(lambda z: -z[-1], z0, jac=lambda z: np.concatenate([np.zeros(nf), [-1.0]]),
                       method="SLSQP", constraints=[{"type": "ineq", "fun": fun, **({"jac": jac} if jac else {})}],
                       bounds=bounds, options={"maxiter": 150, "ftol": 1e-9})
        self.record["runs"] += 1
        self.record["converged"] += int(res.status == 0)
        return res

    def multipliers(self, res, active):
        lam = np.asarray(res.get("multipliers", []), dtype=float).ravel()
        if lam.size != _ROWS * len(self.names) + int(self.ordered):
            return {n: 1.0 for n in active}  # no multipliers: hold them all (the leximin ends)
        return {n: float(np.sum(np.clip(lam[i * _ROWS:(i + 1) * _ROWS], 0.0, None)))
                for i, n in enumerate(self.names) if n in active}


_HOLD = 1e-5  # ln margin an earlier stage's level may give back (SLSQP's own tolerance)


def solve_profile(problem: Problem, *, starts: int = 5, rounds: int = 3, seed: int = 1,
                  compare: bool = True, ahead: LinearAhead | None = None) -> ProfileSolution:
    """The leximin of weighted log-margins over the profile and the design (module docstring).

    The first stage maximises the smallest weighted log-margin ``t`` (SLSQP from ``starts``
    starts, the exact dense check adding failing forces for up to ``rounds`` more); each
    later stage holds the requirements whose rows carry SLSQP's multipliers at their level and
    maximises the next, as :func:`codesign.leximin.leximin` does for a linear spring.  A later
    stage is kept only when the exact dense check still meets every requirement and holds
    every earlier level.  ``compare``: add the best linear spring (:func:`linear_comparison`),
    taken from ``ahead`` (:func:`codesign.springs_linear.linear_ahead`) when it was started there.
    """
    from .leximin import Stage, leximin

    search = _Search(problem)
    free, weights, values_of, run = search.free, search.weights, search.values_of, search.run
    extra, record, multipliers = search.extra, search.record, search.multipliers

    # Stage 1: multi-start, ranked by the exact dense check (not by the solver's claim).
    active0 = tuple(weights)
    rng = np.random.default_rng(seed)
    cands = [np.full(len(free), 0.5)] + [rng.random(len(free)) for _ in range(starts - 1)]
    used = 0
    for _round in range(rounds + 1):
        used = _round + 1
        scored = []
        for u0 in cands:
            res = run(u0, {}, active0)
            a = analyze_profile(problem, values_of(res.x[:-1]))
            scored.append((min(_levels(problem, a).values()) if a.feasible else
                           min(a.log_margins().values()) - 100.0, res, a))
        _score, first, a = max(scored, key=lambda s: s[0])
        if a.feasible:
            break
        # Add each failing requirement's worst exact force as an operating point, solve again from here.
        for n, m in a.margins.items():
            if not m.met:
                extra[n] = tuple(sorted(set(extra.get(n, ())) | {a.worst_force[n]}))
        cands = [first.x[:-1]] + cands[1:2]
    best = {"res": first, "analysis": a}
    stages_kept = []

    calls = []  # (active, level, kept) of each stage: what it fixed is its active less the next one's

    def solve_stage(held, active, warm):
        stage = _solve_stage(held, active, warm)
        calls.append((tuple(active), stage.level, len(stages_kept)))
        return stage

    def _solve_stage(held, active, warm):
        if warm is None:  # the first stage, solved above
            res, an = first, a
        else:
            start = best["analysis"]
            res = run(warm[:-1], held, active)
            an = analyze_profile(problem, values_of(res.x[:-1]))
            lv = _levels(problem, an)
            kept = (res.status == 0 and an.feasible
                    and all(lv[n] >= level - 1e-3 * max(1.0, abs(level)) for n, level in held.items()))
            if not kept:  # keep the previous design; hold every remaining requirement where it is
                lv0 = _levels(problem, start)
                return Stage(min(lv0[n] for n in active), {n: 1.0 for n in active}, warm)
        if an.feasible:
            best.update(res=res, analysis=an)
        lv = _levels(problem, an)
        level = min(lv[n] for n in active)
        stages_kept.append(level)
        return Stage(level, multipliers(res, active), res.x)

    if a.feasible and weights:
        leximin(solve_stage, weights)
    stages, kept_before = [], 0
    for i, (active, level, kept_count) in enumerate(calls):
        after = set(calls[i + 1][0]) if i + 1 < len(calls) else set()
        stages.append({"fixed": [n for n in active if n not in after], "level": level,
                       "kept": kept_count > kept_before})
        kept_before = kept_count
    a = best["analysis"]
    forces = {r.name: tuple(springs.operating_forces(problem, a.values, a.profile, r, extra.get(r.name, ())))
              for r in problem.requirements}
    status = "optimal" if a.feasible else "infeasible"
    linear = (ahead.value(problem) if ahead is not None else linear_comparison(problem)) if compare else None
    solver = {"method": "SLSQP", "runs": record["runs"], "converged": record["converged"], "rounds": used,
              "stage_levels": stages_kept, "stages": stages}
    return ProfileSolution(problem, status, a, _levels(problem, a), forces, linear, solver)


#: Requirements whose metric does not involve the spring (stall force P_s A, no-load speed, the power
#: point's speed): one value at every operating force.
SPRING_FREE = ("force", "speed", "power")


def worst_force_text(problem: Problem, name: str, force: float) -> str:
    """Where a requirement's worst margin lies: ``at 1500 N``, or that the spring does not enter it."""
    if name in SPRING_FREE:
        return "at every force (the spring does not enter it)"
    req = problem.requirement(name)
    if getattr(req, "forces", None) is None and name not in _WHOLE_RANGE and name != "spring_travel":
        return f"at {force:.4g} N (no operating force given: k(0))"
    return f"at {force:.4g} N"


def summary_lines(sol: ProfileSolution) -> list[str]:
    """The terminal summary: the profile, each margin at its worst force, and the linear spring beside it."""
    from .units import format_quantity

    a, prof = sol.analysis, sol.analysis.profile
    lines = [f"{sol.problem.name}: {sol.status} ({prof.type} spring)"]
    if prof.type == "dual_rate":
        lines.append(f"  spring: soft {format_quantity(prof.soft_rate, 'stiffness')}, stiff "
                     f"{format_quantity(prof.stiff_rate, 'stiffness')}, transition "
                     f"{format_quantity(prof.transition_force, 'force')}; k(0) "
                     f"{format_quantity(prof.rate_at_zero, 'stiffness')}")
    from .spec import DESIGN_KEYS

    for key in ("piston_area", "valve_rated_flow", "supply_pressure", "kappa", "I"):
        if key in a.values:
            at = " (at k(0))" if key in ("kappa", "I") else ""  # eq 12's gains are referred to k(0)
            lines.append(f"  {key}: {format_quantity(a.values[key], DESIGN_KEYS[key])}{at}")
    lines.append("  requirement margins (worst over the operating forces):")
    for n, m in a.margins.items():
        shown = f"{m.margin:.4g}" if m.margin is not None else "undefined"
        lines.append(f"    {n}: margin {shown} {worst_force_text(sol.problem, n, a.worst_force[n])} "
                     f"{'met' if m.met else 'NOT met'}")
    lin = sol.linear
    if lin is not None:
        mine = ", ".join(f"{x:.4g}" for x in sol.leximin) if sol.status == "optimal" else "infeasible"
        from .report.spring_section import linear_leximin_text

        theirs = linear_leximin_text(lin)
        lines.append(f"  leximin (ln margin/weight, smallest first): this profile [{mine}]; "
                     f"best linear spring [{theirs}]")
    return lines


def _catalog_solve(problem: Problem, ahead: LinearAhead | None = None):
    """The best stack of catalog parts (its solution and the terminal's lines), or the continuous profile's
    solution marked infeasible when no stack serves; the linear comparison from ``ahead`` when given."""
    from .springs_catalog import choose_stages

    best, outcomes = choose_stages(problem)
    solved = sum(o.solution is not None for o in outcomes)
    count = f"({len(outcomes)} combinations of a softer and a stiffer stage: {solved} solved, " \
            f"{len(outcomes) - solved} outside the task's ranges)"
    if best is None:
        sol = solve_profile(problem, ahead=ahead)
        parts = {"chosen": False, "continuous_status": sol.status,
                 "combinations": {"total": len(outcomes), "solved": solved}}
        return dataclasses.replace(sol, status="infeasible", parts=parts), [
            "  no stack of catalog parts meets every requirement " + count,
            *[f"    {o.soft.label()} + {o.stiff.label()}: {o.reason}" for o in outcomes if o.solution is not None][:8]]
    parts = {name: {"part": st.part.part, "count": st.count, "rate": st.rate, "usable_travel": st.travel}
             for name, st in (("soft_stage", best.soft), ("stiff_stage", best.stiff))}
    parts["combinations"] = {"total": len(outcomes), "solved": solved}
    parts["chosen"] = True
    linear = ahead.value if ahead is not None else linear_comparison
    sol = dataclasses.replace(best.solution, problem=problem, linear=linear(problem), parts=parts)
    return sol, [f"  parts: soft stage {best.soft.label()} (solid at {best.soft.solid_force:.4g} N), stiff stage "
                 f"{best.stiff.label()} " + count]


def cli_solve(args, problem: Problem, out) -> int:
    """``codesign solve`` on a nonlinear-spring task: design.json, and report.md, report.html and the
    figures unless ``--no-report`` (:func:`codesign.report.spring_section.write_spring_report`); exit 0 or 3."""
    import json

    from . import sizing_child
    from .report.report_painter import InProcessReportPainter, report_painter
    from .report.spring_section import eased_by, write_spring_report

    # The best linear spring, the one solve here with a GP, in a child beside the profile's SLSQP; without
    # that child, its GP in the command's sizing child (both where a core is free; issue 17).
    ahead = linear_ahead(problem)
    if ahead is None:
        sizing_child.start()
    # The figures' child: matplotlib imported there while the profile is solved (issue 17).
    painter = InProcessReportPainter() if args.no_report else report_painter(problem)
    try:
        stack_lines = []
        if (problem.catalog or {}).get("springs"):  # the two stages from catalog parts
            sol, stack_lines = _catalog_solve(problem, ahead)
        else:
            sol = solve_profile(problem, ahead=ahead)
        simulation = None
        if getattr(args, "simulate", False) and not args.no_report and sol.status == "optimal":
            from .springs_sim import report_parts, simulate_profile

            simulation = report_parts(simulate_profile(problem, sol.analysis.values))
        out = write_spring_report(sol, out, args.no_report, simulation, painter=painter)
    finally:
        painter.close()
        if ahead is not None:
            ahead.cancel()
    if args.json:
        print(json.dumps(sol.to_json(), indent=2, allow_nan=False))
    else:
        print("\n".join(summary_lines(sol) + stack_lines))
        print("  " + eased_by(sol))
        from .springs_review import warnings_of

        warnings = warnings_of(sol)
        if warnings:
            print("\ndesign-review warnings (rules of thumb, not requirements):")
            print("\n".join(f"  {w}" for w in warnings))
        names = ["design.json"] if args.no_report else ["design.json", "report.md", "report.html"]
        print("\nwritten: " + ", ".join(str(out / n) for n in names))
    return 0 if sol.status == "optimal" else 3


def baseline_values(problem: Problem) -> dict:
    """The task's baseline design (SI) with its profile's values; SpecError naming what is missing."""
    from .errors import SpecError

    values = {p.name: p.value for p in problem.parameters if p.fixed}
    values.update(dict(problem.baseline or ()))
    # Every missing key at once, one line each, as Problem.baseline_values does for a linear spring.
    errors = []
    if problem.spring["type"] == "dual_rate":
        for key in springs.SPRING_KEYS:
            lo, hi, _ = problem.spring[key]
            given = problem.spring.get("baseline", {}).get(key)
            if given is None and lo != hi:
                errors.append((f"baseline.{key}", f"missing (design.spring.{key} is a range, so analyze needs a value)"))
            values[key] = given if given is not None else lo
    errors += [(f"baseline.{p.name}", f"missing (design.{p.name} is a range, so analyze needs a value)")
               for p in problem.parameters if p.name != "spring_rate" and p.name not in values]
    if not errors and problem.spring["type"] == "dual_rate" and values["stiff_rate"] < values["soft_rate"]:
        errors.append(("baseline.stiff_rate", (f"expected at least baseline.soft_rate ({values['soft_rate']:.6g} "
                                               f"N/m), got {values['stiff_rate']:.6g} N/m")))
    if errors:
        raise SpecError(problem.source, errors)
    return values


def cli_analyze(args, problem: Problem) -> int:
    """``codesign analyze`` on a nonlinear-spring task: the baseline at its operating forces."""
    import json


    values = baseline_values(problem)
    a = analyze_profile(problem, values)
    levels = _levels(problem, a)
    sol = ProfileSolution(problem, "feasible" if a.feasible else "infeasible", a, levels, {})
    data = sol.to_json()
    if args.json:
        print(json.dumps(data, indent=2, allow_nan=False))
    else:
        print("\n".join(summary_lines(sol)))
    return 0
