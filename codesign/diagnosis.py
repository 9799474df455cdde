"""Why a task is infeasible, and what to change: relaxations a user can paste into the file.

An *item* is one number of the task file that may move: a requirement's bound
(``requirements.impedance.max``), the power point's force, or a bound of a free
design parameter (``design.piston_area.max``).  For an infeasible task the
diagnosis gives

* each item that, moved alone, makes the task feasible, and how far (for a
  static conflict by the GP of :func:`codesign.sizing.relax_static`, global; for
  a dynamic one by the NLP's feasibility phase with only that item pushed, or a
  bisection on a bound).  A requirement is pushed alone only where the
  feasibility phase without its row finds every other row met (to 0.1 %), from
  one of the feasibility phase's ends (:mod:`codesign.diagnosis_screen`): pushed
  where the others cannot be met, the NLP has no solution and IPOPT's
  restoration fails slowly;
* the smallest joint move (least total log-relaxation; the GP's, then the
  NLP's slacks for what the dynamic requirements still lack).

Every value is rounded outward to a few significant digits in the unit the
user wrote — with more digits when the rounding would swamp the change, so no
sentence says "from 65 deg to 65 deg" — and then re-solved: the printed text
is parsed back, applied to the task, and a design meeting the relaxed task
(checked by :func:`codesign.metrics.evaluate`) must be found, or the move is
grown and tried again; a move that never checks out is not printed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

import numpy as np

from .metrics import Design, evaluate
from .diagnosis_screen import SCREEN_ALONE, SCREEN_LEVEL, distinct, level_without
from .diagnosis_screen import shared_runs as _runs
from .nlp import BACKOFF, CoDesignNLP
from .relaxations import STATIC, apply_changes, log_move, moved, printed, relaxed_bound, task_items
from .spec import Problem

__all__ = ["Relaxation", "Infeasibility", "diagnose", "relaxed_bound", "apply_changes", "SCREEN_ALONE",
           "SCREEN_LEVEL"]


def _readable(conflicting) -> list[str]:
    """The conflict's names as a sentence gives them: the power point's force (``power.force``, an item
    of the ``power`` requirement) is said to be power's, not listed beside it as if another
    requirement (``conflicting`` itself keeps the names, for design.json)."""
    names = list(conflicting)
    if "power.force" not in names:
        return names
    if "power" in names:
        names.remove("power.force")
        names[names.index("power")] = "power (its speed and its force)"
    else:
        names[names.index("power.force")] = "power (its force)"
    return names


@dataclass(frozen=True)
class Relaxation:
    """How far one item of the task file must move for the task to become feasible.

    Attributes
    ----------
    requirement : str
        The requirement's name, ``"power.force"``, or ``"design.<key>.min|max"``.
    field : str
        Dotted task-file path (``"requirements.impedance.max"``).
    required : float
        The value now (SI).
    relaxed : float
        The printed value, parsed back (SI): the one that was re-solved.
    sentence : str
        ``"requirements.impedance.max would have to rise from 500 N/m to 4.13 kN/m"``.
    text : str
        The printed value with its unit, as the file accepts it (``"4.13 kN/m"``).
    """

    requirement: str
    field: str
    required: float
    relaxed: float
    sentence: str
    text: str = ""


@dataclass(frozen=True)
class Infeasibility:
    """Diagnosis of an infeasible task.

    Attributes
    ----------
    alone : tuple of Relaxation
        Each item that, relaxed alone, makes the task feasible (each re-solved).
    joint : tuple of Relaxation
        The smallest joint relaxation found (re-solved as a whole).
    conflicting : tuple of str
        The items in conflict: those the relaxations move.
    static : bool
        True when the static requirements alone conflict (the GP's certificate).
    note : str, optional
    level : float, optional
        The feasibility phase's largest smallest log-margin (negative: the
        certificate of a dynamic conflict; ``-level`` is the least uniform relaxation).
    closest_design : mapping, optional
        SI design values of the design closest to feasible.
    """

    alone: tuple[Relaxation, ...]
    joint: tuple[Relaxation, ...]
    conflicting: tuple[str, ...]
    static: bool
    note: str | None = None
    level: float | None = None
    closest_design: Mapping[str, float] | None = None

    def sentences(self) -> list[str]:
        """Readable lines for the terminal."""
        out = [self.note] if self.note else []
        if self.conflicting:
            out.append(f"the requirements in conflict: {', '.join(_readable(self.conflicting))}")
        else:  # nothing the diagnosis moved, each move re-solved, made the task feasible
            out.append("no relaxation was found: no one requirement or design bound moved alone, nor the "
                       "requirements moved together, gave a design the re-solve confirms; a fixed design value "
                       "(a design: entry without a range) may rule the task out")
        if self.alone:
            out.append("any one of these alone would do: " + ", or ".join(r.sentence for r in self.alone))
        if self.joint:
            out.append("the smallest joint change: " + "; ".join(r.sentence for r in self.joint))
        return out

    def also_short(self, analysis) -> str | None:
        """A line for the requirements the closest design (``analysis``) misses without being in
        conflict, or None.  That design makes its smallest margin as large as it can, not every margin,
        so requirements outside the conflict can be short there too; each relaxation printed
        (:attr:`alone`, each re-solved feasible, and :attr:`joint`, re-solved as a whole) meets them."""
        if analysis is None:
            return None
        short = [name for name, m in analysis.requirements.items() if not m.met and name not in self.conflicting]
        if not short:
            return None
        if not (self.alone or self.joint):
            return f"short at the closest design: {', '.join(short)}"
        them = "it" if len(short) == 1 else "them"
        change = ("any one change above" if not self.joint else "the joint change above" if not self.alone
                  else "any one change above, or the joint change,")
        return (f"short at the closest design but not in conflict: {', '.join(short)} (that design makes the "
                f"smallest margin as large as it can, not every margin; {change} meets {them} too)")

    def summary(self, analysis) -> list[str]:
        """:meth:`sentences`, then :meth:`also_short`'s line on the closest design (``analysis``) where
        there is one: the whole diagnosis as ``design.json`` and a sweep's row give it."""
        note = self.also_short(analysis)
        return [*self.sentences(), note] if note else self.sentences()

    def to_json(self) -> dict:
        """DESIGN.md's infeasible object, with the certificate and the sentences."""
        row = lambda r: {"requirement": r.requirement, "field": r.field, "required": r.required,
                         "relaxed": r.relaxed, "text": r.text, "sentence": r.sentence}
        return {
            "status": "infeasible",
            "relaxations": {"single": {r.field: r.text for r in self.alone},
                            "joint": {r.field: r.text for r in self.joint}},
            "closest_design": dict(self.closest_design) if self.closest_design is not None else None,
            "conflicting": list(self.conflicting),
            "certificate": {"static": self.static, "feasibility_level": self.level},
            "sentences": self.sentences(),
            "alone": [row(r) for r in self.alone],
            "joint": [row(r) for r in self.joint],
            "static": self.static,
            "note": self.note,
        }


# ---------------------------------------------------------------------------
# Re-solving a relaxed task on the same NLP.
# ---------------------------------------------------------------------------


class _Context:
    def __init__(self, problem: Problem, nlp: CoDesignNLP, starts):
        self.problem, self.nlp = problem, nlp
        self.items = task_items(problem)
        self.starts = list(starts)
        self.points: list[np.ndarray] = []

    def si_changes(self, changes: Mapping[str, float]) -> dict[str, float]:
        """Item values in the Problem's own terms (a valve bandwidth bound back to τ)."""
        out = {}
        for key, value in changes.items():
            item = self.items[key]
            out[key] = 1.0 / value if item.path.startswith("design.valve_bandwidth") else value
        return out

    def rows(self, deltas: Mapping[str, float], push: str | None = None):
        """(a, b, u_bounds) of the feasibility phase with the items relaxed by ``deltas``."""
        nlp = self.nlp
        a, b = nlp.base_ab()
        for j, r in enumerate(nlp.requirements):
            if nlp.real(j):
                if push is None or r.name == push:
                    a[j], b[j] = 1.0, 0.0
                b[j] -= deltas.get(r.name, 0.0)
        lo, hi = np.zeros(nlp.n_free), np.ones(nlp.n_free)
        for i, p in enumerate(nlp.free):
            span = math.log(p.upper) - math.log(p.lower)
            lo[i] -= deltas.get(f"design.{p.name}.min", 0.0) / span
            hi[i] += deltas.get(f"design.{p.name}.max", 0.0) / span
        return a, b, (lo, hi)

    def feasibility(self, deltas, push=None, starts=None):
        """Best (level, x, lam_g, params, lam_x, ends) of the feasibility phase, or None
        (``ends``: where each converged start ended, in start order).  An item the NLP is built on
        (``Item.in_values``) is moved in the task: the phase runs on its NLP, the same built solver
        on the moved values, from the same points."""
        values = {k: d for k, d in deltas.items() if k in self.items and self.items[k].in_values}
        if values:
            relaxed = apply_changes(self.problem, {k: moved(self.items[k], d) for k, d in values.items()})
            moved_ctx = _Context(relaxed, CoDesignNLP(relaxed), self.starts)
            moved_ctx.points = self.points
            return moved_ctx.feasibility({k: d for k, d in deltas.items() if k not in values}, push, starts)
        a, b, ub = self.rows(deltas, push)
        best, ends = None, []
        starts = starts if starts is not None else self.points[-1:] + self.starts[:2]
        # Independent runs, taken in start order: shared out over free cores (codesign.parallel).
        for (ok, status, x, lam_g, fval, params), lam_x in _runs(self.nlp, [((x0, a, b), {"u_bounds": ub})
                                                                             for x0 in starts]):
            if ok:
                ends.append(x)
            if ok and (best is None or x[self.nlp.n_free] > best[0]):
                best = (float(x[self.nlp.n_free]), x, lam_g, params, lam_x.copy())
        return None if best is None else best + (tuple(ends),)

    def without(self, name: str, points, enough: float = math.inf) -> float | None:
        """:func:`codesign.diagnosis_screen.level_without` on this task's rows."""
        return level_without(self.nlp, self.rows({}), name, points, enough)

    def confirm(self, changes: Mapping[str, float], start=None) -> dict | None:
        """A design meeting the task with ``changes`` applied (item → SI value), or None.

        ``last_level`` keeps the feasibility level reached (how far it fell short).
        """
        self.last_level = None
        relaxed = apply_changes(self.problem, self.si_changes(changes))
        if "power.force" in changes or any(self.items[k].in_values for k in changes):
            # The power point's force is built into the NLP, the passive band sets its grid: a new solve.
            sol = _solve_again(relaxed, diagnose=False)
            if sol.status == "optimal":
                return sol.analysis.design.to_dict()
            self.last_level = sol.infeasibility.level if sol.infeasibility else None
            return None
        deltas = {k: log_move(self.items[k], v) for k, v in changes.items()}
        starts = [start] if start is not None else self.points[-1:] + self.starts[:1]
        for attempt in range(3):
            best = self.feasibility(deltas, starts=starts)
            if (best is None or best[0] < 0.0) and attempt == 0 and start is not None:
                starts = self.points[-1:] + self.starts[:1]  # the move's own point failed: the usual ones
                best = self.feasibility(deltas, starts=starts)
            self.last_level = best[0] if best is not None else None
            if best is None or best[0] < 0.0:
                return None  # the grids only relax the true rows: a negative level is final
            level, x, lam_g, params = best[:4]
            design = self.nlp.design(x)
            if evaluate(relaxed, Design.from_mapping(design)).feasible and _within(relaxed, design):
                self.points.append(x)
                return design
            if not self.nlp.refine(x, params):
                return None
            starts = [x] + starts
        return None

    def printed(self, key: str, delta: float) -> tuple[str, float, str]:
        return printed(self.items[key], moved(self.items[key], delta))

    def settle(self, deltas: Mapping[str, float], tries: int = 4, start=None) -> list[Relaxation] | None:
        """Print each move rounded outward and re-solve; grow the moves until it checks out.

        A move that leaves the task far from feasible (the re-solve's level
        below −0.1) is not grown: some other requirement conflicts too.
        """
        deltas = {k: max(d, 0.0) for k, d in deltas.items() if d > 0.0}
        if not deltas:
            return None
        for _ in range(tries):
            texts = {k: self.printed(k, d) for k, d in deltas.items()}
            changes = {k: t[1] for k, t in texts.items()}
            if self.confirm(changes, start) is not None:
                return [self._relaxation(k, *texts[k]) for k in deltas]
            short = -self.last_level if self.last_level is not None else 0.0
            if short > 0.1:
                return None
            deltas = {k: 1.3 * d + short + 2e-4 for k, d in deltas.items()}
        return None

    def _relaxation(self, key, text, si, old_text) -> Relaxation:
        item = self.items[key]
        verb = "rise" if item.rises else "fall"
        required = item.value
        relaxed = 1.0 / si if item.path.startswith("design.valve_bandwidth") else si
        required = 1.0 / required if item.path.startswith("design.valve_bandwidth") else required
        return Relaxation(key, item.path, required, relaxed,
                          f"{item.path} would have to {verb} from {old_text} to {text}", text)


def _within(problem: Problem, design: Mapping[str, float]) -> bool:
    for p in problem.parameters:
        v = design.get(p.name)
        if v is not None and not (p.lower * (1 - 1e-9) <= v <= p.upper * (1 + 1e-9)):
            return False
    return True


# ---------------------------------------------------------------------------
# The diagnosis.
# ---------------------------------------------------------------------------


def diagnose(problem: Problem, nlp: CoDesignNLP, starts, *, static: bool, found=None, relax: bool = True):
    """The diagnosis of an infeasible task, and the closest design.

    Parameters
    ----------
    problem : Problem
    nlp : CoDesignNLP
        The task's NLP (its grids may be refined further here).
    starts : list of arrays
        Starting points of the NLP.
    static : bool
        The GP found the static requirements in conflict.
    found : tuple, optional
        The feasibility phase's ``(level, x, lam_g, params)``, when the caller has it.
    relax : bool
        Compute the relaxations (else the certificate and closest design only).

    Returns
    -------
    (Infeasibility, dict or None)
    """
    ctx = _Context(problem, nlp, starts)
    if found is None:
        found = ctx.feasibility({}, starts=ctx.starts[:4])
    level, closest, lam = None, None, None
    if found is not None:
        level = found[0]
        ctx.points.append(found[1])
        closest = nlp.design(found[1])
        lam = found
    if not relax:
        names = _binding(nlp, lam) if lam is not None else ()
        return Infeasibility((), (), tuple(names), static, level=level, closest_design=closest), closest
    if static:
        alone, joint = _static(ctx)
    else:
        alone, joint = _dynamic(ctx, lam)
    if closest is None:
        # the static case with no feasibility phase (a power point beyond every stall force):
        # a design some re-solve found inside the task's own bounds, if any
        inside = [x for x in ctx.points if np.all(x[:nlp.n_free] >= -1e-9) and np.all(x[:nlp.n_free] <= 1 + 1e-9)]
        closest = nlp.design(inside[-1]) if inside else None
    names = []
    for r in joint + alone:
        if r.requirement not in names:
            names.append(r.requirement)
    return Infeasibility(tuple(alone), tuple(joint), tuple(names), static, level=level,
                         closest_design=closest), closest


def _binding(nlp: CoDesignNLP, found) -> list[str]:
    _, x, lam_g, params = found[:4]
    share, _ = nlp.requirement_multipliers(x, lam_g, params)
    total = sum(share.values())
    return [n for j, n in enumerate(share) if nlp.real(j) and total > 0 and share[n] > 1e-6 * total]


def _static(ctx: _Context):
    """Static conflict: the GP's relaxations, each re-solved with the dynamic requirements too."""
    from .sizing import SizingError, relax_static

    def relax(items):
        try:
            return relax_static(problem, items)
        except SizingError:  # the GP solver gave no answer: this relaxation is not proposed
            return None

    problem = ctx.problem
    present = [n for n in STATIC if problem.requirement(n) is not None]
    bounds = [k for k in ctx.items if k.startswith("design.") and k.split(".")[1] in
              ("spring_rate", "piston_area", "supply_pressure", "valve_rated_flow", "sensor_resolution")]
    alone = []
    for key in present + (["power.force"] if "power" in present else []) + bounds:
        got = relax((key,))
        if got is None:
            continue
        delta = math.log(got[0][key]) + BACKOFF
        settled = ctx.settle({key: delta})
        if settled:
            alone += settled
    joint = None
    for items in (tuple(present), tuple(present) + ("power.force",) * ("power" in present),
                  tuple(present) + ("power.force",) * ("power" in present) + tuple(bounds)):
        got = relax(items)
        if got is None:
            continue
        deltas = {k: math.log(s) + BACKOFF for k, s in got[0].items() if s > 1.0 + 1e-5}
        joint = ctx.settle(deltas)
        if joint is None:
            joint = _with_dynamic(ctx, deltas)
        if joint is not None:
            break
    if joint is None and alone:
        joint = [alone[0]]
    return alone, joint or []


def _solve_again(problem: Problem, diagnose: bool):
    from .optimize import Solution, SolveError, solve
    from .sizing import SizingError, size

    try:
        return solve(problem, sizing=size(problem, windows=False), diagnose=diagnose)
    except (SolveError, SizingError):  # no answer counts as not confirmed
        return Solution(problem, "infeasible", None, {}, {}, None)


def _with_dynamic(ctx: _Context, deltas: dict[str, float]):
    """A static move that leaves a dynamic conflict: add the NLP's joint slacks on top of it."""
    if "power.force" in deltas:
        # A new NLP: diagnose the task with the static move applied, and add its joint move.
        texts = {k: ctx.printed(k, d) for k, d in deltas.items()}
        relaxed = apply_changes(ctx.problem, ctx.si_changes({k: t[1] for k, t in texts.items()}))
        sol = _solve_again(relaxed, diagnose=True)
        if sol.status == "optimal":
            return ctx.settle(deltas)
        if sol.infeasibility is None or not sol.infeasibility.joint or sol.infeasibility.static:
            return None
        merged = dict(deltas)
        for r in sol.infeasibility.joint:
            item = ctx.items.get(r.requirement)
            if item is None:
                return None
            value = 1.0 / r.relaxed if item.path.startswith("design.valve_bandwidth") else r.relaxed
            merged[r.requirement] = max(merged.get(r.requirement, 0.0), log_move(item, value))
        return ctx.settle(merged)
    extra = _slacks(ctx, deltas)
    if extra is None:
        return None
    merged = dict(deltas)
    for k, d in extra.items():
        merged[k] = merged.get(k, 0.0) + d
    return ctx.settle(merged)


def _slacks(ctx: _Context, deltas: Mapping[str, float]) -> dict[str, float] | None:
    """Least total log-relaxation of the requirement rows (the NLP's slacks), with ``deltas`` applied."""
    nlp = ctx.nlp
    a, b, ub = ctx.rows(deltas)
    a[:] = 0.0
    for j, r in enumerate(nlp.requirements):
        if nlp.real(j):
            b[j] += BACKOFF
    # A requirement whose item is a value of the NLP (the passive band) is held: its row's slack is no move
    # of that value; the value is moved apart (_bisect_bound).
    real = np.array([nlp.real(j) and not ctx.items[r.name].in_values for j, r in enumerate(nlp.requirements)],
                    dtype=float)
    best = None
    options = {"rho": real, "c_t": 0.0, "t_bounds": (0.0, 0.0), "slack_ub": 50.0 * real, "u_bounds": ub}
    for (ok, status, x, lam_g, fval, params), _ in _runs(nlp, [((x0, a, b), options)
                                                              for x0 in ctx.points[:1] + ctx.starts[:2]]):
        if ok and (best is None or fval < best[1]):
            best = (x, fval)
    if best is None:
        return None
    ctx.points.append(best[0])
    slacks = best[0][nlp.n_free + 2:nlp.n_free + 2 + nlp.n_req]  # plant extras follow the slacks
    return {r.name: float(slacks[j]) + BACKOFF for j, r in enumerate(nlp.requirements)
            if nlp.real(j) and slacks[j] > 1e-7}


def _dynamic(ctx: _Context, found):
    """Dynamic conflict: push each binding requirement alone; bisect each binding bound; the slacks."""
    nlp = ctx.nlp
    alone = []
    names = _binding(nlp, found) if found is not None else [r.name for j, r in enumerate(nlp.requirements)
                                                            if nlp.real(j)]
    ends = distinct(ctx.points[:1] + list(found[5] if found is not None else ctx.starts[:4]))
    for name in names:
        if ctx.items[name].in_values:  # a value the NLP is built on (the passive band): moved, not pushed
            delta = _bisect_bound(ctx, name)
            settled = ctx.settle({name: delta}) if delta is not None else None
            if settled:
                alone += settled
            continue
        if SCREEN_ALONE and ends:
            # Pushing ``name`` alone cannot help unless the other rows can all be met at once:
            # asked first of the feasibility NLP without that row, from each end of the
            # feasibility phase.  Where it may, the pushed NLP runs from the same starts as always.
            level = ctx.without(name, ends, enough=SCREEN_LEVEL)
            if level is not None and level < SCREEN_LEVEL:
                continue
        got = ctx.feasibility({}, push=name, starts=ctx.points[:1])
        if got is None:
            got = ctx.feasibility({}, push=name, starts=ctx.starts[:4])
        if got is None or got[0] >= 0.0:
            continue
        settled = ctx.settle({name: -got[0] + BACKOFF}, start=got[1])
        if settled:
            alone += settled
    if found is not None:
        lam_x = found[4]
        scale = max(float(np.max(np.abs(lam_x[:nlp.n_free]))), 1e-300) if nlp.n_free else 1.0
        for i, p in enumerate(nlp.free):
            # only a bound the closest design presses on (a multiplier of note) can help alone
            if abs(lam_x[i]) < 1e-6 * scale or abs(lam_x[i]) < 1e-9:
                continue
            side = "min" if lam_x[i] < 0 else "max"
            delta = _bisect_bound(ctx, f"design.{p.name}.{side}")
            if delta is not None:
                settled = ctx.settle({f"design.{p.name}.{side}": delta}, start=ctx.points[-1])
                if settled:
                    alone += settled
    joint = None
    slacks = _slacks(ctx, {})
    if slacks:
        joint = ctx.settle(slacks, start=ctx.points[-1])
    if joint is None and alone:
        joint = [alone[0]]
    return alone, joint or []


def _bisect_bound(ctx: _Context, key: str, far: float = math.log(100.0), steps: int = 8) -> float | None:
    """The least log-move of one bound (or a value of the NLP, ``Item.in_values``) that makes the
    feasibility level non-negative, or None.

    Regula falsi (Illinois) on the level, each step warm-started from the last
    feasible point (one IPOPT solve); the outward rounding and the re-solve of
    :meth:`_Context.settle` finish the job.
    """
    got = ctx.feasibility({key: far})
    if got is None or got[0] < 0.0:
        return None
    base = ctx.feasibility({}, starts=ctx.points[:1])
    lo, f_lo = 0.0, (base[0] if base is not None else -1.0)
    hi, f_hi, x = far, got[0], got[1]
    side = 0
    for _ in range(steps):
        mid = hi - f_hi * (hi - lo) / (f_hi - f_lo) if f_hi != f_lo else 0.5 * (lo + hi)
        mid = min(max(mid, lo + 0.02 * (hi - lo)), hi - 0.02 * (hi - lo))
        got = ctx.feasibility({key: mid}, starts=[x])
        f_mid = got[0] if got is not None else -1.0
        if f_mid >= 0.0:
            hi, f_hi, x = mid, f_mid, got[1]
            if side == 1:
                f_lo *= 0.5
            side = 1
        else:
            lo, f_lo = mid, f_mid
            if side == -1:
                f_hi *= 0.5
            side = -1
        if hi - lo < 0.01 * hi or f_hi < 1e-4:
            break
    ctx.points.append(x)
    return hi + BACKOFF
