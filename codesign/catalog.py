"""Real parts: choose springs (several in parallel) and a servo valve from catalogs.

A spring catalog lists parts by ``rate`` and ``max_travel``; ``n`` identical
springs in parallel (``n ≤ max_in_parallel``) give the rate ``n × rate`` and,
all deflecting together, must hold the stall force within the part's travel.
A valve catalog lists ``rated_flow`` at ``rated_pressure_drop``, ``bandwidth``
and optionally ``rated_current``; at the task's supply pressure the no-load
flow is ``rated_flow √(P_s / rated_pressure_drop)``.

Every combination is either skipped for a stated reason or solved in full (the
leximin NLP with every other free parameter re-optimised).  Most reasons are
certain: its rate lies outside the GP's global window of spring rates for the
static requirements, the part's travel cannot hold the stall force even at the
smallest piston, another combination has the same rate with more travel, or the
GP's global bound on its first leximin level is below the chosen combination's.
One is local (issue 17: a full solve costs some ten NLP runs, and the GP's bound
knows nothing of the dynamic requirements): its first leximin stage, run from its
GP start and from the chosen design (:mod:`codesign.catalog_screen`), falls short
of the chosen combination's first level by more than
:data:`~codesign.catalog_screen.SCREEN_MARGIN`.  The combinations are solved in
the order of that screen, the likely winner first.  The best combination is the
one whose sorted weighted log-margins are lexicographically largest.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from .catalog_screen import SCREEN_MARGIN, first_stage, screen_level
from .errors import SpecErrors, no_value, printable
from .nlp import CoDesignNLP
from .optimize import Solution, SolveError, solve
from .parallel import meanwhile
from .sizing import SizingError, size
from .sizing_child import later, later_each
from .spec import Parameter, Problem, Requirement, SpecError, read_yaml
from .units import QuantityError, format_quantity, parse_in_span

__all__ = ["SpringPart", "ValvePart", "Candidate", "Outcome", "PartsChoice", "load_springs", "load_valves",
           "load_catalogs", "choose_parts", "better", "shortfall"]


@dataclass(frozen=True)
class SpringPart:
    """One catalog spring (SI): ``rate`` N/m, ``max_travel`` m; the rest for the report."""

    part: str
    rate: float
    max_travel: float
    outer_diameter: float | None = None
    free_length: float | None = None
    mass: float | None = None
    standard: str | None = None


@dataclass(frozen=True)
class ValvePart:
    """One catalog servo valve (SI): flow m³/s at a pressure drop Pa, bandwidth rad/s, current A."""

    part: str
    rated_flow: float
    rated_pressure_drop: float
    bandwidth: float
    rated_current: float | None = None

    def no_load_flow(self, supply_pressure: float) -> float:
        """Flow with the whole supply pressure across the valve (the model's ``Q_o``)."""
        return self.rated_flow * math.sqrt(supply_pressure / self.rated_pressure_drop)


@dataclass(frozen=True)
class Candidate:
    """A combination: ``count`` × ``spring`` in parallel (or the task's spring) and a valve (or the task's)."""

    spring: SpringPart | None
    count: int
    valve: ValvePart | None

    @property
    def rate(self) -> float | None:
        return None if self.spring is None else self.count * self.spring.rate

    def label(self) -> str:
        parts = []
        if self.spring is not None:
            parts.append(f"{self.count} × {self.spring.part}")
        if self.valve is not None:
            parts.append(self.valve.part)
        return " + ".join(parts)


@dataclass(frozen=True)
class Outcome:
    """A combination's fate: ``skipped`` with a reason, solved (``solution``), or ``failed``.

    ``failed`` marks a combination whose solve raised (the solver's or the GP's
    error, kept in ``reason``): the search goes on without it.
    """

    candidate: Candidate
    solution: Solution | None
    reason: str | None = None
    failed: bool = False
    #: The first leximin level the local screen reached, for a combination skipped by it (else None).
    screen: float | None = None

    @property
    def status(self) -> str:
        """``optimal``, ``infeasible``, ``skipped`` or ``failed``."""
        if self.failed:
            return "failed"
        return self.solution.status if self.solution is not None else "skipped"

    @property
    def feasible(self) -> bool:
        return self.solution is not None and self.solution.status == "optimal"


@dataclass(frozen=True)
class PartsChoice:
    """The result of the catalog search.

    Attributes
    ----------
    best : Outcome or None
        The chosen combination (None when none is feasible).
    outcomes : tuple of Outcome
        Every combination: solved ones best first, then the infeasible, the failed, the skipped.
    continuous : Solution
        The optimum with the catalog's quantities free, for comparison.
    closest : Outcome or None
        With no feasible combination: the solved one nearest to feasible.
    """

    best: Outcome | None
    outcomes: tuple[Outcome, ...]
    continuous: Solution
    closest: Outcome | None = None

    def catalog_json(self) -> dict:
        """Every combination's fate, and the continuous optimum, for design.json."""
        rows = []
        for o in self.outcomes:
            row = {"combination": o.candidate.label(), "rate": o.candidate.rate}
            row["status"] = o.status
            if o.feasible:
                row["leximin"] = list(o.solution.leximin)
            if o.solution is None:
                row["reason"] = o.reason
            if o.screen is not None:
                row["screened_first_level"] = o.screen
            rows.append(row)
        return {"combinations": rows, "continuous": {"leximin": list(self.continuous.leximin),
                                                    "design": self.continuous.analysis.design.to_dict()
                                                    if self.continuous.analysis else None}}

    def solution(self) -> Solution:
        """The chosen combination's solution, or an infeasible answer naming the closest."""
        from .optimize import Infeasibility

        if self.best is not None:
            return replace(self.best.solution, parts=self)
        if self.closest is not None:
            lacking = [n for n, m in self.closest.solution.analysis.requirements.items() if not m.met] \
                if self.closest.solution.analysis else []
            note = (f"no catalog combination meets every requirement; the closest, {self.closest.candidate.label()}, "
                    f"lacks {shortfall(self.closest)}")
            base = self.closest.solution
            diag = base.infeasibility
            if diag is not None:
                inf = replace(diag, conflicting=tuple(dict.fromkeys(tuple(diag.conflicting) + tuple(lacking))),
                              note=note)
            else:
                inf = Infeasibility((), (), tuple(lacking), False, note)
            return replace(base, infeasibility=inf, parts=self)
        # Every combination skipped: the closest is the one whose rate is nearest (in log)
        # to the continuous optimum's spring; say what it lacks.
        target = self.continuous.analysis.design.spring_rate if self.continuous.analysis else None
        skipped = [o for o in self.outcomes if o.reason]
        if target and any(o.candidate.rate for o in skipped):
            near = min((o for o in skipped if o.candidate.rate),
                       key=lambda o: abs(math.log(o.candidate.rate / target)))
        else:
            near = skipped[0] if skipped else None
        nearest = f"; the closest, {near.candidate.label()}: {near.reason}" if near else ""
        if self.continuous.status != "optimal" and self.continuous.infeasibility is not None:
            # Infeasible with every part value free: no combination can help, and the continuous task's
            # own diagnosis (its conflict, its changes, its closest design) is the answer to act on.
            note = ("no catalog combination meets every requirement, nor does any design with free part values "
                    "(the task without its catalog)" + nearest)
            return replace(self.continuous, infeasibility=replace(self.continuous.infeasibility, note=note), parts=self)
        note = "no catalog combination meets every requirement" + nearest
        inf = Infeasibility((), (), ("catalog",), True, note)
        return replace(self.continuous, status="infeasible", analysis=None, infeasibility=inf, parts=self)

    def parts_json(self) -> dict:
        """The ``spring`` and ``valve`` objects of design.json."""
        if self.best is None:
            return {}
        c = self.best.candidate
        out = {}
        if c.spring is not None:
            out["spring"] = {"part": c.spring.part, "count": c.count, "rate": c.rate,
                             "rate_each": c.spring.rate, "max_travel": c.spring.max_travel,
                             "standard": c.spring.standard}
        if c.valve is not None:
            out["valve"] = {"part": c.valve.part, "rated_flow": c.valve.rated_flow,
                            "rated_pressure_drop": c.valve.rated_pressure_drop, "bandwidth": c.valve.bandwidth,
                            "rated_current": c.valve.rated_current}
        return out


# ---------------------------------------------------------------------------
# Catalog files.
# ---------------------------------------------------------------------------

_SPRING_FIELDS = {"part": None, "rate": "stiffness", "max_travel": "length", "outer_diameter": "length",
                  "free_length": "length", "mass": "mass", "standard": None}
_SPRING_REQUIRED = ("part", "rate", "max_travel")
_VALVE_FIELDS = {"part": None, "rated_flow": "flow", "rated_pressure_drop": "pressure", "bandwidth": "frequency",
                 "rated_current": "current"}
_VALVE_REQUIRED = ("part", "rated_flow", "rated_pressure_drop", "bandwidth")


def _read_list(path: Path, key: str) -> tuple[list, list[tuple[str, str]], str | None]:
    """The entries under ``key``, the file's own key errors, and its ``standard``."""
    source = str(path)
    data = read_yaml(path)
    if not isinstance(data, dict) or not isinstance(data.get(key), list) or not data[key]:
        raise SpecError(source, [(key, f"expected a non-empty list of parts under '{key}'")])
    extra = sorted(set(map(str, data)) - {key, "name", "note", "standard"})
    errors = [(k, f"unknown key (expected {key}, name, note, standard)") for k in extra]
    errors += [(k, no_value(True)) for k in ("name", "note", "standard") if k in data and data[k] is None]
    standard = data.get("standard")
    return data[key], errors, (str(standard) if standard is not None else None)


def _parse_parts(path: Path, key: str, fields: dict, required: tuple, cls):
    entries, errors, default_standard = _read_list(path, key)
    parts, names = [], set()
    for i, entry in enumerate(entries):
        where = f"{key}[{i}]"
        if not isinstance(entry, dict):
            errors.append((where, "expected a mapping"))
            continue
        for k in sorted(set(map(str, entry)) - set(fields)):
            errors.append((f"{where}.{k}", f"unknown key (expected one of: {', '.join(fields)})"))
        values: dict[str, Any] = {}
        for name, dim in fields.items():
            raw = entry.get(name)
            if raw is None and name in entry:  # written without a value: said, not read as absent
                errors.append((f"{where}.{name}", no_value(name not in required)))
                continue
            if raw is None:
                if name in required:
                    errors.append((f"{where}.{name}", "missing (required)"))
                continue
            if dim is None:
                if printable(str(raw)) != str(raw):  # part names are printed as they are
                    errors.append((f"{where}.{name}", f"expected one line without control characters, got '{raw}'"))
                values[name] = str(raw)
                continue
            try:
                value = parse_in_span(raw, dim)  # units required, finite, within the dimension's span
            except QuantityError as exc:
                errors.append((f"{where}.{name}", str(exc)))
                continue
            values[name] = value
        if "part" in values:
            if values["part"] in names:
                errors.append((f"{where}.part", f"duplicate part '{values['part']}'"))
            names.add(values["part"])
        if not any(p[0].startswith(where) for p in errors):
            if cls is SpringPart and "standard" not in values and default_standard:
                values["standard"] = default_standard
            parts.append(cls(**values))
    if errors:
        raise SpecError(str(path), errors)
    return tuple(parts)


def load_springs(path: str | Path) -> tuple[SpringPart, ...]:
    """Read a spring catalog (``springs: [{part, rate, max_travel, …}]``)."""
    return _parse_parts(Path(path), "springs", _SPRING_FIELDS, _SPRING_REQUIRED, SpringPart)


def load_valves(path: str | Path) -> tuple[ValvePart, ...]:
    """Read a valve catalog (``valves: [{part, rated_flow, rated_pressure_drop, bandwidth, …}]``)."""
    return _parse_parts(Path(path), "valves", _VALVE_FIELDS, _VALVE_REQUIRED, ValvePart)


def load_catalogs(problem: Problem) -> tuple[tuple[SpringPart, ...] | None, tuple[ValvePart, ...] | None]:
    """The task's spring and valve catalogs (None where it names none)."""
    cat = problem.catalog or {}
    found, errors = {"springs": None, "valves": None}, []
    for key, load in (("springs", load_springs), ("valves", load_valves)):
        if cat.get(key):
            try:
                found[key] = load(cat[key])
            except SpecError as exc:  # read the other file too: every file's errors in one run
                errors.append(exc)
    if errors:
        raise errors[0] if len(errors) == 1 else SpecErrors(errors)
    return found["springs"], found["valves"]


# ---------------------------------------------------------------------------
# The search.
# ---------------------------------------------------------------------------


def better(a: Solution, b: Solution, tol: float = 1e-6) -> bool:
    """Whether ``a``'s sorted weighted log-margins are lexicographically larger than ``b``'s."""
    for x, y in zip(a.leximin, b.leximin):
        if x > y + tol:
            return True
        if x < y - tol:
            return False
    return False


def _fixed(p: Parameter, value: float, text: str) -> Parameter:
    return replace(p, lower=value, upper=value, text=text)


def _variant(problem: Problem, c: Candidate) -> Problem:
    params = []
    for p in problem.parameters:
        if p.name == "spring_rate" and c.spring is not None:
            params.append(_fixed(p, c.rate, f"{c.count} × {c.spring.part}"))
        elif p.name == "valve_rated_flow" and c.valve is not None:
            params.append(_fixed(p, c.valve.no_load_flow(problem.parameter("supply_pressure").value), c.valve.part))
        elif p.name == "valve_time_constant" and c.valve is not None:
            params.append(_fixed(p, 1.0 / c.valve.bandwidth, c.valve.part))
        else:
            params.append(p)
    reqs = list(problem.requirements)
    if c.spring is not None:
        travel = c.spring.max_travel
        own = problem.requirement("spring_travel")
        if own is None or own.required > travel:
            part_req = Requirement("spring_travel", "spring_travel", "max", travel, "length",
                                   f"{format_quantity(travel, 'length')} ({c.spring.part} max travel)", "mm")
            reqs = [r for r in reqs if r.name != "spring_travel"]
            # before the defaults, where a written requirement stands
            at = next((i for i, r in enumerate(reqs) if r.default), len(reqs))
            reqs.insert(at, part_req)
    current = c.valve.rated_current if c.valve is not None and c.valve.rated_current else problem.valve_rated_current
    return replace(problem, parameters=tuple(params), requirements=tuple(reqs), valve_rated_current=current)


def _skip_reason(problem: Problem, c: Candidate, window, area_min: float, supply: float) -> str | None:
    if c.spring is None:
        return None
    lo, hi = window
    if c.rate < lo * (1 - 1e-9):
        return (f"rate {c.count} × {format_quantity(c.spring.rate, 'stiffness')} = "
                f"{format_quantity(c.rate, 'stiffness')} is below the static window's "
                f"{format_quantity(lo, 'stiffness')} (the large-force bandwidth floor or the travel)")
    if c.rate > hi * (1 + 1e-9):
        return (f"rate {format_quantity(c.rate, 'stiffness')} is above the static window's "
                f"{format_quantity(hi, 'stiffness')} (the force resolution cap)")
    force = problem.requirement("force")
    stall_min = max(supply * area_min, force.required if force else 0.0)
    travel = stall_min / c.rate
    if travel > c.spring.max_travel * (1 + 1e-9):
        return (f"even the smallest stall force ({format_quantity(stall_min, 'force')}) deflects the springs "
                f"{format_quantity(travel, 'length')}, beyond the part's {format_quantity(c.spring.max_travel, 'length')}")
    return None


def choose_parts(problem: Problem, springs=None, valves=None, max_in_parallel: int | None = None,
                 progress=None) -> PartsChoice:
    """The best combination of catalog parts for ``problem`` (see the module docstring).

    Parameters
    ----------
    problem : Problem
        Its ``catalog`` gives the files unless ``springs``/``valves`` are passed.
    springs, valves : sequence, optional
    max_in_parallel : int, optional
    progress : callable, optional
        ``(done, total)`` after each combination solved.

    Raises
    ------
    SpecError
        A catalog file is not valid, or a valve catalog with a free supply pressure.
    """
    cat = problem.catalog or {}
    file_springs, file_valves = load_catalogs(problem)
    springs = file_springs if springs is None else springs
    valves = file_valves if valves is None else valves
    n_max = max_in_parallel or cat.get("max_in_parallel") or 1
    if valves and not problem.parameter("supply_pressure").fixed:
        raise SpecError(problem.source, [("catalog.valves", "needs a fixed design.supply_pressure "
                                                            "(a valve's no-load flow depends on it)")])
    spring_options = [(s, n) for s in springs for n in range(1, n_max + 1)] if springs else [(None, 1)]
    valve_options = list(valves) if valves else [None]
    candidates = [Candidate(s, n, v) for s, n in spring_options for v in valve_options]
    # The GPs first, the continuous solve after them: every GP below depends on the task and the
    # catalogs alone (the skips on the continuous GP's windows, not on its NLP), so the sizing child
    # solves them all while this process solves the continuous task's NLP, instead of this process
    # waiting for them afterwards.  The continuous GP, then one GP per valve (not per combination
    # with it: the window depends on the valve's flow), each in one request; the NLP is built while
    # the child answers (codesign.parallel.meanwhile), as solve builds it beside its own GP.
    read = later(problem)
    valves_met = list(dict.fromkeys(c.valve for c in candidates if c.valve is not None))
    read_valves = later_each([_variant(problem, Candidate(None, 1, v)) for v in valves_met], start=False)
    with meanwhile(lambda: CoDesignNLP(problem)):
        sizing = read()
    by_valve = dict(zip(valves_met, read_valves()))
    area_min = sizing.windows["piston_area"][0]
    supply_lo = problem.parameter("supply_pressure").lower
    outcomes, to_solve = [], []
    for c in candidates:
        reason = None
        if c.valve is None:
            reason = _skip_reason(problem, c, sizing.windows["spring_rate"], area_min, supply_lo)
        else:
            vs = by_valve[c.valve]
            if not vs.feasible:
                reason = "with this valve the static requirements cannot be met at any spring rate"
            else:
                reason = _skip_reason(problem, c, vs.windows["spring_rate"], vs.windows["piston_area"][0], supply_lo)
        if reason:
            outcomes.append(Outcome(c, None, reason))
        else:
            to_solve.append(c)
    # Same valve and same rate: only the travel differs, and more travel is a looser
    # constraint, so the combination with the most travel (then the fewest springs) dominates.
    keep: dict = {}
    for c in to_solve:
        key = (c.valve.part if c.valve else None, round(c.rate, 6) if c.rate else None)
        rival = keep.get(key)
        rank = (c.spring.max_travel if c.spring else 0.0, -c.count)
        if rival is None or rank > (rival.spring.max_travel if rival.spring else 0.0, -rival.count):
            if rival is not None:
                outcomes.append(Outcome(rival, None, f"dominated by {c.label()}: the same rate with more travel"))
            keep[key] = c
        else:
            outcomes.append(Outcome(c, None, f"dominated by {rival.label()}: the same rate with more travel"))
    # Branch and bound: a combination's first leximin level is at most the GP's max–min
    # of its static weighted margins (fewer constraints and objectives can only raise it).
    bounded = []
    kept = list(keep.values())  # their GPs asked together, in this order, answered while the continuous task solves
    read_kept = later_each([_variant(problem, c) for c in kept], windows=False)
    continuous = solve(problem, sizing=sizing)
    # The combinations' NLP (one structure for all of them), built while the child finishes their GPs.
    with meanwhile(*([lambda: CoDesignNLP(_variant(problem, kept[0]))] if kept else [])):
        kept_sizings = read_kept()
    for c, vs in zip(kept, kept_sizings):
        if not vs.feasible:
            outcomes.append(Outcome(c, None, "the static requirements cannot be met with this combination "
                                             "(the part's travel at the stall force)"))
            continue
        # A bound only when the GP's levels are of weighted requirements (it falls back to
        # all static ones, unweighted, when none is weighted).
        weighted = set(dict(problem.weights))
        bound = min(vs.levels.values()) if vs.levels and set(vs.levels) <= weighted else math.inf
        bounded.append((bound, c, vs))
    # The full solves go in the order of each combination's first level by the screen (one local
    # NLP stage from its GP start, codesign.catalog_screen), the likely winner first, so that the
    # bounds and screens below skip the rest.  Screened up front in the order of the bounds, and
    # only while a bound reaches the best screen so far (the bound caps the first level): the rest
    # follow unscreened, and are screened below only if the chosen one's level does not skip them.
    bounded.sort(key=lambda bc: -bc[0])
    screens: dict = {}
    seeds: dict = {}  # a screen's first stage from the GP's start: the full solve's first run

    def screen(c, vs):
        found = first_stage(_variant(problem, c), vs)
        screens[id(c)] = found[0] if found is not None else None
        if found is not None:
            seeds[id(c)] = found[1]

    for bound, c, vs in bounded:
        reached = max((x for x in screens.values() if x is not None), default=-math.inf)
        if bound < reached:
            break
        screen(c, vs)
    # A screen that found no level from the GP's start (IPOPT found its first stage infeasible from
    # there) says nothing of the combination's level: it follows the screened ones, as if unscreened.
    def order(bc):
        level = screens.get(id(bc[1]))
        return (level is None, -(level if level is not None else bc[0]))

    bounded.sort(key=order)
    # The likely winner's full GP (its windows, which design.json shows) asked now, beside the solves:
    # read at the end should it be chosen, else left unread and the chosen one's asked then.
    guess = bounded[0][1] if bounded else None
    read_guess = later(_variant(problem, guess)) if guess is not None else None
    solved = []
    first_best, chosen = -math.inf, None
    for k, (bound, c, vs) in enumerate(bounded):
        if bound < first_best - 1e-6:
            outcomes.append(Outcome(c, None, f"cannot beat the chosen combination: its static margins reach at most "
                                             f"level {bound:.4f}, below the chosen {first_best:.4f}"))
            continue
        if chosen is not None and id(c) not in screens:
            screen(c, vs)
        level = screens.get(id(c))
        if chosen is not None and (level is None or level < first_best - SCREEN_MARGIN):
            # Short by more than the margin from its GP start (or no level from there): from the chosen
            # design too, before it is skipped.
            again = screen_level(_variant(problem, c), vs, also=chosen.solution.analysis.design.to_dict())
            if again is not None:
                level = again if level is None else max(level, again)
            if level is not None and level < first_best - SCREEN_MARGIN:
                outcomes.append(Outcome(c, None, f"cannot beat the chosen combination: its first leximin level from "
                                                 f"the GP's start and the chosen design (a local NLP stage) is "
                                                 f"{level:.4f}, below the chosen {first_best:.4f}",
                                        screen=level))
                continue
        try:
            # Diagnosed only if it ends up the closest infeasible one (below): cheaper.
            # The bound's GP is the solve's: its start and certificate (its windows, only the
            # chosen combination shows, are added below).
            # Seeded by its screen's first stage (the same first run) and guarded by the hypercube's
            # first point (codesign.optimize_warm.solve_seeded); cold when the guard refuses.
            o = Outcome(c, solve(_variant(problem, c), diagnose=False, sizing=vs, first=seeds.get(id(c))))
        except (SolveError, SizingError) as exc:
            outcomes.append(Outcome(c, None, f"the solve failed: {exc}", failed=True))
            if progress:
                progress(k + 1, len(bounded))
            continue
        solved.append(o)
        if o.feasible and o.solution.leximin[0] > first_best:
            first_best, chosen = o.solution.leximin[0], o
        if progress:
            progress(k + 1, len(bounded))
    feasible = [o for o in solved if o.feasible]
    ranked = []
    for o in feasible:  # insertion by the lexicographic order, stable for ties
        at = next((i for i, r in enumerate(ranked) if better(o.solution, r.solution)), len(ranked))
        ranked.insert(at, o)
    infeasible = [o for o in solved if not o.feasible]
    failed = [o for o in outcomes if o.failed]
    outcomes = [o for o in outcomes if not o.failed]
    best = ranked[0] if ranked else None
    if best is not None:  # the windows of the chosen combination's GP, which its design.json shows
        full = read_guess() if best.candidate is guess else size(_variant(problem, best.candidate))
        best = replace(best, solution=replace(best.solution, sizing=full))
        ranked[0] = best
    closest = None
    if best is None and infeasible:
        def worst_margin(o):
            a = o.solution.analysis
            return min((m.margin for m in a.requirements.values() if m.margin is not None), default=0.0) if a else 0.0

        closest = max(infeasible, key=worst_margin)
        try:
            closest = replace(closest, solution=solve(_variant(problem, closest.candidate)))
        except (SolveError, SizingError):
            pass  # keep the undiagnosed verdict: it is still certified
    return PartsChoice(best, tuple(ranked + infeasible + failed + outcomes), continuous, closest)


def shortfall(outcome: Outcome) -> str:
    """What the closest infeasible combination lacks, in words."""
    a = outcome.solution.analysis if outcome.solution else None
    if a is None:
        return outcome.reason or "no design found"
    short = [(n, m) for n, m in a.requirements.items() if not m.met]
    return ", ".join(f"{n} (margin {m.margin:.3f})" for n, m in short) or "nothing (numerically at the edge)"


