"""The co-design NLP builder: one parametric CasADi NLP per problem.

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
leximin stage, the feasibility phase or a relaxation; the driver that does so is
:mod:`codesign.optimize`.  :meth:`CoDesignNLP.refine` checks a design on a dense
frequency grid and refines the grids where the check fails.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

import casadi as ca
import numpy as np

from . import plant, plant_polar, scenarios
from .leximin import LEVEL_CAP
from .nlp_dense import dense_worst_ideal
from .nlp_structure import BUILT as _BUILT
from .nlp_structure import BUILT_MAX, structure_key, structure_values
from .nlp_structure import SHARED as _SHARED
from .spec import DESIGN_KEYS, PLANT_KEYS, Problem, Requirement

__all__ = ["CoDesignNLP", "SolveError", "BACKOFF", "INACTIVE", "SOLVED"]

# Frequency grids, as ratios to the frequency each is scaled to.
_PEAK_GRID = np.logspace(-2.0, 0.8, 36)  # × Ω_c
_BW_GRID = np.logspace(-2.0, 0.0, 16)  # × the target bandwidth
_IMP_GRID = np.logspace(-2.0, 0.0, 12)  # × the impedance band
_EXTRA = 4  # refinement slots per grid

#: Every constraint holds with this much log-margin to spare, so a solution
#: within IPOPT's tolerance still meets every requirement strictly.
BACKOFF = 1e-6

#: ``b`` of a row that must not bind: a log-margin of −50 always holds.
INACTIVE = -50.0

#: IPOPT statuses taken as a solution.
SOLVED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")

#: IPOPT statuses worth one more run from the point it stopped at.
_CONTINUE = ("Maximum_Iterations_Exceeded", "Restoration_Failed", "Error_In_Step_Computation",
             "Not_Enough_Degrees_Of_Freedom", "Search_Direction_Becomes_Too_Small")


_IPOPT = {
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


#: IPOPT started from a neighbouring solution's primal and dual point (a front's next ε): the barrier
#: starts small and the point is not pushed off its bounds, so a few iterations suffice.
_IPOPT_WARM = {**_IPOPT, "ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-6,
               "ipopt.warm_start_bound_push": 1e-9, "ipopt.warm_start_slack_bound_push": 1e-9,
               "ipopt.warm_start_mult_bound_push": 1e-9}

#: IPOPT screening one start of a multi-start (:meth:`CoDesignNLP.run` with ``screen``): the cold
#: solve's path, stopped after a few iterations or at a loose tolerance.  It only says whether the
#: start may beat the best found; a start that may is solved again in full from the same point,
#: so every answer still comes from the cold solve at ``tol`` 1e-10.
_IPOPT_SCREEN = {**_IPOPT, "ipopt.max_iter": 12, "ipopt.tol": 1e-5, "ipopt.constr_viol_tol": 1e-5,
                 "ipopt.acceptable_tol": 1e-4}


#: IPOPT on one Latin hypercube start of the first leximin stage or of the feasibility phase
#: (:meth:`CoDesignNLP.run` with ``hypercube``): the cold solve, stopped once it has spent more than
#: 60 successive iterations in its restoration phase.  Such a start is lost in a region where the rows
#: cannot be met: on every shipped task, every first-stage run that reached a solution left
#: restoration within 32 successive iterations, while the completed plant's lost starts stayed there
#: for 200-243 iterations and then failed anyway (benchmarks/nlp_stats.py); in the feasibility phase
#: of the infeasible points of the completed plant's sweep, a start so stopped failed by default too,
#: or ended where another start ended (tests/test_feasibility_resto.py).  The first start (the GP's)
#: and every other solve keep IPOPT's default.
_IPOPT_HYPERCUBE = {**_IPOPT, "ipopt.max_resto_iter": 60}


class SolveError(RuntimeError):
    """The optimizer failed without an answer (not an infeasible task)."""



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
        self._full = scenarios.is_extended(problem, {p.name: 1.0 for p in problem.parameters})
        key = structure_key(self)
        hit = _BUILT.get(key)
        if hit is None:
            self._build()
            if len(_BUILT) >= BUILT_MAX:
                _BUILT.pop(next(iter(_BUILT)))
            # The problem rides along so that an id() in the key is never reused while the entry lives.
            _BUILT[key] = ({k: getattr(self, k) for k in _SHARED if hasattr(self, k)},
                          {k: v.copy() for k, v in self.extra.items()}, problem)
        else:
            shared, extra, _ = hit
            self.__dict__.update(shared)
            self.extra = {k: v.copy() for k, v in extra.items()}
            _BUILT[key] = _BUILT.pop(key)  # most recently used last
        self._extra_next = {k: 0 for k in self.extra}
        self._q = structure_values(self)

    def base_ab(self) -> tuple[np.ndarray, np.ndarray]:
        """Row parameters with every requirement hard and every virtual row inactive."""
        a = np.zeros(self.n_req)
        b = np.array([INACTIVE if r.name in self.virtual else BACKOFF for r in self.requirements])
        return a, b

    def real(self, j: int) -> bool:
        return self.requirements[j].name not in self.virtual

    # -- construction -------------------------------------------------------
    def _build(self):
        """The paper's NLP, or the completed plant's on every instance (:mod:`codesign.nlp_full`)."""
        self._design_keys = DESIGN_KEYS
        self._n_extra = 0
        if self._full:
            self._build_full()
        else:
            self._build_ideal()

    def _compile(self, x, g, p, q, sym, t, s, rho, c_t):
        """The solver and its helper functions, the same for either builder: maximise the level
        ``c_t·t`` less the slack penalty ``ρ·s``; the design keys are ``self._design_keys``."""
        f = -c_t * t + ca.dot(rho, s)
        self._nlp = {"x": x, "f": f, "g": g, "p": p}
        self.solver = ca.nlpsol("codesign", "ipopt", self._nlp, _IPOPT)
        # The option variants, built on first use (warm_solver, screen_solver) and shared like the solver.
        self._warm_solver: dict[str, object] = {}  # and the threads' instances
        self._dg_dt = ca.Function("dg_dt", [x, p], [ca.jacobian(g, t)])
        self._dg_ds = ca.Function("dg_ds", [x, p], [ca.jacobian(g, s)])
        self._design_of = ca.Function("design", [x, q], [ca.vertcat(*[sym[k] if k in sym else ca.DM(math.nan)
                                                                        for k in self._design_keys])])

    def _build_full(self):
        from .nlp_full import DenseRow, build_full, full_symbols

        n_free, n_req = len(self.free), len(self.requirements)
        u, t, w_c = ca.SX.sym("u", n_free), ca.SX.sym("t"), ca.SX.sym("w_c")
        s, a, b, rho = (ca.SX.sym(n, n_req) for n in ("s", "a", "b", "rho"))
        c_t = ca.SX.sym("c_t")
        slots = ("peak", "bw", "imp", "stab", "gm", "pass")
        extra = {k: ca.SX.sym(f"extra_{k}", _EXTRA) for k in slots}
        sym, q, q_req = full_symbols(self, u)  # the values as parameters: one build per structure
        built = build_full(self, sym, t, w_c, s, a, b, extra, q_req)
        x = ca.vertcat(u, t, w_c, s, *built["extra_x"])
        p = ca.vertcat(a, b, rho, c_t, *[extra[k] for k in slots], q)
        g = ca.vertcat(*built["g"])
        self._design_keys = (*DESIGN_KEYS, *PLANT_KEYS)
        self._compile(x, g, p, q, sym, t, s, rho, c_t)
        self._dense = {name: (DenseRow(f"dense_{k}", x, p, r, make), rng)
                       for k, (name, (make, r, rng)) in enumerate(built["dense"].items())}
        self._grids = built["grids"]
        self._has_w180 = built["w_180"]
        self.rows = built["rows"]
        self.lbg, self.ubg = np.array(built["lbg"]), np.array(built["ubg"])
        self.crossover_row = len(built["lbg"]) - 1
        self.n_free, self.n_req = n_free, n_req
        self._n_extra = len(built["extra_x"])
        self.nx = n_free + 2 + n_req + self._n_extra
        ratios = {"peak": [0.3, 0.7, 1.5, 2.5], "bw": [0.2, 0.5, 0.8, 0.95], "imp": [0.2, 0.5, 0.8, 0.95],
                  "stab": [2.0, 5.0, 20.0, 100.0], "gm": [1.5, 3.0, 10.0, 50.0], "pass": [0.2, 0.5, 0.8, 0.95]}
        self.extra = {k: np.array(ratios[k]) for k in slots}

    def _build_ideal(self):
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

        # The values of this structure (nlp_structure.structure_values): ln of each fixed value, ln of each free
        # parameter's bounds, then each requirement's bound and its power point force or band.
        n_q = sum(1 if p.fixed else 2 for p in problem.parameters) + 2 * n_req
        q = ca.SX.sym("q", n_q)
        sym: dict[str, ca.SX] = {}
        k, i = 0, 0
        for p in problem.parameters:
            if p.fixed:
                sym[p.name] = ca.exp(q[k])
                k += 1
            else:
                sym[p.name] = ca.exp(q[k] + u[i] * (q[k + 1] - q[k]))
                k, i = k + 2, i + 1
        q_req = [(q[k + 2 * j], q[k + 2 * j + 1]) for j in range(n_req)]
        k_s, A, P_s, Q_o = (sym[k] for k in ("spring_rate", "piston_area", "supply_pressure", "valve_rated_flow"))
        tau_v, kappa, I = sym["valve_time_constant"], sym["kappa"], sym["I"]
        delta = sym.get("sensor_resolution", ca.DM(1.0))
        static = plant.static_expressions(k_s, A, P_s, Q_o, tau_v, 0.0, delta)  # ω_o and V only
        omega_o, V = static["omega_o"], static["V"]
        W_c = ca.exp(w_c)

        def ln_mag2(W, which):
            # ln|T|², ln|Z/k_s|² or ln|L|² as sums of logs (plant_polar.ideal_log_mag2): the value of
            # ln(re² + im²) through the complex division, to rounding, at 40 % of the Hessian's nodes.
            return plant_polar.ideal_log_mag2(kappa, I, V, W, which)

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
            required, aux = q_req[j]
            ln_req = ca.log(required) if req.dimension != "decibel" else None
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
            elif metric == "spring_rate":  # a window's end: "min" pushes the spring up, "max" down
                sign = 1.0 if req.sense == "min" else -1.0
                add(name, [sign * (ca.log(k_s) - ln_req) - lvl])
            elif metric == "speed_at_power_point":
                # v(F_p) ≥ v_p e^lvl on eq 7's curve, squared: a posynomial ≤ 1.
                add(name, [1.0 - aux / (P_s * A) - (required * ca.exp(lvl) * A / Q_o) ** 2])
            elif metric == "phase_margin_deg":
                pm = ca.atan(W_c / I) - ca.atan(W_c / V)
                add(name, [pm - required * (math.pi / 180.0) * ca.exp(lvl)])
            elif metric == "resonance_peak_db":
                ratios = ca.vertcat(ca.DM(_PEAK_GRID), extra["peak"])
                ceiling = required * (math.log(10.0) / 10.0)
                add(name, [ceiling - 2.0 * lvl - ln_mag2(W_c * ratios[k], "T") for k in range(ratios.numel())])
                self._grids[name] = "peak"
            elif metric == "closed_loop_bandwidth":
                target = required * ca.exp(lvl) / omega_o
                ratios = ca.vertcat(ca.DM(_BW_GRID), extra["bw"])
                add(name, [math.log(2.0) + ln_mag2(target * ratios[k], "T") for k in range(ratios.numel())])
                self._grids[name] = "bw"
            elif metric == "impedance_peak":
                band = (aux / omega_o) if req.band is not None else 1.0  # default band: up to ω_o
                ratios = ca.vertcat(ca.DM(_IMP_GRID), extra["imp"])
                add(name, [ln_req - ca.log(k_s) - 0.5 * ln_mag2(band * ratios[k], "Z") - lvl
                           for k in range(ratios.numel())])
                self._grids[name] = "imp"
            elif metric.startswith("duty_"):  # issue 15: the cycle's rows (codesign.duty)
                from .duty import nlp_rows

                add(name, nlp_rows(problem.duty_cycle, metric, required, {
                    "k_s": k_s, "A": A, "P_s": P_s, "Q_o": Q_o, "kappa": kappa, "I": I, "V": V,
                    "omega_o": omega_o}, lvl))
            else:  # pragma: no cover - the spec admits no other requirement
                raise SolveError(f"no NLP form for the metric '{metric}'")
        # The unit-gain crossover: ln|L(jΩ_c)|² = 0 (unique, |L| falls monotonically).
        crossover_row = len(g)
        g.append(ln_mag2(W_c, "L"))
        lbg.append(0.0)
        ubg.append(0.0)

        x = ca.vertcat(u, t, w_c, s)
        p = ca.vertcat(a, b, rho, c_t, extra["peak"], extra["bw"], extra["imp"], q)
        g = ca.vertcat(*g)
        self._compile(x, g, p, q, sym, t, s, rho, c_t)
        self.rows = rows
        self.lbg, self.ubg = np.array(lbg), np.array(ubg)
        self.crossover_row = crossover_row
        self.n_free, self.n_req = n_free, n_req
        self.nx = n_free + 2 + n_req
        self.extra = {"peak": np.array([0.3, 0.7, 1.5, 2.5]), "bw": np.array([0.2, 0.5, 0.8, 0.95]),
                      "imp": np.array([0.2, 0.5, 0.8, 0.95])}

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
        vals = np.array(self._design_of(x, self._q)).ravel()
        out = {k: float(v) for k, v in zip(self._design_keys, vals) if not math.isnan(v)}
        # A fixed value exactly as given (the NLP carries its logarithm: exp(ln v) may differ in the last bit).
        out.update({p.name: p.value for p in self.problem.parameters if p.fixed and p.name in out})
        return out

    def x0(self, values: Mapping[str, float]) -> np.ndarray:
        """A full starting vector: the design, t = 0, the true crossover, zero slacks."""
        if self._full:
            from .nlp_full import full_x0

            w_c, w_180 = full_x0(self, values)
            return np.concatenate([self.to_u(values), [0.0, w_c[0]], np.zeros(self.n_req), w_c[1:], w_180])
        static = plant.static_expressions(values["spring_rate"], values["piston_area"], values["supply_pressure"],
                                          values["valve_rated_flow"], values["valve_time_constant"], 0.0, 1.0)
        V = float(static["V"])
        roots = plant.crossover_polynomial(values["kappa"], values["I"], V).roots()
        x_c = max(float(r.real) for r in roots if abs(r.imag) < 1e-9 * max(1.0, abs(r.real)))
        return np.concatenate([self.to_u(values), [0.0, 0.5 * math.log(x_c)], np.zeros(self.n_req)])

    def _params(self, a, b, rho, c_t):
        return np.concatenate([a, b, rho, [c_t], *self.extra.values(), self._q])

    def _bounds(self, t_bounds, slack_ub):
        # The completed plant's further crossovers (after the slacks) span more decades: its resonances.
        n = self._n_extra
        lbx = np.concatenate([np.zeros(self.n_free), [t_bounds[0], math.log(1e-4)], np.zeros(self.n_req),
                              np.full(n, math.log(1e-4))])
        ubx = np.concatenate([np.ones(self.n_free), [t_bounds[1], math.log(1e4)], slack_ub, np.full(n, math.log(1e6))])
        return lbx, ubx

    def _variant(self, name: str, options: dict):
        """The same NLP under other IPOPT options, on the cold solver's own derivative functions.

        Handed ``grad_f``, ``jac_g`` and ``hess_lag``, ``nlpsol`` skips deriving them
        again (0.02 s instead of 0.08–0.15 s on the paper's NLP); they are the same
        CasADi functions, so the variant's iterates are those of one built afresh.
        """
        derived = {k: self.solver.get_function(f) for k, f in
                   (("grad_f", "nlp_grad_f"), ("jac_g", "nlp_jac_g"), ("hess_lag", "nlp_hess_l"))}
        return ca.nlpsol(name, "ipopt", self._nlp, {**options, **derived})

    def warm_solver(self):
        """The same NLP with IPOPT's warm-start options (see :data:`_IPOPT_WARM`), built once per structure."""
        if "warm" not in self._warm_solver:
            self._warm_solver["warm"] = self._variant("codesign_warm", _IPOPT_WARM)
        return self._warm_solver["warm"]

    def screen_solver(self):
        """The same NLP with the screening options (see :data:`_IPOPT_SCREEN`), built once per structure."""
        if "screen" not in self._warm_solver:
            self._warm_solver["screen"] = self._variant("codesign_screen", _IPOPT_SCREEN)
        return self._warm_solver["screen"]

    def hypercube_solver(self):
        """The same NLP with a hypercube start's options (see :data:`_IPOPT_HYPERCUBE`), built once per structure."""
        if "hypercube" not in self._warm_solver:
            self._warm_solver["hypercube"] = self._variant("codesign_hypercube", _IPOPT_HYPERCUBE)
        return self._warm_solver["hypercube"]

    def run(self, x0, a, b, *, rho=None, c_t=1.0, t_bounds=(-50.0, LEVEL_CAP), slack_ub=None, lam=None,
            u_bounds=None, warm=None, warm_x=None, screen=False, hypercube=False):
        """One IPOPT solve.  Returns (ok, status, x, lam_g, objective, params).

        ``screen``: a few iterations only, on :meth:`screen_solver` (no warm
        start, no continuation): ``status`` is ``Maximum_Iterations_Exceeded``
        when the start is still on its way, and ``ok`` says the loose tolerance
        was met, not the solve's.

        ``hypercube``: a Latin hypercube start of a multi-start, on :meth:`hypercube_solver`: a run
        that IPOPT stopped in its restoration phase (``Maximum_Iterations_Exceeded`` before the
        iteration limit) is not continued.

        ``warm`` (``lam_g``, ``lam_x`` of a neighbouring solve) starts IPOPT from
        that dual point too, on :meth:`warm_solver`, and from ``warm_x`` rather
        than ``x0`` when given (a point predicted from the neighbours); should the
        warm solve not succeed, the ordinary cold solve from ``x0`` follows.

        ``u_bounds`` (lower, upper arrays) replaces the box ``0 ≤ u ≤ 1`` of the
        free parameters: beyond it the log-linear map extrapolates, which moves a
        parameter past its task bounds (how a bound's relaxation is found).  An
        iteration limit or a failed restoration is continued once from where
        IPOPT stopped before the status is returned; the bound multipliers of
        the last solve are left in ``last_lam_x``.  Every solver call is
        guarded against a second thread (:func:`codesign.parallel.exclusive`).
        """
        from .parallel import exclusive

        rho = np.zeros(self.n_req) if rho is None else rho
        slack_ub = np.zeros(self.n_req) if slack_ub is None else slack_ub
        params = self._params(a, b, rho, c_t)
        lbx, ubx = self._bounds(t_bounds, slack_ub)
        if u_bounds is not None:
            lbx[:self.n_free], ubx[:self.n_free] = u_bounds
        x0 = np.clip(x0, lbx, ubx)
        args = dict(x0=x0, p=params, lbx=lbx, ubx=ubx, lbg=self.lbg, ubg=self.ubg)
        if lam is not None:
            args["lam_g0"] = lam
        from . import interrupt

        plan = [(self.screen_solver() if screen else self.hypercube_solver() if hypercube else self.solver, args)]
        if screen:
            warm = None
        if warm is not None and np.all(np.isfinite(warm[0])) and np.all(np.isfinite(warm[1])):
            start = x0 if warm_x is None else np.clip(warm_x, lbx, ubx)
            plan.insert(0, (self.warm_solver(), dict(args, x0=start, lam_g0=warm[0], lam_x0=warm[1])))
        continued, k = False, 0
        while k < len(plan):
            solver, kwargs = plan[k]
            k += 1
            with interrupt.watch(), exclusive(solver):
                try:
                    sol = solver(**kwargs)
                    status = solver.stats()["return_status"]
                    # Converted inside the watch: a SIGINT landing in CasADi's DM → numpy
                    # conversion surfaces as a SystemError too.
                    x = np.array(sol["x"]).ravel()
                    lam_x = np.array(sol["lam_x"]).ravel()
                    lam_g = np.array(sol["lam_g"]).ravel()
                    f = float(sol["f"])
                except SystemError:
                    # A SIGINT landing while CasADi hands the result back surfaces as a SystemError.
                    interrupt.check()
                    raise
            self.solves += 1
            interrupt.check(status)  # CasADi turns Ctrl-C inside IPOPT into a return status: raise it again
            finite = bool(np.all(np.isfinite(x)))
            if k < len(plan):  # the warm start: kept if it succeeded, else the cold solve from x0
                if status in SOLVED and finite:
                    break
                continue
            if status in SOLVED or status not in _CONTINUE or not finite or continued or screen:
                break
            if hypercube and solver.stats()["iter_count"] < _IPOPT_HYPERCUBE["ipopt.max_iter"]:
                break  # stopped in restoration, not by the iteration limit: a lost start
            continued = True
            more = dict(kwargs, x0=np.clip(x, lbx, ubx))
            more.pop("lam_g0", None)
            plan.append((self.solver, more))
        self.last_lam_x = lam_x
        return status in SOLVED, status, x, lam_g, f, params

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

        The point added is the local minimum of the row polished off the dense
        grid, so a resonance peak is caught where it is, not next to it.  It
        takes the slot whose row has the most slack at this design: the slots
        gather around a peak that moves from round to round instead of leaving it.

        Returns True when a grid was refined (and the solve must be repeated).
        """
        refined = False
        values = self.design(x)
        for name, grid in self._grids.items():
            worst_ratio, worst, at_slots = self._dense_worst(name, values, x, params, self.extra[grid])
            if worst < -1e-9:
                slots = self.extra[grid].copy()
                slots[int(np.argmax(at_slots))] = worst_ratio
                self.extra[grid] = slots
                refined = True
        return refined

    def _dense_worst(self, name, values, x, params, slots=None, polish=False):
        """Smallest row value of a grid requirement on a dense grid, and where (as a ratio).

        The dense grid's minimum is polished between its neighbours
        (:func:`codesign.nlp_dense.polish_min`), so the value is the row's true minimum to ~1e-12 —
        unless the grid finds the row clearly met (:func:`codesign.nlp_dense.clearly_met`), where the
        polish could not bring the value near zero and the grid's minimum is
        returned (the refinement asks only whether the row fails); ``polish``
        polishes always.  With ``slots`` (ratios), the row's values there are
        returned third.
        """
        if self._full:  # the completed plant's rows have their own dense check
            from .nlp_full import dense_worst_full

            return dense_worst_full(self, name, x, params, slots)
        return dense_worst_ideal(self, name, values, x, params, slots, polish)
