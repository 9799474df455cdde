"""The paper's sizing steps 1–3 as a geometric program (cvxpy, ``gp=True``).

The static requirements are monomial or posynomial in the physical parameters:

* force ``P_s A ≥ F``; speed ``Q_o/A ≥ v``;
* the power point on eq 7's curve, ``F_p/(P_s A) + v_p² A²/Q_o² ≤ 1``;
* the large-force bandwidth floor ``k_s Q_o/(P_s A²) ≥ ω`` (eq 11) — the lower
  bound on the spring of step 2;
* force resolution ``k_s δ ≤ F_res`` — an upper bound on the spring;
* spring travel ``P_s A/k_s ≤ x``.

Over the free parameters among ``k_s, A, P_s, Q_o, δ`` this is a GP, so its
answers are global: the feasible window of each parameter (a certificate that
the static requirements can be met at all, or that they cannot), and the
leximin of the weighted static margins, which starts the NLP of
:mod:`codesign.optimize`.  The dynamic requirements (bandwidth, impedance,
phase margin, peak) are not geometric and are left to the NLP.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Mapping

from .leximin import LEVEL_CAP, Stage, leximin
from .spec import Problem

__all__ = ["GP_KEYS", "MONOMIAL_REQUIREMENTS", "Sizing", "SizingError", "size", "size_each", "spring_bounds",
           "relax_static"]

#: Design keys that appear in the static requirements, and their model symbols.
GP_KEYS = {
    "spring_rate": "k_s",
    "piston_area": "A",
    "supply_pressure": "P_s",
    "valve_rated_flow": "Q_o",
    "sensor_resolution": "delta",
}

MONOMIAL_REQUIREMENTS = ("force", "speed", "power", "large_force_bandwidth", "force_resolution", "spring_travel")

_HOLD_TOL = 1e-8

#: Where :func:`size` and :func:`relax_static` are answered instead, when set (the command's sizing
#: child, :mod:`codesign.sizing_child`): ``_REMOTE(name, args, kwargs)`` gives the answer, or
#: :data:`LOCAL` to have it computed here (no child, or it failed).  The same code runs either way.
_REMOTE = None
LOCAL = object()

#: Clarabel's tolerances, tighter than its defaults (1e-8): a later leximin stage holds the
#: earlier levels just below their optimum (``_HOLD_TOL``), where the defaults left its
#: level uncertain by ~1e-5 and the answer depending on the GP's form (parametric or not)
#: by ~1e-6; with these, by ~1e-7, at the same cost.  Never warm (``warm_start=False`` below):
#: cvxpy would otherwise update the last Clarabel solver of a kept GP in place, whose answer
#: differs from a fresh solve's by ~1e-9 and so depends on what was solved before.
_CLARABEL = {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10, "tol_ktratio": 1e-8}

# The paper's prototype loop (section IV-C), a stable start for the controller.
_PAPER_KAPPA, _PAPER_I = 2.0, 0.3


def _cvxpy():
    """cvxpy, imported without scipy.stats when nothing else has imported it.

    ``cvxpy.atoms.quantum_rel_entr`` does ``from scipy.stats import entropy`` at
    import (0.5–0.8 s, most of cvxpy's import); a GP never evaluates that atom.
    A stand-in module answers that one import, with an ``entropy`` that imports
    the real scipy.stats when called, and is removed at once, so any later
    ``import scipy.stats`` loads the real module.  Should cvxpy ask the
    stand-in for anything else, cvxpy is imported again the ordinary way.
    """
    import sys

    if "cvxpy" in sys.modules or "scipy.stats" in sys.modules:
        import cvxpy

        return cvxpy
    import types

    def entropy(*args, **kwargs):
        from scipy import stats

        return stats.entropy(*args, **kwargs)

    stand_in = types.ModuleType("scipy.stats")
    stand_in.entropy = entropy
    sys.modules["scipy.stats"] = stand_in
    try:
        import cvxpy
    except ImportError:
        for name in [n for n in sys.modules if n == "cvxpy" or n.startswith("cvxpy.")]:
            del sys.modules[name]
        cvxpy = None
    finally:
        if sys.modules.get("scipy.stats") is stand_in:
            del sys.modules["scipy.stats"]
    if cvxpy is None:
        import cvxpy
    return cvxpy


class SizingError(RuntimeError):
    """The GP solver failed in a way that is not an answer (not 'infeasible')."""


@dataclass(frozen=True)
class Sizing:
    """Result of the static sizing.

    Attributes
    ----------
    feasible : bool
        Whether the static requirements can all be met within the bounds
        (a global certificate either way).
    status : str
        The solver's status of the feasibility check.
    windows : Mapping[str, tuple[float, float]]
        For each design key, the range of values found in some design meeting
        every static requirement (SI); for the controller and valve
        parameters, which the static requirements do not involve, their bounds.
    start : Mapping[str, float]
        A design: the GP's leximin of the weighted static margins, with the
        paper's ``κ = 2, I = 0.3`` clipped to their bounds.
    levels : Mapping[str, float]
        ``ln(margin)/weight`` of each weighted static requirement at ``start``.
    """

    feasible: bool
    status: str
    windows: Mapping[str, tuple[float, float]]
    start: Mapping[str, float]
    levels: Mapping[str, float]


def _exprs(v):
    k_s, A, P_s, Q_o, delta = (v[s] for s in ("k_s", "A", "P_s", "Q_o", "delta"))
    return {
        "force": P_s * A,
        "speed": Q_o / A,
        "large_force_bandwidth": k_s * Q_o / (P_s * A**2),
        "force_resolution": k_s * delta if delta is not None else None,
        "spring_travel": P_s * A / k_s,
    }


def _constraint(problem: Problem, name: str, v, scale):
    """``margin_name ≥ scale`` as a DGP constraint (``scale`` ≥ 1 pushes the margin)."""
    req = problem.requirement(name)
    rod = problem.parameter("rod_diameter")
    if name == "force" and rod is not None:
        # A single rod retracts on the annulus: P_s (A − πd²/4) ≥ F, a posynomial ≤ 1 (the rod at its
        # thinnest, so the certificate stays a necessary condition).
        return req.required * scale / (v["P_s"] * v["A"]) + math.pi * rod.lower**2 / (4.0 * v["A"]) <= 1
    if name == "power":
        P_s, A, Q_o = v["P_s"], v["A"], v["Q_o"]
        return req.point_force / (P_s * A) + (req.required * scale) ** 2 * A**2 / Q_o**2 <= 1
    achieved = _exprs(v)[name]
    if req.sense == "min":
        return achieved >= req.required * scale
    return achieved * scale <= req.required


def _values(problem: Problem, variables) -> dict:
    out = {}
    for key, sym in GP_KEYS.items():
        p = problem.parameter(key)
        if p is None:
            out[sym] = None
        elif p.fixed:
            out[sym] = p.value
        else:
            out[sym] = variables.get(key)
    return out


def _solve(prob, what: str, checked: bool = False) -> str:
    """Solve the GP ``prob`` and return its status (``checked``: its DGP form is known good)."""
    cp = _cvxpy()

    if not checked and not prob.is_dgp():
        raise SizingError(f"{what}: the static model is not a geometric program")
    try:
        with warnings.catch_warnings():
            # cvxpy warns of inaccurate solutions; the status is checked instead.
            warnings.simplefilter("ignore", UserWarning)
            prob.solve(gp=True, solver="CLARABEL", warm_start=False, **_CLARABEL)
    except cp.SolverError as exc:
        raise SizingError(f"{what}: the GP solver failed ({exc})") from None
    return prob.status


#: The model symbols each static requirement involves: one over fixed values only is a constant.
_SYMBOLS = {
    "force": ("P_s", "A"),
    "speed": ("Q_o", "A"),
    "power": ("P_s", "A", "Q_o"),
    "large_force_bandwidth": ("k_s", "Q_o", "P_s", "A"),
    "force_resolution": ("k_s", "delta"),
    "spring_travel": ("P_s", "A", "k_s"),
}


class _Static:
    """What the GPs of one problem are built from: their structure (``key``) and numbers.

    Problems of one structure (the same free keys, present requirements, senses and
    weights: catalog candidates, sweep points) share the compiled GPs of
    :mod:`codesign.gp_cache` and pass their own numbers.
    """

    def __init__(self, problem: Problem):
        import threading

        self.free = [k for k in GP_KEYS if problem.parameter(k) is not None and not problem.parameter(k).fixed]
        free_syms = {GP_KEYS[k] for k in self.free}
        self.present = [n for n in MONOMIAL_REQUIREMENTS if problem.requirement(n) is not None]
        weights = {n: w for n, w in problem.weights if n in self.present}
        self.weights = weights or {n: 1.0 for n in self.present}
        self.weighted = bool(weights)
        self.absent = tuple(s for k, s in GP_KEYS.items() if problem.parameter(k) is None)
        self.rod = problem.parameter("rod_diameter") is not None
        # A requirement over fixed parameters only is a plain comparison, not a
        # constraint: it holds or it makes the task infeasible, and cvxpy never sees it.
        floats = _values(problem, {k: 1.0 for k in self.free})  # the free ones unused by a constant
        self.constant = [n for n in self.present if not free_syms & set(_SYMBOLS[n])]
        self.holds = all(_constraint(problem, n, floats, 1.0) for n in self.constant)
        self.varied = [n for n in self.present if n not in self.constant]
        self.senses = tuple(problem.requirement(n).sense for n in self.present)
        self.key = (threading.get_ident(), tuple(self.free), tuple(self.present), self.senses, self.absent,
                    self.rod, tuple(self.weights.items()), tuple(self.constant))
        n = {}
        for key in self.free:
            p = problem.parameter(key)
            n[f"lo:{key}"], n[f"hi:{key}"] = p.lower, p.upper
        for key, sym in GP_KEYS.items():
            p = problem.parameter(key)
            if p is not None and p.fixed:
                n[f"fix:{sym}"] = p.value
        for name in self.present:  # a constant one may still be pushed, if weighted
            req = problem.requirement(name)
            n[f"req:{name}"] = req.required
            if name == "power":
                n["point_force"] = req.point_force
        if self.rod:
            n["rod"] = math.pi * problem.parameter("rod_diameter").lower ** 2 / 4.0
        self.numbers = n

    def base(self, gp):
        """The free variables, their bounds and the model's symbols, into ``gp``."""
        cp = gp.cp
        variables = {k: cp.Variable(pos=True, name=k) for k in self.free}
        bounds = []
        for key in self.free:
            bounds += [variables[key] >= gp.num(f"lo:{key}"), variables[key] <= gp.num(f"hi:{key}")]
        v = {}
        for key, sym in GP_KEYS.items():
            v[sym] = variables[key] if key in variables else (None if sym in self.absent else gp.num(f"fix:{sym}"))
        gp.handles["variables"] = variables
        return variables, bounds, v

    def constraint(self, gp, v, name, scale=None):
        """``margin_name ≥ scale`` as a DGP constraint, its numbers ``gp``'s (``scale`` None: 1)."""
        sense = self.senses[self.present.index(name)]
        req = gp.num(f"req:{name}")
        if name == "force" and self.rod:
            # A single rod retracts on the annulus: P_s (A − πd²/4) ≥ F, a posynomial ≤ 1 (the rod at its
            # thinnest, so the certificate stays a necessary condition).
            pushed = req if scale is None else req * scale
            return pushed / (v["P_s"] * v["A"]) + gp.num("rod") / v["A"] <= 1
        if name == "power":
            P_s, A, Q_o = v["P_s"], v["A"], v["Q_o"]
            pushed = req if scale is None else req * scale
            return gp.num("point_force") / (P_s * A) + pushed ** 2 * A**2 / Q_o**2 <= 1
        achieved = _exprs(v)[name]
        if sense == "min":
            return achieved >= (req if scale is None else req * scale)
        return (achieved if scale is None else achieved * scale) <= req

    def hard(self, gp, v, names):
        return [self.constraint(gp, v, n) for n in names if n in self.varied]

    def gp(self, cp, kind: tuple, build, extra=None):
        """The compiled GP of ``kind`` for this structure, loaded with this problem's numbers."""
        from .gp_cache import compiled

        numbers = self.numbers if extra is None else {**self.numbers, **extra}
        return compiled(cp, self.key + kind, numbers, build)


def _feasibility_gp(cp, st: _Static):
    def build(gp):
        _, bounds, v = st.base(gp)
        gp.prob = cp.Problem(cp.Minimize(1), bounds + st.hard(gp, v, st.present))

    return st.gp(cp, ("check",), build)


def _window_gp(cp, st: _Static, key: str, sense: str):
    def build(gp):
        variables, bounds, v = st.base(gp)
        objective = (cp.Minimize if sense == "min" else cp.Maximize)(variables[key])
        gp.prob = cp.Problem(objective, bounds + st.hard(gp, v, st.present))

    return st.gp(cp, ("window", key, sense), build)


def _stage_gp(cp, st: _Static, fixed: Mapping[str, float], active: tuple[str, ...]):
    """A static leximin stage: ``active`` pushed to ``τ^w``, ``fixed`` held just below its level."""
    held = tuple(n for n in fixed if n in st.varied)

    def build(gp):
        _, bounds, v = st.base(gp)
        tau = cp.Variable(pos=True, name="tau")
        cons = bounds + [tau >= math.exp(-LEVEL_CAP), tau <= math.exp(LEVEL_CAP)]
        cons += st.hard(gp, v, [n for n in st.present if n not in st.weights])
        cons += [st.constraint(gp, v, n, gp.num(f"hold:{n}")) for n in held]
        pushed = {n: st.constraint(gp, v, n, tau ** st.weights[n]) for n in active}
        gp.prob = cp.Problem(cp.Maximize(tau), cons + list(pushed.values()))
        gp.handles.update(tau=tau, pushed=pushed)

    # Held just below the level reached: held exactly at a flat optimum
    # (the power point's, in A) the set has no interior for the solver.
    extra = {f"hold:{n}": math.exp(st.weights[n] * fixed[n] - _HOLD_TOL) for n in held}
    return st.gp(cp, ("stage", held, tuple(active)), build, extra)


def _ok(cp, status) -> bool:
    return status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE)


def size(problem: Problem, windows: bool = True, start: bool = True) -> Sizing:
    """Feasible windows and the static leximin start for ``problem``.

    Each GP is compiled once per structure (:mod:`codesign.gp_cache`): a
    problem of a structure met before re-solves the kept GPs with its numbers.

    Parameters
    ----------
    problem : Problem
    windows : bool
        Compute the window of each free parameter (two GPs each); without,
        ``windows`` holds the parameters' own bounds.
    start : bool
        Compute the static leximin (a GP per stage); without, ``start`` is the
        centre of the bounds (in log) and ``levels`` is empty.

    Returns
    -------
    Sizing

    Raises
    ------
    SizingError
        The solver failed without an answer.
    """
    if _REMOTE is not None and (got := _REMOTE("size", (problem,), {"windows": windows, "start": start})) is not LOCAL:
        return got
    cp = _cvxpy()
    st = _Static(problem)
    free = st.free

    want_windows = windows
    windows: dict[str, tuple[float, float]] = {}
    if not st.holds:
        status = "infeasible"
    elif free:
        check, checked = _feasibility_gp(cp, st)
        status = _solve(check.prob, "feasibility", checked)
    else:  # nothing free: every requirement was a constant comparison, and all held
        status = "optimal"
    feasible = _ok(cp, status)
    if not feasible and status != cp.INFEASIBLE:
        raise SizingError(f"feasibility: unexpected GP status '{status}'")

    for p in problem.parameters:
        windows[p.name] = (p.lower, p.upper)
    if feasible and want_windows:
        for key in free:
            ends = []
            for sense in ("min", "max"):
                gp, checked = _window_gp(cp, st, key, sense)
                status_end = _solve(gp.prob, f"window of {key}", checked)
                if not _ok(cp, status_end):
                    raise SizingError(f"window of {key}: unexpected GP status '{status_end}'")
                ends.append(float(gp.handles["variables"][key].value))
            windows[key] = (min(ends), max(ends))

    weights = st.weights
    levels: dict[str, float] = {}
    want_start, start = start, {p.name: (p.value if p.fixed else math.sqrt(p.lower * p.upper))
                                for p in problem.parameters}
    if feasible and free and weights and want_start:

        def stage(fixed, active, warm):
            gp, checked = _stage_gp(cp, st, fixed, active)
            try:
                status_stage = _solve(gp.prob, "static leximin", checked)
            except SizingError:
                status_stage = "solver_error"
            if not _ok(cp, status_stage):
                if warm is None:
                    raise SizingError(f"static leximin: unexpected GP status '{status_stage}'")
                # A later stage the solver could not finish (badly scaled): the previous
                # stage's design is a start as good, its levels held for the rest.
                return Stage(math.log(float(warm["tau"])), {n: 1.0 for n in active}, warm)
            lam = {n: float(c.dual_value) for n, c in gp.handles["pushed"].items()}
            sol = {k: float(gp.handles["variables"][k].value) for k in free}
            sol["tau"] = float(gp.handles["tau"].value)
            return Stage(math.log(sol["tau"]), lam, sol)

        try:
            result = leximin(stage, weights)
            levels = dict(result.levels)
            start.update({k: v for k, v in result.solution.items() if k != "tau"})
        except SizingError:
            # The static leximin is only the NLP's start: the feasibility check's point will do.
            check, checked = _feasibility_gp(cp, st)
            if _ok(cp, _solve(check.prob, "feasibility", checked)):
                start.update({k: float(check.handles["variables"][k].value) for k in free})
    for name, default in (("kappa", _PAPER_KAPPA), ("I", _PAPER_I)):
        p = problem.parameter(name)
        if not p.fixed:
            start[name] = min(max(default, p.lower), p.upper)
    return Sizing(feasible, status, windows, start, levels)


def size_each(problems, windows: bool = True, start: bool = True) -> list[Sizing]:
    """:func:`size` of each of ``problems``, in their order: many GPs in one request to the command's
    sizing child (:func:`codesign.sizing_child.later_each`)."""
    return [size(p, windows=windows, start=start) for p in problems]


def spring_bounds(problem: Problem, values: Mapping[str, float]) -> dict[str, tuple[str, float]]:
    """The static bounds each requirement puts on the spring rate, the others held at ``values``.

    This is the paper's spring window (steps 2–3): the large-force bandwidth
    floor and the spring travel give lower bounds, the force resolution an
    upper bound.

    Parameters
    ----------
    problem : Problem
    values : mapping
        Design keys to SI values.

    Returns
    -------
    dict
        Requirement name → (``"lower"`` or ``"upper"``, spring rate in N/m).
    """
    A, P_s, Q_o = values["piston_area"], values["supply_pressure"], values["valve_rated_flow"]
    out = {}
    if (r := problem.requirement("large_force_bandwidth")) is not None:
        out[r.name] = ("lower", r.required * P_s * A**2 / Q_o)
    if (r := problem.requirement("spring_travel")) is not None:
        out[r.name] = ("lower", P_s * A / r.required)
    if (r := problem.requirement("force_resolution")) is not None and values.get("sensor_resolution"):
        out[r.name] = ("upper", r.required / values["sensor_resolution"])
    return out


def relax_static(problem: Problem, items: tuple[str, ...]) -> tuple[dict[str, float], dict[str, float]] | None:
    """The smallest static relaxation over ``items`` that makes the static requirements feasible.

    A GP, so the answer is global: minimise ``Π σ_i`` over factors ``σ_i ≥ 1``,
    each loosening one item — a requirement's bound (``"force"``, ``"power"``
    for the power point's speed, ``"power.force"`` for its force, …) or a free
    parameter's bound (``"design.piston_area.max"``, ``"design.spring_rate.min"``)
    — by that factor, every other requirement and bound held.

    Parameters
    ----------
    problem : Problem
    items : tuple of str

    Returns
    -------
    (factors, design) or None
        ``σ`` by item (1 for an item not needed) and the GP's design (SI, the
        free static parameters), or None when no relaxation of these items
        makes the static requirements feasible.
    """
    if _REMOTE is not None and (got := _REMOTE("relax_static", (problem, items), {})) is not LOCAL:
        return got
    cp = _cvxpy()

    present = [n for n in MONOMIAL_REQUIREMENTS if problem.requirement(n) is not None]
    free = [k for k in GP_KEYS if problem.parameter(k) is not None and not problem.parameter(k).fixed]
    variables = {k: cp.Variable(pos=True, name=k) for k in free}
    sigma = {i: cp.Variable(pos=True, name=f"sigma_{n}") for n, i in enumerate(items)}
    one = 1.0
    cons = [s >= 1.0 for s in sigma.values()]
    for key in free:
        p = problem.parameter(key)
        lo, hi = sigma.get(f"design.{key}.min", one), sigma.get(f"design.{key}.max", one)
        cons += [variables[key] * lo >= p.lower, variables[key] <= p.upper * hi]
    v = _values(problem, variables)
    for name in present:
        req = problem.requirement(name)
        s = sigma.get(name, one)
        if name == "power":
            P_s, A, Q_o = v["P_s"], v["A"], v["Q_o"]
            sf = sigma.get("power.force", one)
            c = req.point_force / (sf * P_s * A) + req.required ** 2 * A ** 2 / (s ** 2 * Q_o ** 2) <= 1
        else:
            achieved = _exprs(v)[name]
            c = achieved * s >= req.required if req.sense == "min" else achieved <= req.required * s
        if not hasattr(c, "is_dgp"):  # a comparison of constants
            if not c:
                return None
            continue
        cons.append(c)
    objective = one
    for s in sigma.values():
        objective = objective * s
    prob = cp.Problem(cp.Minimize(objective), cons)
    if not prob.is_dgp():
        raise SizingError("static relaxation: not a geometric program")
    status = _solve(prob, "static relaxation")
    if status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
        if status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE, cp.UNBOUNDED):
            return None
        raise SizingError(f"static relaxation: unexpected GP status '{status}'")
    factors = {i: max(float(s.value), 1.0) for i, s in sigma.items()}
    return factors, {k: float(x.value) for k, x in variables.items()}
