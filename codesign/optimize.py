"""The co-design NLP: every requirement as a constraint, the leximin objective, IPOPT.

One parametric CasADi NLP is built per problem and reused for every solve:

* variables — each free parameter as a scaled logarithm ``u ∈ [0, 1]``
  (``ln p = ln lo + u (ln hi − ln lo)``), the level ``t``, the log of the
  unit-gain crossover ``ln Ω_c`` and one slack ``s_r ≥ 0`` per requirement;
* one row (or a frequency grid of rows) per requirement,
  ``ln margin_r + s_r ≥ a_r t + b_r``, written so that it is smooth everywhere:
  the power point as eq 7's posynomial, the phase margin at an explicit
  crossover (``|L(jΩ_c)| = 1``, margin ``atan(Ω_c/I) − atan(Ω_c/V)``), the
  resonance peak, the force bandwidth and the impedance on grids scaled to
  ``Ω_c``, the target bandwidth and the impedance band;
* objective ``−c t + Σ ρ_r s_r``.

The parameters ``a, b, c, ρ`` and the slack bounds turn the same solver into a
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

import casadi as ca
import numpy as np

from . import plant
from .leximin import LEVEL_CAP, Stage, leximin
from .metrics import Analysis, Design, evaluate
from .sizing import Sizing, size
from .spec import DESIGN_KEYS, Problem, Requirement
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

_SYMBOLS = {
    "spring_rate": "k_s",
    "piston_area": "A",
    "supply_pressure": "P_s",
    "valve_rated_flow": "Q_o",
    "valve_time_constant": "tau_v",
    "kappa": "kappa",
    "I": "I",
    "sensor_resolution": "delta",
}

# Frequency grids, as ratios to the frequency each is scaled to.
_PEAK_GRID = np.logspace(-2.0, 0.8, 36)  # × Ω_c
_BW_GRID = np.logspace(-2.0, 0.0, 16)  # × the target bandwidth
_IMP_GRID = np.logspace(-2.0, 0.0, 12)  # × the impedance band
_EXTRA = 4  # refinement slots per grid
_DENSE = 4000  # points of the dense check

#: Every constraint holds with this much log-margin to spare, so a solution
#: within IPOPT's tolerance still meets every requirement strictly.
BACKOFF = 1e-6

#: ``b`` of a row that must not bind: a log-margin of −50 always holds.
INACTIVE = -50.0

#: How far below its own stage's level a requirement may be held later.
_HOLD_TOL = 1e-9

_N_STARTS = 8  # Latin hypercube starts besides the GP's
_SEED = 20000  # fixed: the same task gives the same answer
_OK = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


class SolveError(RuntimeError):
    """The optimizer failed without an answer (not an infeasible task)."""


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
        if self.gains:
            out["gains"] = dict(self.gains)
        if self.infeasibility is not None:
            out["infeasibility"] = self.infeasibility.to_json()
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
# The NLP.
# ---------------------------------------------------------------------------


@dataclass
class _Rows:
    name: str
    start: int
    stop: int


class CoDesignNLP:
    """The parametric NLP of one problem, built once (see the module docstring).

    Parameters
    ----------
    problem : Problem
    virtual : tuple of Requirement
        Extra rows that are not requirements of the task: objectives of a
        Pareto front or of a window, inactive unless a caller uses them.
    """

    def __init__(self, problem: Problem, virtual: tuple[Requirement, ...] = ()):
        self.problem = problem
        self.free = [p for p in problem.parameters if not p.fixed]
        self.requirements = list(problem.requirements) + list(virtual)
        self.virtual = frozenset(r.name for r in virtual)
        self.solves = 0
        self._build()

    def base_ab(self) -> tuple[np.ndarray, np.ndarray]:
        """Row parameters with every requirement hard and every virtual row inactive."""
        a = np.zeros(self.n_req)
        b = np.array([INACTIVE if r.name in self.virtual else BACKOFF for r in self.requirements])
        return a, b

    def real(self, j: int) -> bool:
        return self.requirements[j].name not in self.virtual

    # -- construction -------------------------------------------------------
    def _build(self):
        problem = self.problem
        n_free, n_req = len(self.free), len(self.requirements)
        u = ca.SX.sym("u", n_free)
        t = ca.SX.sym("t")
        w_c = ca.SX.sym("w_c")
        s = ca.SX.sym("s", n_req)
        a = ca.SX.sym("a", n_req)
        b = ca.SX.sym("b", n_req)
        rho = ca.SX.sym("rho", n_req)
        c_t = ca.SX.sym("c_t")
        extra = {k: ca.SX.sym(f"extra_{k}", _EXTRA) for k in ("peak", "bw", "imp")}

        sym: dict[str, ca.SX] = {}
        for i, p in enumerate(self.free):
            lo, hi = math.log(p.lower), math.log(p.upper)
            sym[p.name] = ca.exp(lo + u[i] * (hi - lo))
        for p in problem.parameters:
            if p.fixed:
                sym[p.name] = ca.DM(p.value)
        k_s, A, P_s, Q_o = (sym[k] for k in ("spring_rate", "piston_area", "supply_pressure", "valve_rated_flow"))
        tau_v, kappa, I = sym["valve_time_constant"], sym["kappa"], sym["I"]
        delta = sym.get("sensor_resolution", ca.DM(1.0))
        power = problem.requirement("power")
        static = plant.static_expressions(k_s, A, P_s, Q_o, tau_v, power.point_force if power else 0.0, delta)
        omega_o, V = static["omega_o"], static["V"]
        W_c = ca.exp(w_c)

        def mag2(W, which):
            r = plant.response_expressions(kappa, I, V, W)
            return r[f"{which}_re"] ** 2 + r[f"{which}_im"] ** 2

        rows, g, lbg, ubg = [], [], [], []
        self._grids: dict[str, str] = {}  # requirement -> its grid's refinement slots

        def add(name, exprs):
            start = len(g)
            g.extend(exprs)
            lbg.extend([0.0] * len(exprs))
            ubg.extend([ca.inf] * len(exprs))
            rows.append(_Rows(name, start, len(g)))

        for j, req in enumerate(self.requirements):
            lvl = a[j] * t + b[j] - s[j]  # the log-margin this row must reach
            ln_req = math.log(req.required) if req.dimension != "decibel" else None
            name, metric = req.name, req.metric
            if metric == "max_force":
                add(name, [ca.log(P_s * A) - ln_req - lvl])
            elif metric == "no_load_speed":
                add(name, [ca.log(Q_o / A) - ln_req - lvl])
            elif metric == "omega_o":
                add(name, [ca.log(omega_o) - ln_req - lvl])
            elif metric == "force_resolution":
                add(name, [ln_req - ca.log(k_s * delta) - lvl])
            elif metric == "spring_travel":
                add(name, [ln_req - ca.log(P_s * A / k_s) - lvl])
            elif metric == "hydraulic_power":
                add(name, [ln_req - ca.log(P_s * Q_o) - lvl])
            elif metric == "spring_rate":
                add(name, [ca.log(k_s) - ln_req - lvl])
            elif metric == "speed_at_power_point":
                # v(F_p) ≥ v_p e^lvl on eq 7's curve, squared: a posynomial ≤ 1.
                add(name, [1.0 - req.point_force / (P_s * A) - (req.required * ca.exp(lvl) * A / Q_o) ** 2])
            elif metric == "phase_margin_deg":
                pm = ca.atan(W_c / I) - ca.atan(W_c / V)
                add(name, [pm - math.radians(req.required) * ca.exp(lvl)])
            elif metric == "resonance_peak_db":
                ratios = ca.vertcat(ca.DM(_PEAK_GRID), extra["peak"])
                ceiling = req.required * math.log(10.0) / 10.0
                add(name, [ceiling - 2.0 * lvl - ca.log(mag2(W_c * ratios[k], "T")) for k in range(ratios.numel())])
                self._grids[name] = "peak"
            elif metric == "closed_loop_bandwidth":
                target = req.required * ca.exp(lvl) / omega_o
                ratios = ca.vertcat(ca.DM(_BW_GRID), extra["bw"])
                add(name, [ca.log(2.0 * mag2(target * ratios[k], "T")) for k in range(ratios.numel())])
                self._grids[name] = "bw"
            elif metric == "impedance_peak":
                band = (req.band / omega_o) if req.band is not None else 1.0  # default band: up to ω_o
                ratios = ca.vertcat(ca.DM(_IMP_GRID), extra["imp"])
                add(name, [ln_req - ca.log(k_s) - 0.5 * ca.log(mag2(band * ratios[k], "Z")) - lvl
                           for k in range(ratios.numel())])
                self._grids[name] = "imp"
            else:  # pragma: no cover - the spec admits no other requirement
                raise SolveError(f"no NLP form for the metric '{metric}'")
        # The unit-gain crossover: ln|L(jΩ_c)|² = 0 (unique, |L| falls monotonically).
        crossover_row = len(g)
        g.append(ca.log(mag2(W_c, "L")))
        lbg.append(0.0)
        ubg.append(0.0)

        x = ca.vertcat(u, t, w_c, s)
        p = ca.vertcat(a, b, rho, c_t, extra["peak"], extra["bw"], extra["imp"])
        g = ca.vertcat(*g)
        f = -c_t * t + ca.dot(rho, s)
        opts = {
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "print_time": False,
            "ipopt.tol": 1e-10,
            "ipopt.constr_viol_tol": 1e-10,
            "ipopt.acceptable_tol": 1e-8,
            "ipopt.max_iter": 250,
            "ipopt.mu_strategy": "adaptive",
            "error_on_fail": False,
        }
        self.solver = ca.nlpsol("codesign", "ipopt", {"x": x, "f": f, "g": g, "p": p}, opts)
        self._dg_dt = ca.Function("dg_dt", [x, p], [ca.jacobian(g, t)])
        self._dg_ds = ca.Function("dg_ds", [x, p], [ca.jacobian(g, s)])
        self._design_of = ca.Function("design", [x], [ca.vertcat(*[sym[k] if k in sym else ca.DM(math.nan)
                                                                     for k in DESIGN_KEYS])])
        self.rows = rows
        self.lbg, self.ubg = np.array(lbg), np.array(ubg)
        self.crossover_row = crossover_row
        self.n_free, self.n_req = n_free, n_req
        self.nx = n_free + 2 + n_req
        self.extra = {"peak": np.array([0.3, 0.7, 1.5, 2.5]), "bw": np.array([0.2, 0.5, 0.8, 0.95]),
                      "imp": np.array([0.2, 0.5, 0.8, 0.95])}
        self._extra_next = {"peak": 0, "bw": 0, "imp": 0}

    # -- helpers ------------------------------------------------------------
    def index(self, name: str) -> int:
        return next(j for j, r in enumerate(self.requirements) if r.name == name)

    def to_u(self, values: Mapping[str, float]) -> np.ndarray:
        """Scaled log coordinates of a design (clipped into the bounds)."""
        out = []
        for p in self.free:
            lo, hi = math.log(p.lower), math.log(p.upper)
            out.append(min(max((math.log(values[p.name]) - lo) / (hi - lo), 0.0), 1.0))
        return np.array(out)

    def design(self, x: np.ndarray) -> dict[str, float]:
        vals = np.array(self._design_of(x)).ravel()
        return {k: float(v) for k, v in zip(DESIGN_KEYS, vals) if not math.isnan(v)}

    def x0(self, values: Mapping[str, float]) -> np.ndarray:
        """A full starting vector: the design, t = 0, the true crossover, zero slacks."""
        static = plant.static_expressions(values["spring_rate"], values["piston_area"], values["supply_pressure"],
                                          values["valve_rated_flow"], values["valve_time_constant"], 0.0, 1.0)
        V = float(static["V"])
        roots = plant.crossover_polynomial(values["kappa"], values["I"], V).roots()
        x_c = max(float(r.real) for r in roots if abs(r.imag) < 1e-9 * max(1.0, abs(r.real)))
        return np.concatenate([self.to_u(values), [0.0, 0.5 * math.log(x_c)], np.zeros(self.n_req)])

    def _params(self, a, b, rho, c_t):
        return np.concatenate([a, b, rho, [c_t], self.extra["peak"], self.extra["bw"], self.extra["imp"]])

    def _bounds(self, t_bounds, slack_ub):
        lbx = np.concatenate([np.zeros(self.n_free), [t_bounds[0], math.log(1e-4)], np.zeros(self.n_req)])
        ubx = np.concatenate([np.ones(self.n_free), [t_bounds[1], math.log(1e4)], slack_ub])
        return lbx, ubx

    def run(self, x0, a, b, *, rho=None, c_t=1.0, t_bounds=(-50.0, LEVEL_CAP), slack_ub=None, lam=None):
        """One IPOPT solve.  Returns (ok, status, x, lam_g, objective, params)."""
        rho = np.zeros(self.n_req) if rho is None else rho
        slack_ub = np.zeros(self.n_req) if slack_ub is None else slack_ub
        params = self._params(a, b, rho, c_t)
        lbx, ubx = self._bounds(t_bounds, slack_ub)
        x0 = np.clip(x0, lbx, ubx)
        args = dict(x0=x0, p=params, lbx=lbx, ubx=ubx, lbg=self.lbg, ubg=self.ubg)
        if lam is not None:
            args["lam_g0"] = lam
        sol = self.solver(**args)
        self.solves += 1
        status = self.solver.stats()["return_status"]
        x = np.array(sol["x"]).ravel()
        return status in _OK, status, x, np.array(sol["lam_g"]).ravel(), float(sol["f"]), params

    def requirement_multipliers(self, x, lam_g, params) -> tuple[dict[str, float], dict[str, float]]:
        """Per requirement: its share ``λ·|∂g/∂t|`` and ``dV/d(relaxation)`` = ``λ·∂g/∂s``."""
        lam = np.maximum(-lam_g, 0.0)  # CasADi: lower-bound multipliers are negative
        dt = np.array(self._dg_dt(x, params)).ravel()
        ds = np.array(self._dg_ds(x, params))
        share, sens = {}, {}
        for j, rows in enumerate(self.rows):
            sl = slice(rows.start, rows.stop)
            share[rows.name] = float(np.sum(lam[sl] * np.abs(dt[sl])))
            sens[rows.name] = float(np.sum(lam[sl] * ds[sl, j]))
        return share, sens

    # -- dense check and refinement -----------------------------------------
    def refine(self, x, params) -> bool:
        """Check the grid requirements on a dense grid; add the worst point where one fails.

        Returns True when a grid was refined (and the solve must be repeated).
        """
        refined = False
        values = self.design(x)
        for name, grid in self._grids.items():
            worst_ratio, worst = self._dense_worst(name, values, x, params)
            if worst < -1e-9:
                k = self._extra_next[grid] % _EXTRA
                self.extra[grid] = self.extra[grid].copy()
                self.extra[grid][k] = worst_ratio
                self._extra_next[grid] += 1
                refined = True
        return refined

    def _dense_worst(self, name, values, x, params):
        """Smallest row value of a grid requirement on a dense grid, and where (as a ratio)."""
        j = self.index(name)
        req = self.requirements[j]
        a, b = params[j], params[self.n_req + j]
        t, w_c, s_j = x[self.n_free], x[self.n_free + 1], x[self.n_free + 2 + j]
        lvl = a * t + b - s_j
        static = plant.static_expressions(values["spring_rate"], values["piston_area"], values["supply_pressure"],
                                          values["valve_rated_flow"], values["valve_time_constant"], 0.0, 1.0)
        omega_o, V = float(static["omega_o"]), float(static["V"])
        kappa, I = values["kappa"], values["I"]
        if req.metric == "resonance_peak_db":
            ratios = np.logspace(-3.0, 1.5, _DENSE)
            r = plant.response_expressions(kappa, I, V, math.exp(w_c) * ratios)
            vals = req.required * math.log(10.0) / 10.0 - 2.0 * lvl - np.log(r["T_re"] ** 2 + r["T_im"] ** 2)
        elif req.metric == "closed_loop_bandwidth":
            ratios = np.linspace(1e-3, 1.0, _DENSE)
            target = req.required * math.exp(lvl) / omega_o
            r = plant.response_expressions(kappa, I, V, target * ratios)
            vals = np.log(2.0 * (r["T_re"] ** 2 + r["T_im"] ** 2))
        else:
            ratios = np.linspace(1e-3, 1.0, _DENSE)
            band = (req.band / omega_o) if req.band is not None else 1.0
            r = plant.response_expressions(kappa, I, V, band * ratios)
            vals = (math.log(req.required) - math.log(values["spring_rate"])
                    - 0.5 * np.log(r["Z_re"] ** 2 + r["Z_im"] ** 2) - lvl)
        k = int(np.argmin(vals))
        return float(ratios[k]), float(vals[k])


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
        slacks = [sl for j, sl in enumerate(best[0][nlp.n_free + 2:]) if nlp.real(j)]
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


@dataclass(frozen=True)
class SpringWindow:
    """The spring rates the task allows around a design (the paper's steps 2–4).

    Attributes
    ----------
    bounds : tuple of (str, str, float)
        ``(requirement, "lower" or "upper", spring rate N/m)``: the static ones
        (ω_o floor, spring travel, force resolution) with the other parameters
        held, and the impedance ceiling with the PI gains re-tuned for each
        spring (``κ, I`` free) and the piston, valve and supply held.
    chosen : float
        The design's spring rate, N/m.
    limits : tuple of (float, float)
        The task's own bounds on the spring rate.
    """

    bounds: tuple[tuple[str, str, float], ...]
    chosen: float
    limits: tuple[float, float]

    @property
    def lower(self) -> float:
        return max([v for _, kind, v in self.bounds if kind == "lower"] + [self.limits[0]])

    @property
    def upper(self) -> float:
        return min([v for _, kind, v in self.bounds if kind == "upper"] + [self.limits[1]])


def spring_window(problem: Problem, analysis: Analysis) -> SpringWindow:
    """The spring window at ``analysis``'s design.

    The impedance ceiling is an NLP: the largest spring rate for which some PI
    tuning meets the impedance requirement and every dynamic requirement.
    """
    from .sizing import spring_bounds

    design = analysis.design.to_dict()
    p = problem.parameter("spring_rate")
    bounds = [(name, kind, value) for name, (kind, value) in spring_bounds(problem, design).items()]
    imp = problem.requirement("impedance")
    if imp is not None:
        static = {"large_force_bandwidth", "spring_travel", "force_resolution"}
        held = []
        for q in problem.parameters:
            if q.name in ("spring_rate", "kappa", "I"):
                held.append(q)
            else:
                held.append(replace(q, lower=design[q.name], upper=design[q.name], text=str(design[q.name])))
        sub = replace(problem, parameters=tuple(held),
                      requirements=tuple(r for r in problem.requirements if r.name not in static))
        if sub.parameter("spring_rate").fixed:
            return SpringWindow(tuple(bounds), analysis.design.spring_rate, (p.lower, p.upper))
        target = Requirement("window.spring_rate", "spring_rate", "min", analysis.design.spring_rate, "stiffness", "")
        nlp = CoDesignNLP(sub, (target,))
        a, b = nlp.base_ab()
        j = nlp.index(target.name)
        a[j], b[j] = 1.0, 0.0
        x0 = nlp.x0(design)
        ok, status, x, lam_g, fval, params = nlp.run(x0, a, b, t_bounds=(INACTIVE, 40.0))
        if ok:
            k_max = nlp.design(x)["spring_rate"]
            if k_max < p.upper * (1 - 1e-6):
                bounds.append(("impedance", "upper", k_max))
    return SpringWindow(tuple(bounds), analysis.design.spring_rate, (p.lower, p.upper))
