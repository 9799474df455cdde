"""Robust design: one design, every actuator the tolerance box can build.

A task's ``tolerances:`` make a box of plants around each design (each
toleranced parameter between its edges, the software gains ``K``, ``K_i``
exact, see :func:`codesign.scenarios.toleranced_values`).  A point of the box
is a *scenario*, written as box coordinates ``{name: c}``, ``c ∈ [0, 1]``
(0: the low edge).  A problem carrying scenarios (``Problem.scenarios``) is
imposed and evaluated on all of them together by the NLP and by
:mod:`codesign.metrics` (:func:`codesign.scenarios.instances`), so this module
only chooses the scenarios:

* :func:`check` — the dense check of the box: every vertex (up to
  :data:`MAX_VERTEX_PARAMS` toleranced parameters) and uniform interior
  samples, each evaluated by :mod:`codesign.metrics`: per requirement the
  worst margin and the scenario that attains it, and the yield (fraction of
  sampled actuators meeting every requirement) with its Clopper–Pearson
  interval;
* :func:`solve` — ``worst_case``: start from the nominal plant and, per
  requirement, the vertex of its worst direction (signs of one-sided
  differences), solve the leximin on the scenarios' worst margins, check the
  box densely, add the worst scenario of each requirement that the check finds
  below the scenarios' worst, re-solve, until none is; ``yield``: the
  requirements imposed on sampled actuators, their count from the scenario
  approach's bound for the target and a stated confidence
  (:mod:`codesign.robust_yield`).
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from types import MappingProxyType

import numpy as np

from . import scenarios
from .metrics import Design, evaluate
from .spec import Problem

__all__ = [
    "MAX_VERTEX_PARAMS",
    "BoxCheck",
    "RobustReport",
    "box_points",
    "check",
    "clopper_pearson",
    "described",
    "format_scenario",
    "margins_at",
    "margins_at_many",
    "margins_each",
    "report",
    "solve",
]

#: Up to this many toleranced parameters every vertex is checked; beyond, 64 random vertices.
MAX_VERTEX_PARAMS = 6
#: Interior samples of the dense check.
CHECK_SAMPLES = 2000
#: The confidence of the stated yield intervals.
CONFIDENCE = 0.95
_ROUNDS = 8
_TOL = 1e-3  # relative: a box margin this far below the scenarios' worst adds a scenario


def box_points(problem: Problem, samples: int = CHECK_SAMPLES, seed: int = 0, vertices: bool = True) -> np.ndarray:
    """Box coordinates (rows, one column per tolerance): the vertices, then uniform interior samples."""
    n = len(problem.tolerances)
    rng = np.random.default_rng(seed)
    rows = []
    if vertices:
        if n <= MAX_VERTEX_PARAMS:
            rows.append(np.array(list(itertools.product((0.0, 1.0), repeat=n)), dtype=float).reshape(-1, n))
        else:
            rows.append(rng.integers(0, 2, size=(64, n)).astype(float))
    rows.append(rng.random((samples, n)))
    return np.vstack(rows)


def _coords(problem: Problem, row) -> dict:
    return {t.name: float(c) for t, c in zip(problem.tolerances, row)}


def margins_at(problem: Problem, values: Mapping[str, float], points: np.ndarray) -> np.ndarray:
    """Margins (rows: points, columns: requirements) of a design on each scenario, by :mod:`codesign.metrics`.

    A margin the metrics cannot give (an unstable loop) counts as 0.  In the paper's model every point is
    analysed at once (:func:`codesign.robust_batch.margins`, the same figures to the last bit); otherwise
    one point at a time (:func:`margins_each`).
    """
    from .robust_batch import margins as batched

    design = Design.from_mapping(values)
    base = replace(problem, scenarios=())
    # The paper's model: every point at once, the same arithmetic on arrays (codesign.robust_batch).
    fast = batched(base, design.to_dict(), points)
    return fast if fast is not None else margins_each(problem, values, points)


def margins_at_many(problem: Problem, designs, points: np.ndarray) -> list[np.ndarray]:
    """:func:`margins_at` of each of several designs at the same points: in the paper's model all their
    plants at once (:func:`codesign.robust_batch.margins_many`, each design's figures to the last bit)."""
    from .robust_batch import margins_many

    base = replace(problem, scenarios=())
    fast = margins_many(base, [Design.from_mapping(v).to_dict() for v in designs], points)
    return fast if fast is not None else [margins_at(problem, v, points) for v in designs]


def margins_each(problem: Problem, values: Mapping[str, float], points: np.ndarray) -> np.ndarray:
    """:func:`margins_at` one point at a time, each by :func:`codesign.metrics.evaluate`."""
    design = Design.from_mapping(values)
    base = replace(problem, scenarios=())
    # The paper's model has one instance per scenario: its plant evaluated directly (the same figures).
    direct = not scenarios.is_extended(base, design.to_dict())
    out = np.zeros((len(points), len(problem.requirements)))
    for i, row in enumerate(points):
        coords = _coords(problem, row)
        if direct:
            analysis = evaluate(base, Design.from_mapping(scenarios.toleranced_values(base, values, coords)))
        else:
            analysis = evaluate(replace(base, scenarios=(coords,)), design)
        out[i] = [m.margin if m.margin is not None else 0.0 for m in analysis.requirements.values()]
    return out


def format_scenario(scenario: Mapping[str, float]) -> str:
    """``spring_rate 900 kN/m, …``: a scenario's SI values in the project's units (a valve's time constant
    with its bandwidth in Hz, since tolerances are often written on the bandwidth)."""
    import math

    from .spec import DESIGN_KEYS
    from .units import format_quantity

    parts = []
    for key, v in scenario.items():
        shown = format_quantity(v, DESIGN_KEYS[key]) if key in DESIGN_KEYS else f"{v:.4g}"
        if key == "valve_time_constant" and v > 0.0:
            shown += f" ({1.0 / (2.0 * math.pi * v):.4g} Hz)"
        parts.append(f"{key} {shown}")
    return ", ".join(parts)


def clopper_pearson(k: int, n: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Exact two-sided binomial interval of a proportion ``k/n`` at ``confidence``.

    The ends are quantiles of beta distributions, taken as the inverse regularised incomplete beta
    function (:func:`scipy.special.betaincinv`, what ``scipy.stats.beta.ppf`` returns: the same
    numbers, ``tests/test_robust_interval.py``): importing ``scipy.stats`` for them was 0.3–0.4 s of
    CPU of every toleranced solve, and nothing else of a solve imports it.
    """
    from scipy.special import betaincinv

    alpha = 1.0 - confidence
    lo = 0.0 if k == 0 else float(betaincinv(k, n - k + 1, alpha / 2.0))
    hi = 1.0 if k == n else float(betaincinv(k + 1, n - k, 1.0 - alpha / 2.0))
    return lo, hi


@dataclass(frozen=True)
class BoxCheck:
    """A design checked over the tolerance box.

    Attributes
    ----------
    worst : Mapping[str, tuple[float, dict]]
        Per requirement: the worst margin over the checked points and its scenario (SI values of the
        toleranced parameters).
    worst_coords : Mapping[str, dict]
        The same scenarios as box coordinates.
    yield_ : float
        Fraction of the interior samples meeting every requirement.
    samples : int
    interval : tuple of float
        Clopper–Pearson interval of the yield at :data:`CONFIDENCE`.
    spread : numpy.ndarray
        Margins at the interior samples (for a figure of their spread).
    values : Mapping[str, float]
        The design checked (nominal values, SI).
    """

    worst: Mapping[str, tuple]
    worst_coords: Mapping[str, dict]
    yield_: float
    samples: int
    interval: tuple[float, float]
    spread: np.ndarray
    values: Mapping[str, float]


def check(problem: Problem, values: Mapping[str, float], samples: int = CHECK_SAMPLES, seed: int = 0) -> BoxCheck:
    """The dense check of a design over the box (vertices and ``samples`` interior points)."""
    base = replace(problem, scenarios=())
    pts = box_points(base, samples, seed)
    m = margins_at(base, values, pts)
    n_vert = len(pts) - samples
    worst, coords = {}, {}
    for j, r in enumerate(base.requirements):
        k = int(np.argmin(m[:, j]))
        c = _coords(base, pts[k])
        coords[r.name] = c
        scen = {t.name: float(t.value(values[t.name], c[t.name])) for t in base.tolerances}
        worst[r.name] = (float(m[k, j]), scen)
    interior = m[n_vert:]
    ok = int(np.sum(np.all(interior >= 1.0, axis=1)))
    return BoxCheck(MappingProxyType(worst), MappingProxyType(coords), ok / samples, samples,
                    clopper_pearson(ok, samples), interior, MappingProxyType(dict(values)))


@dataclass(frozen=True)
class RobustReport:
    """What the tolerance box does to a design and to the nominal-optimal design (``nominal`` may be None)."""

    method: str
    design: BoxCheck
    nominal: BoxCheck | None
    scenarios: int = 1
    #: The nominal-optimal design's margins on the nominal plant, by requirement (for the price of robustness).
    nominal_margins: Mapping[str, float] = field(default_factory=lambda: MappingProxyType({}))
    #: False when the cutting planes stopped (after their last round) with a point of the box still worse.
    converged: bool = True
    #: ``yield``: the scenario program solved (:class:`codesign.robust_yield.ScenarioProgram`).
    program: object | None = None
    #: The box coordinates of the scenarios the final NLP imposed (to reuse for fronts, sweeps, catalogs).
    coords: tuple = ()
    #: The design's own margins on the nominal plant (no tolerance applied), by requirement.
    plant_nominal: Mapping[str, float | None] = field(default_factory=lambda: MappingProxyType({}))

    def to_json(self) -> dict:
        out = {"method": self.method,
               "worst_case": {name: {"margin": m, "scenario": s} for name, (m, s) in self.design.worst.items()},
               "yield": {"design": self.design.yield_,
                         "nominal_design": self.nominal.yield_ if self.nominal is not None else None,
                         "samples": self.design.samples, "confidence": CONFIDENCE,
                         "interval": list(self.design.interval)},
               "scenarios": self.scenarios, "converged": self.converged}
        if self.plant_nominal:
            out["design_nominal_plant_margins"] = dict(self.plant_nominal)
        if self.nominal is not None:
            out["nominal_worst_case"] = {name: {"margin": m, "scenario": s}
                                         for name, (m, s) in self.nominal.worst.items()}
        if self.program is not None:
            out["yield"]["scenario_program"] = self.program.to_json()
        if self.nominal_margins:
            out["nominal_design_nominal_margins"] = dict(self.nominal_margins)
        out["labels"] = {"metrics": "the design on the nominal plant (no tolerance applied)",
                         "requirements": f"achieved and margin: {self.achieved_label()}",
                         "directions": "per requirement, the imposed scenario attaining its worst margin"}
        return out

    def achieved_label(self) -> str:
        """What a robust solution's "achieved" values and margins are (its requirements' worst over scenarios)."""
        if self.method == "yield" and self.program is not None:
            # the active samples were imposed, the rest checked at or above them
            return (f"worst of the {self.program.samples} sampled actuators" if self.program.converged else
                    f"worst of the {self.scenarios} imposed sampled actuators")
        return "worst case over the tolerance box" if self.converged else "worst of the imposed scenarios"

    def lines(self) -> list[str]:
        """Terminal lines: worst-case margins and yields, design and nominal side by side."""
        head = "tolerances: worst case over the box" + (" (nominal-optimal design alongside)" if self.nominal else "")
        if not self.converged:
            head += f" — cutting planes stopped after {_ROUNDS} rounds with a box point still worse"
        out = [head, "  margins: 'worst' the design's worst over the box, 'nominal plant' the design's on the "
                     "untoleranced plant" + (", 'nominal-opt.' the nominal-optimal design's worst over the box"
                                             if self.nominal else ""),
               f"  {'requirement':<24}{'worst':>8}{'nominal plant':>15}"
               + (f"{'nominal-opt.':>14}" if self.nominal else "") + "  worst scenario (design)"]
        for name, (m, s) in self.design.worst.items():
            at = self.plant_nominal.get(name)
            plant = f"{at:>15.3f}" if at is not None else f"{'—':>15}"
            nom = f"{self.nominal.worst[name][0]:>14.3f}" if self.nominal else ""
            out.append(f"  {name:<24}{m:>8.3f}{plant}{nom}  {format_scenario(s)}")
        lo, hi = self.design.interval
        ny = f", nominal-optimal design {self.nominal.yield_:.1%}" if self.nominal else ""
        out.append(f"  yield {self.design.yield_:.1%} ({CONFIDENCE:.0%} interval {lo:.1%}–{hi:.1%}, "
                   f"{self.design.samples} samples){ny}")
        if self.program is not None:
            p = self.program
            out.append(f"  chance constraint by scenarios: every requirement on {p.samples} sampled actuators "
                       f"(d = {p.dimension}): yield ≥ {1 - p.epsilon:.4g} with confidence {p.confidence:.0%}"
                       + ("" if p.converged else " — constraint generation stopped with a sample still below"))
        return out


def report(problem: Problem, values: Mapping[str, float], nominal_values: Mapping[str, float] | None = None,
           n_scenarios: int = 1, on_plant=None) -> RobustReport:
    """The :class:`RobustReport` of a design (and of the nominal-optimal one), on fresh samples;
    ``on_plant``: the design's analysis on the nominal plant, when the caller has it."""
    settings = problem.robust
    samples = settings.samples if settings else CHECK_SAMPLES
    seed = (settings.seed if settings else 0) + 1  # fresh samples, not those the design was checked on
    nominal = check(problem, nominal_values, samples, seed) if nominal_values is not None else None
    if on_plant is None:
        on_plant = evaluate(replace(problem, scenarios=()), Design.from_mapping(values))
    plant = on_plant.requirements
    return RobustReport(settings.method if settings else "worst_case", check(problem, values, samples, seed),
                        nominal, n_scenarios,
                        plant_nominal=MappingProxyType({n: m.margin for n, m in plant.items()}))


def _start(problem: Problem, values) -> list[dict]:
    """Nominal, and per requirement the vertex of its worst direction (one-sided difference signs)."""
    tols = problem.tolerances
    mid = np.full(len(tols), 0.5)
    pts = [mid]
    for i in range(len(tols)):
        for c in (0.0, 1.0):
            p = mid.copy()
            p[i] = c
            pts.append(p)
    m = margins_at(problem, values, np.array(pts))
    scen = [{t.name: 0.5 for t in tols}]  # the nominal plant (relative tolerances: 0.5 is not exactly 1)
    scen[0] = {t.name: _nominal_coord(t) for t in tols}
    for j in range(len(problem.requirements)):
        vertex = {t.name: (0.0 if m[1 + 2 * i, j] <= m[2 + 2 * i, j] else 1.0) for i, t in enumerate(tols)}
        if vertex not in scen:
            scen.append(vertex)
    return scen


def _nominal_coord(t) -> float:
    if not t.relative or t.upper == t.lower:
        return 0.5
    return min(max((1.0 - t.lower) / (t.upper - t.lower), 0.0), 1.0)


def _preload() -> None:
    """Import what the box checks import on first use, before the nominal solve (issue 17).

    :func:`clopper_pearson` imports :mod:`scipy.special` (0.2–0.25 s of CPU).  Where cvxpy is imported
    here it came with cvxpy; with the GPs in a sizing child (:mod:`codesign.sizing_child`) the first
    check after the solve imported it, on the command's critical path.  Imported now, it runs while the
    nominal solve would wait for the child's first GP (its import of cvxpy); it is imported either way.
    """
    import scipy.special  # noqa: F401


def _worst_case(problem: Problem, solve_fn, seed: int, nominal=None, start=None, ahead: bool = False):
    """The cutting-plane loop of ``worst_case`` (module docstring), from ``start`` scenarios if given;
    ``ahead``: see :func:`solve`.

    Returns (solution, nominal solution, scenarios, converged)."""
    from .parallel import meanwhile

    if nominal is None:
        _preload()
    nominal = nominal if nominal is not None else solve_fn(replace(problem, scenarios=()))
    if nominal.status != "optimal":
        return nominal, nominal, (), True
    scen = [dict(c) for c in start] if start else _start(problem, nominal.analysis.design.to_dict())
    for k in range(_ROUNDS):
        # The report's front solver on this round's scenarios, built while its multi-start's children
        # take their first runs: the last round's is the one the report takes (a round that adds
        # scenarios leaves its build unused, in the structure cache).
        with meanwhile(*([_front_build(problem, tuple(scen))] if ahead else [])):
            sol = solve_fn(replace(problem, scenarios=tuple(scen)))
        if sol.status != "optimal":
            return sol, nominal, tuple(scen), True
        values = sol.analysis.design.to_dict()
        box = check(problem, values, CHECK_SAMPLES, seed + 100 + k)
        added = False
        for r in problem.requirements:
            at_scen = sol.analysis.requirements[r.name].margin
            if box.worst[r.name][0] < at_scen * (1.0 - _TOL) or box.worst[r.name][0] < 1.0:
                c = dict(box.worst_coords[r.name])
                if c not in scen:
                    scen.append(c)
                    added = True
        if not added:
            return sol, nominal, tuple(scen), True
    return sol, nominal, tuple(scen), False


def _front_build(problem: Problem, scen):
    """The build of the report's robust front solver on ``scen`` (:func:`codesign.robust_front._prebuild`)."""
    def build():
        from .robust_front import _prebuild

        _prebuild(problem, scen)

    return build


def solve(problem: Problem, *, seed: int | None = None, start=None, ahead: bool = False):
    """A robust design of a task with tolerances (``robust.method``), see the module docstring.

    ``start``: box coordinates of scenarios to begin the cutting planes from (``worst_case``; those of a
    related task's solve, say), instead of the nominal plant and each requirement's worst vertex.
    ``ahead``: a report follows; its front's solver is built while the solve waits
    (:func:`codesign.parallel.meanwhile`, ``worst_case`` only): the same solver, built earlier.

    Returns
    -------
    codesign.optimize.Solution
        Its ``analysis`` is the worst over the final scenarios; ``robust`` holds the
        :class:`RobustReport` (the design and the nominal-optimal design on fresh samples).
    """
    from .optimize import solve as solve_nominal

    settings = problem.robust
    seed = settings.seed if seed is None else seed
    program = None
    if settings.method == "worst_case":
        sol, nominal, scen, converged = _worst_case(problem, solve_nominal, seed, start=start, ahead=ahead)
    else:
        from .robust_yield import solve_yield

        nominal = solve_nominal(replace(problem, scenarios=()))
        if nominal.status != "optimal":
            return replace(nominal, problem=problem)
        sol, scen, program = solve_yield(problem, solve_nominal, seed, nominal)
        converged = program.converged
    if sol.status != "optimal":
        return replace(sol, problem=problem)
    # The design on the nominal plant, once: the report's margins and the described metrics.
    on_plant = evaluate(replace(problem, scenarios=()), sol.analysis.design)
    rep = report(problem, sol.analysis.design.to_dict(),
                 nominal.analysis.design.to_dict() if nominal.status == "optimal" else None, len(scen), on_plant)
    rep = replace(rep, program=program, coords=tuple(scen))
    if nominal.status == "optimal":
        rep = replace(rep, converged=converged, nominal_margins=MappingProxyType(
            {n: m.margin for n, m in nominal.analysis.requirements.items() if m.margin is not None}))
    return replace(sol, problem=problem, robust=rep, analysis=described(problem, sol.analysis, scen, on_plant))


def described(problem: Problem, analysis, coords, on_plant):
    """A robust solution's analysis as users read it: ``metrics`` the design's on the nominal plant (a
    ``yield`` design's first imposed scenario is a random sample, not the nominal plant), margins kept
    (the worst over the imposed scenarios), each requirement's worst scenario named by its values;
    ``on_plant``: the design's analysis on that nominal plant."""
    values = analysis.design.to_dict()
    metrics = on_plant.metrics
    directions = {}
    for name, inst in analysis.directions.items():
        parts = inst.split(" ", 2)  # "scenario k" or "scenario k extend"
        if parts[0] != "scenario" or len(parts) < 2 or not parts[1].isdigit() or int(parts[1]) >= len(coords):
            directions[name] = inst
            continue
        c = coords[int(parts[1])]
        scen = {t.name: float(t.value(values[t.name], c[t.name])) for t in problem.tolerances}
        directions[name] = format_scenario(scen) + (f" ({parts[2]})" if len(parts) > 2 else "")
    return replace(analysis, metrics=metrics, directions=MappingProxyType(directions))
