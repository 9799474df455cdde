"""Everything a design review reads, computed once so the report only draws it.

:func:`prepare` gathers, from a solve and its front: the baseline's analysis,
the frequency responses (the paper's Figs 4–5) and force–speed curves of
baseline and recommendation, the spring window, the front's log–log slope,
the binding requirements, the supplier's spring specification, the
design-review checks, and the software versions.
"""

from __future__ import annotations

import math
import platform
from dataclasses import dataclass, field
from importlib import metadata
from typing import Mapping

import numpy as np

from .metrics import (
    Analysis,
    ForceSpeedCurve,
    FrequencyResponse,
    analyze,
    force_speed_curve,
    frequency_response,
)
from .nlp_structure import shared_front_extra
from .optimize import Solution, SpringWindow, spring_window
from .pareto import ParetoFront
from .spec import SpecError

__all__ = ["Check", "Review", "prepare", "prepare_parts", "task_parts", "fronts", "front_parts", "provenance",
           "BINDING_MARGIN"]

#: A requirement with a margin below this binds the design.
BINDING_MARGIN = 1.0 + 1e-4


@dataclass(frozen=True)
class Check:
    """A design-review rule of thumb (not a requirement): passed or a warning."""

    name: str
    passed: bool
    text: str


@dataclass(frozen=True)
class Review:
    """What the report shows; see the module docstring.

    Attributes
    ----------
    solution : Solution
    front : ParetoFront or None
        The front through the recommendation: its weighted requirements that
        are not objectives held at their recommended margins.
    context_front : ParetoFront or None
        The front with every requirement merely met (drawn beside it).
    baseline : Analysis or None
    responses : Mapping[str, FrequencyResponse]
        ``"recommended"`` and ``"baseline"``.
    force_speed : Mapping[str, ForceSpeedCurve]
    window : SpringWindow or None
    front_slope : float or None
        d ln(objective 2)/d ln(objective 1) along a two-objective front (least squares).
    binding : tuple of str
        Requirements whose margin is below :data:`BINDING_MARGIN`.
    spring : Mapping[str, float]
        ``rate`` (N/m), ``travel_at_stall`` (m), ``force_at_travel`` (N).
    bore_diameter : float or None
        m.
    checks : tuple of Check
    versions : Mapping[str, str]
    simulation : codesign.simulate.Simulation or None
        The nonlinear check of the recommendation, when run.
    simulation_summary : Mapping or None
        Its figures (:func:`codesign.simulate.summary`).
    provenance : Mapping
        :func:`provenance` of the task.
    front_ends : tuple of FrontEnd
        What stops the front at each of its two ends.
    """

    solution: Solution
    front: ParetoFront | None
    context_front: ParetoFront | None
    baseline: Analysis | None
    responses: Mapping[str, FrequencyResponse]
    force_speed: Mapping[str, ForceSpeedCurve]
    window: SpringWindow | None
    front_slope: float | None
    binding: tuple[str, ...]
    spring: Mapping[str, float]
    bore_diameter: float | None
    checks: tuple[Check, ...]
    versions: Mapping[str, str]
    simulation: object | None = None
    simulation_summary: Mapping | None = None
    provenance: Mapping = field(default_factory=dict)
    front_ends: tuple = ()
    plant: object | None = None  # codesign.plant_review.PlantReview of a completed-plant task (issue 13)
    duty: object | None = None  # codesign.duty_review.DutyReview of a task with a duty cycle (issue 15)


def provenance(problem) -> dict:
    """What a result was made from: the codesign version, the task file's SHA-256 and a date.

    The date comes only from ``SOURCE_DATE_EPOCH`` (seconds since 1970, UTC), the
    reproducible-builds convention: without it there is no date, so the same
    task and version write the same bytes.
    """
    import hashlib
    import os
    from datetime import datetime, timezone
    from pathlib import Path

    from . import __version__

    path = Path(problem.source)
    digest = hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else None
    epoch = os.environ.get("SOURCE_DATE_EPOCH", "").strip()
    date = None
    if epoch.isdigit():
        date = datetime.fromtimestamp(int(epoch), tz=timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")
    return {"codesign": __version__, "task": problem.source, "task_sha256": digest, "date": date}


def _versions() -> dict[str, str]:
    """The installed versions the report names: an imported package's own ``__version__`` where it
    is that of its installed distribution (reading each distribution's metadata costs ~10 ms)."""
    import sys

    out = {"python": platform.python_version()}
    for name in ("codesign", "casadi", "cvxpy", "numpy", "scipy", "pint", "pydantic", "matplotlib"):
        own = getattr(sys.modules.get(name), "__version__", None)
        if isinstance(own, str) and own and name != "codesign":
            out[name] = own
            continue
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def _checks(solution: Solution) -> tuple[Check, ...]:
    problem, a = solution.problem, solution.analysis
    m, d = a.metrics, a.design
    nominal = " (nominal plant)" if getattr(solution, "robust", None) is not None else ""  # issue 14
    out = []
    force = problem.requirement("force") or problem.requirement("power")
    if force is not None:
        needed = force.required if force.name == "force" else force.point_force
        ratio = m["max_force"] / needed
        out.append(Check("stall force", ratio >= 1.3,
                         f"stall force {m['max_force']:.4g} N{nominal} is {ratio:.2f}× the required {needed:.4g} N "
                         f"(rule of thumb: at least 1.3×)"))
    power = problem.requirement("power")
    if power is not None:
        share = power.point_force / (d.supply_pressure * d.piston_area)
        out.append(Check("load pressure at the power point", abs(share - 2 / 3) <= 0.1,
                         f"load pressure at the power point is {100 * share:.0f} % of supply (valve drop "
                         f"{100 * (1 - share):.0f} %; rule of thumb: about 67 %, a third across the valve)"))
    valve = 1.0 / d.valve_time_constant
    ratio = valve / m["closed_loop_bandwidth"]
    out.append(Check("valve bandwidth", ratio >= 3.0,
                     f"valve bandwidth {valve / (2 * math.pi):.4g} Hz is {ratio:.2f}× the closed-loop force "
                     f"bandwidth {m['closed_loop_bandwidth'] / (2 * math.pi):.4g} Hz{nominal} "
                     f"(rule of thumb: at least 3×)"))
    return tuple(out)


def fronts(solution: Solution, progress=None) -> tuple[ParetoFront | None, ParetoFront | None]:
    """The front through the recommendation and, when that differs, the plain front.

    The weighted requirements that are not objectives of the front (the power
    point, say) are held at the recommendation's margins, so the recommended
    design lies on the first front; the second has every requirement merely met.
    """
    main, beside = front_parts(solution, progress)
    through, plain = main()
    for part in beside:  # the plain front, after the one through the recommendation
        plain = part[1]()
    return through, plain


def front_parts(solution: Solution, progress=None):
    """:func:`fronts` as ``(main, beside)``: ``main()`` gives ``(through, None)``; ``beside`` is
    ``[("context_front", compute, valid)]`` where there is a plain front, else empty: ``compute()``
    after ``main()`` is the one-process route; computed before it (a forked child's copy), its value
    is that route's where ``valid()`` says so after ``main()`` (see :class:`codesign.review_fork.Beside`).

    The front solver is built here, before either is called, so that a child forked after this
    call inherits the build (:mod:`codesign.review_fork`) — unless nothing but ``main`` reads it
    (no plain front, and the window not on its structure): then ``main`` builds it.
    """
    from .pareto import OBJECTIVES, front_solver, pareto_front

    if solution.status != "optimal":
        return (lambda: (None, None)), []
    if getattr(solution, "robust", None) is not None:  # issue 14: fronts of worst-case metrics
        from .robust_front import solution_front_parts

        return solution_front_parts(solution, progress)
    problem = solution.problem
    # An objective's requirement may be named apart from it (duty_mean_power bounds duty_power): not held.
    metrics = {OBJECTIVES[o][0] for o in problem.pareto_objectives}
    objectives = set(problem.pareto_objectives) | {r.name for r in problem.requirements if r.metric in metrics}
    weights = dict(problem.weights)
    hold = {n: w * lvl - 1e-7 for n, lvl in solution.levels.items() if n not in objectives
            for w in [weights[n]] if w * lvl > 1e-6}
    # With the window's rows after the objectives' (inactive): the solve's built solver, not a second one.
    extra = shared_front_extra(problem, problem.pareto_objectives, solution.sizing)
    start = solution.analysis.design.to_dict()
    if not hold and not extra:
        # Nothing else reads this front's solver (no plain front; the window on an NLP of its own):
        # built in main(), after a child is forked, which starts on the other parts meanwhile.
        def alone():
            solver = front_solver(problem, problem.pareto_objectives, sizing=solution.sizing)
            if solver is None:
                return None, None
            return pareto_front(problem, progress=progress, hold=hold, start=start, solver=solver,
                                include=solution.analysis), None

        return alone, []
    solver = front_solver(problem, problem.pareto_objectives, sizing=solution.sizing, extra=extra)
    if solver is None:
        return (lambda: (None, None)), []
    # The warm-start variant every front's points solve on (built once per structure): built now, a
    # child forked next inherits it rather than building it again; the front here would build it anyway.
    solver.nlp.warm_solver()

    def main():
        return pareto_front(problem, progress=progress, hold=hold, start=start, solver=solver,
                            include=solution.analysis), None

    def plain():
        # The plain front is context, drawn as a line: fewer points do.  Its ends start from the
        # recommendation too (it meets every requirement and more: the plain front drops the holds),
        # the multi-start only should that fail, as for the front through it: 4 cold solves instead of 20.
        return pareto_front(problem, points=12, solver=solver, start=start)

    # On the same solver after the front through the recommendation, the plain front reads only the
    # refinement slots it leaves (the rest of the solver's state each front sets before reading it):
    # computed beside it from the slots before it, it is the same front wherever those did not change.
    before = {k: v.copy() for k, v in solver.nlp.extra.items()}

    def unrefined():
        return all(np.array_equal(solver.nlp.extra[k], v) for k, v in before.items())

    return main, ([("context_front", plain, unrefined)] if hold else [])


def prepare_parts(solution: Solution, skip=()) -> list:
    """The parts of :func:`prepare` that solve NLPs, as ``[(name, compute), ...]`` in the order
    :func:`prepare` computes them; their values passed back as ``prepare(..., computed=...)``.

    ``"window.lower"``, ``"window.upper"`` the spring window's ends
    (:func:`codesign.window.window_end`, where the spring rate is free and the window not
    computed yet); ``"duty_middle"`` the duty review's bandwidth–impedance middle
    (:func:`codesign.duty_review.middle_found`); ``"plant_ideal"`` the plant review's
    ideal-model solve (:func:`codesign.plant_review.ideal_found`).  Each reads only ``solution``
    (see :mod:`codesign.review_fork`).  ``skip``: names computed elsewhere (:func:`task_parts`).
    """
    if solution.status != "optimal":
        return []
    from .window import cached, window_end

    problem, a, sizing = solution.problem, solution.analysis, solution.sizing
    parts = []
    if not problem.parameter("spring_rate").fixed and cached(problem, a, sizing) is None:
        parts += [(f"window.{kind}", lambda kind=kind: window_end(problem, a, sizing, kind)) for kind in ("lower", "upper")]
    if problem.duty_cycle is not None:
        from .duty_review import middle_found

        parts.append(("duty_middle", lambda: middle_found(solution)))
    from .plant_review import ideal_found, reviewed

    if reviewed(solution):
        parts.append(("plant_ideal", lambda: ideal_found(solution)))
    return [part for part in parts if part[0] not in skip]


def task_parts(problem) -> list:
    """The parts of :func:`prepare_parts` that read the task alone, not its solution, as
    ``[(name, compute), ...]``: each value that of the part of the same name for an optimal
    solution of ``problem`` itself (so they may be computed beside the solve,
    :func:`codesign.review_fork.early`).  The duty review's middle where the task's trade is
    not the middle's own; the plant review's ideal-model solve of a completed-plant task.
    """
    from . import scenarios
    from .duty_review import MIDDLE_WEIGHTS, middle_of, middle_problem
    from .plant_review import ideal_of

    parts = []
    if (problem.duty_cycle is not None and dict(problem.weights) != dict(MIDDLE_WEIGHTS)
            and middle_problem(problem) is not None):
        parts.append(("duty_middle", lambda: middle_of(problem)))
    if scenarios.is_extended(problem, {p.name: 1.0 for p in problem.parameters}):
        parts.append(("plant_ideal", lambda: ideal_of(problem)))
    return parts


def prepare(solution: Solution, front: ParetoFront | None = None,
            context_front: ParetoFront | None = None, simulation=None, computed: Mapping | None = None) -> Review:
    """Gather what the report shows for ``solution`` (and its fronts, see :func:`fronts`).

    ``computed``: values of :func:`prepare_parts` already computed (elsewhere: a forked child's),
    by name; the others are computed here.
    """
    problem = solution.problem
    computed = dict(computed or {})
    try:
        baseline = analyze(problem) if problem.baseline is not None or not problem.free else None
    except SpecError:
        baseline = None
    responses, curves = {}, {}
    for label, analysis in (("recommended", solution.analysis), ("baseline", baseline)):
        if analysis is not None:
            responses[label] = frequency_response(analysis.design)
            curves[label] = force_speed_curve(analysis.design)
    slope = front.slope() if front is not None else None
    optimal = solution.status == "optimal"
    a = solution.analysis
    binding = tuple(n for n, mm in a.requirements.items() if mm.margin is not None and mm.margin < BINDING_MARGIN) \
        if a is not None else ()
    spring, bore = {}, None
    if a is not None:
        d = a.design
        travel = a.metrics["spring_travel"]
        spring = {"rate": d.spring_rate, "travel_at_stall": travel, "force_at_travel": d.spring_rate * travel}
        bore = 2.0 * math.sqrt(d.piston_area / math.pi)
    window = None
    if optimal:
        if "window.lower" in computed and "window.upper" in computed:
            from .window import assemble, remember

            window = assemble(problem, a, solution.sizing, {k: computed[f"window.{k}"] for k in ("lower", "upper")})
            remember(problem, a, solution.sizing, window)  # what design.json and the report's text read
        else:
            window = spring_window(problem, a, solution.sizing)
    duty = None
    if optimal and problem.duty_cycle is not None:  # issue 15
        from .duty_review import duty_review

        duty = duty_review(solution, window, found=computed.get("duty_middle"))
    return Review(
        solution=solution,
        front=front,
        context_front=context_front,
        baseline=baseline,
        responses=responses,
        force_speed=curves,
        window=window,
        front_slope=slope,
        binding=binding,
        spring=spring,
        bore_diameter=bore,
        checks=_checks(solution) if optimal else (),
        versions=_versions(),
        simulation=simulation,
        simulation_summary=_simulation_summary(simulation),
        provenance=provenance(problem),
        front_ends=front_ends(problem, front) if front is not None else (),
        plant=_plant_review(solution, computed.get("plant_ideal")),
        duty=duty,
    )


@dataclass(frozen=True)
class FrontEnd:
    """One end of a two-objective front and what stops it there.

    ``objective`` the front's first objective and ``value`` its value (SI) at
    the end; ``requirements`` those at margin 1 at the end but not in the
    front's middle (so they, not the trade itself, end it); ``parameters``
    ``(name, "lower" or "upper", value)`` for free parameters at a bound there
    and not in the middle.
    """

    side: str
    objective: str
    value: float
    requirements: tuple[str, ...]
    parameters: tuple[tuple[str, str, float], ...]


def _at_bounds(problem, design) -> set[tuple[str, str]]:
    out = set()
    for p in problem.parameters:
        if not p.fixed and p.name in design:
            if math.isclose(design[p.name], p.lower, rel_tol=1e-5):
                out.add((p.name, "lower"))
            elif math.isclose(design[p.name], p.upper, rel_tol=1e-5):
                out.add((p.name, "upper"))
    return out


def front_ends(problem, front) -> tuple[FrontEnd, ...]:
    """What ends a two-objective front at each end: the requirements (and bounds) binding there
    that do not bind in its middle."""
    if len(front.objectives) != 2 or len(front.points) < 3:
        return ()
    binding = lambda pt: {n for n, m in pt.analysis.requirements.items()
                          if m.margin is not None and m.margin < BINDING_MARGIN}
    middle = front.points[len(front.points) // 2]
    mid_binding, mid_bounds = binding(middle), _at_bounds(problem, middle.design)
    out = []
    for side, pt in (("low", front.points[0]), ("high", front.points[-1])):
        reqs = tuple(sorted(binding(pt) - mid_binding))
        bounds = tuple((n, kind, pt.design[n]) for n, kind in sorted(_at_bounds(problem, pt.design) - mid_bounds))
        out.append(FrontEnd(side, front.objectives[0], pt.values[0], reqs, bounds))
    return tuple(out)


def _plant_review(solution, ideal=None):
    from .plant_review import (
        prepare as plant_prepare,  # issue 13: the completed plant's section
    )

    return plant_prepare(solution, ideal=ideal)


def _simulation_summary(simulation):
    if simulation is None:
        return None
    from .simulate import summary

    return summary(simulation)
