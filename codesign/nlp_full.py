"""The NLP rows of the completed plant, on every plant instance of the design.

:class:`codesign.nlp.CoDesignNLP` builds the paper's model with
:meth:`~codesign.nlp.CoDesignNLP._build_ideal` (the first wave's NLP, its
log-magnitudes as sums of logs since issue 17) and a task that uses the
completed plant here.  The variables are those of
the ideal NLP, ``[u, t, ln W_c, s]``, followed by the crossover of every
further instance and, with a gain-margin requirement, each instance's phase
crossover ``ln W_180`` (``∠L = −180°``).  The problem's numbers (fixed values,
free bounds, requirement bounds) are parameters (:func:`full_symbols`), so
one build serves every problem of a structure.  Every requirement's rows are the
rows of each instance in turn (contiguous), so its margin is the worst over
instances.  Per instance:

* the unit-gain crossover ``|L(jW_c)| = 1`` and the phase margin there from
  the loop's continuous phase (:func:`codesign.plant.loop_phase`);
* gain stabilisation: ``|L| < 1`` on a grid above the crossover and around
  each resonance (the oil column's, the valve's), so the explicit crossover
  is the only one and its margin is the smallest;
* the gain margin: ``|L| ≤ 10^{−g/20}`` from ``W_180`` up, and at the
  resonances above it (a lightly damped resonance whose phase has passed
  −180° makes another phase crossover there);
* passivity: ``ln(1 + Re Z_m/|Z_m|) ≥ 0`` on a grid over the passive band;
* the resonance peak, force bandwidth and impedance on grids scaled as in the
  ideal NLP, and the peak also around each resonance.

Each grid requirement has a dense check (:func:`dense_worst_full`): the same
row (one builder, :class:`_GridRows`, writes it for the NLP and for the check)
evaluated in numpy on the design's numbers over the dense ratios, so the
refinement of :meth:`CoDesignNLP.refine` works unchanged.

The rows are written for IPOPT's exact Hessian (issue 17): ``|L|`` as the sum
of its factors' log-magnitudes and everything through ``1 + L`` from ``L`` in
polar form (:mod:`codesign.plant_polar`), the same values as the complex
products of :func:`codesign.plant.full_response_expressions` at about half
the Hessian's cost.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from . import loopshape, plant, plant_polar, scenarios
from .spec import DESIGN_KEYS, PLANT_KEYS

__all__ = ["REQUIREMENT_NUMBERS", "DenseRow", "build_full", "dense_worst_full", "full_symbols", "full_x0",
           "requirement_numbers", "structure_key", "structure_values"]

_PEAK_GRID = np.logspace(-1.5, 1.0, 20)  # × W_c
_BW_GRID = np.logspace(-2.0, 0.0, 10)  # × the target bandwidth
_IMP_GRID = np.logspace(-2.0, 0.0, 8)  # × the band
_PASS_GRID = np.logspace(-2.0, 0.0, 10)  # × the passive band
_STAB_GRID = np.logspace(math.log10(1.3), 2.5, 12)  # × W_c: no other crossover
_GM_GRID = np.logspace(0.0, 2.5, 10)  # × W_180
_RES_GRID = np.array([0.8, 0.93, 0.98, 1.0, 1.02, 1.07, 1.2])  # × each resonance
_DENSE = 4000
_DENSE_RATIOS: dict = {}  # (lo, hi) of a dense check -> its ratios
_LAG_KEYS = ("Wv", "Wh", "th", "td")


def _softplus(x, sharp=30.0):
    return ca.log(1.0 + ca.exp(sharp * x)) / sharp


def _instances(values, problem=None):
    """Per instance: its name, eq 12's groups, the extended groups, ω_o and the static expressions."""
    out = []
    for inst in scenarios.instances(problem, values):
        v = inst.values
        static = plant.static_expressions(v["spring_rate"], v["piston_area"], v["supply_pressure"],
                                          v["valve_rated_flow"], v["valve_time_constant"], 0.0, 1.0)
        omega_o, V = static["omega_o"], static["V"]
        groups = plant.extended_groups(v, omega_o, v["spring_rate"], v.get("oil_stiffness"))
        out.append((inst.name, v, v["kappa"], v["I"], V, groups, omega_o))
    return out


#: The numbers of a requirement the rows read (:func:`requirement_numbers`), in this order.
REQUIREMENT_NUMBERS = ("ln_required", "required", "point_force", "band", "radians", "floor", "ceiling")


def requirement_numbers(req) -> tuple[float, ...]:
    """The numbers of ``req`` the completed plant's rows read, as :data:`REQUIREMENT_NUMBERS` (0 where unused).

    Computed here in Python as the rows once computed them, so the NLP that takes
    them as parameters (one build per structure, :mod:`codesign.nlp_structure`)
    evaluates bit for bit what the NLP with them as constants did.
    """
    r = req.required
    ln_req = math.log(r) if req.dimension != "decibel" and r > 0 else 0.0
    return (ln_req, r, req.point_force if req.point_force is not None else 0.0,
            req.band if req.band is not None else 0.0, math.radians(r), r * math.log(10.0) / 20.0,
            r * math.log(10.0) / 10.0)


def _numbers(req, q=None) -> dict:
    """The requirement's numbers by name: symbols ``q`` (its slice of the NLP's parameters) or plain numbers."""
    vals = requirement_numbers(req) if q is None else [q[k] for k in range(len(REQUIREMENT_NUMBERS))]
    return dict(zip(REQUIREMENT_NUMBERS, vals))


class _GridRows:
    """The grid requirements' rows on a design's instances: symbolic for the NLP, numeric for its dense check.

    ``insts`` as :func:`_instances` gives them, ``w_cs`` each instance's log crossover and ``w_180``
    each one's log phase crossover (None where it has none): CasADi expressions when building the NLP,
    floats when checking a design, so the dense check evaluates the very rows the NLP imposes (in
    numpy, over the dense ratios at once) instead of a CasADi map of them.
    """

    def __init__(self, insts, w_cs, w_180, symbolic: bool):
        self.insts, self.w_cs, self.w_180 = insts, w_cs, w_180
        self.log, self.exp = (ca.log, ca.exp) if symbolic else (np.log, np.exp)

    def lnL2(self, i, W):
        # ln|L|² as the sum of its factors' logs: the gain rows need no phase, and this costs the
        # Hessian a fraction of ln(L_re² + L_im²) through the complex products (the same value).
        _, _, kappa, I, V, groups, _ = self.insts[i]
        return plant_polar.loop_gain_log2(kappa, I, V, groups, W)

    def polar(self, i, W):
        _, _, kappa, I, V, groups, _ = self.insts[i]
        return plant_polar.polar_response(kappa, I, V, groups, W)

    def spec(self, req, lvl, which, nums=None):
        """``(slot, base grid, scale_of, row_of, res, dense range)`` of a grid requirement on the
        instances ``which``: its rows are ``row_of(i, W, relax)`` at ``W = scale_of(i)·ρ``, and around
        each resonance when ``res`` (``relax`` there; the NLP only).  None for a requirement without a grid.
        ``nums``: the requirement's numbers (:func:`_numbers`), its own by default."""
        log, exp, metric = self.log, self.exp, req.metric
        nums = _numbers(req) if nums is None else nums
        w_cs, w_180, insts = self.w_cs, self.w_180, self.insts
        if metric == "phase_margin_deg":
            def stab(i, W, relax):
                row = -self.lnL2(i, W)
                if relax:  # a resonance below the crossover has |L| > 1 legitimately
                    row = row + 20.0 * _softplus(ca.log(1.3 * ca.exp(w_cs[i])) - ca.log(W))
                return row

            return "stab", _STAB_GRID, lambda i: exp(w_cs[i]), stab, True, (1.3, 1e4)
        if metric == "gain_margin_db":
            floor = nums["floor"]

            def gm_row(i, W, relax):
                row = -0.5 * self.lnL2(i, W) - floor - lvl
                if relax:  # a resonance below the phase crossover is not bounded by the gain margin
                    row = row + 20.0 * _softplus(w_180[i] - ca.log(W))
                return row

            return "gm", _GM_GRID, lambda i: exp(w_180[i]), gm_row, True, (1.0, 1e4)
        if metric == "passivity_index":
            def pass_row(i, W, relax):
                return log(1.0 + self.polar(i, W)["index"]) - lvl

            # The index tends to 0 towards 0 Hz, so the check starts where the grid does.
            return "pass", _PASS_GRID, lambda i: nums["band"] / insts[i][6], pass_row, False, (1e-2, 1.0)
        if metric == "resonance_peak_db":
            ceiling = nums["ceiling"]
            return ("peak", _PEAK_GRID, lambda i: exp(w_cs[i]),
                    lambda i, W, relax: ceiling - 2.0 * lvl - self.polar(i, W)["lnT2"], True, (1e-3, 1e4))
        if metric == "closed_loop_bandwidth":
            return ("bw", _BW_GRID, lambda i: nums["required"] * exp(lvl) / insts[i][6],
                    lambda i, W, relax: math.log(2.0) + self.polar(i, W)["lnT2"], False, (1e-3, 1.0))
        if metric == "impedance_peak":
            ln_req = nums["ln_required"]
            return ("imp", _IMP_GRID, lambda i: (nums["band"] / insts[i][6]) if req.band is not None else 1.0,
                    lambda i, W, relax: ln_req - log(insts[i][1]["spring_rate"]) - 0.5 * self.polar(i, W)["lnZ2"]
                    - lvl, False, (1e-3, 1.0))
        return None


def full_symbols(nlp, u):
    """The design's values as CasADi expressions of the free parameters ``u`` and the structure's values ``q``.

    ``q`` (:func:`structure_values`): each fixed value as it is, each free parameter's
    log bounds, then each requirement's :data:`REQUIREMENT_NUMBERS`; every number of the
    problem that is not structural is a parameter, so problems that differ only there
    (sweep points, catalog candidates, a front's or a window's references) share one build.
    Returns ``(sym, q, q_req)``.
    """
    n_q = sum(1 if p.fixed else 2 for p in nlp.problem.parameters) + len(REQUIREMENT_NUMBERS) * len(nlp.requirements)
    q = ca.SX.sym("q", n_q)
    sym, k, i = {}, 0, 0
    for p in nlp.problem.parameters:
        if p.fixed:
            sym[p.name] = q[k]
            k += 1
        else:
            sym[p.name] = ca.exp(q[k] + u[i] * (q[k + 1] - q[k]))
            k, i = k + 2, i + 1
    n = len(REQUIREMENT_NUMBERS)
    q_req = [q[k + n * j:k + n * (j + 1)] for j in range(len(nlp.requirements))]
    return sym, q, q_req


def structure_values(nlp) -> np.ndarray:
    """The values of ``q`` (:func:`full_symbols`) for this problem."""
    out = []
    for p in nlp.problem.parameters:
        out += [p.value] if p.fixed else [math.log(p.lower), math.log(p.upper)]
    for r in nlp.requirements:
        out += list(requirement_numbers(r))
    return np.array(out, dtype=float)


def structure_key(nlp) -> tuple:
    """What the completed plant's built NLP depends on beyond ``q``: the parameters (which are fixed
    and which present: the terms and groups), the requirements' kinds, the tolerance scenarios
    (their factors are constants), a duty cycle's content and bound (its rows' constants)."""
    from .nlp_structure import cycle_fingerprint

    problem = nlp.problem
    reqs = []
    for r in nlp.requirements:
        row = (r.name, r.metric, r.sense, r.dimension, r.band is None, r.point_force is None,
               getattr(r, "forces", None), r.required > 0)
        if r.metric.startswith("duty_"):
            row += (r.required, cycle_fingerprint(problem.duty_cycle))
        reqs.append(row)
    params = tuple((p.name, p.fixed) for p in problem.parameters)
    return ("full", params, tuple(reqs), tuple(nlp.virtual), repr(problem.tolerances), repr(problem.scenarios))


class DenseRow:
    """A grid requirement's row at one ratio as a CasADi Function of ``(x, p, ρ)``, built on first use.

    The dense check evaluates the rows in numpy (:func:`dense_worst_full`); this Function, the
    row as the NLP's expression graph, is the tests' oracle for it, so a build does not pay for it.
    """

    def __init__(self, name: str, x, p, rho, make):
        self._args, self._make, self._fn = (name, x, p, rho), make, None

    def function(self) -> ca.Function:
        if self._fn is None:
            name, x, p, rho = self._args
            self._fn = ca.Function(name, [x, p, rho], [self._make()])
        return self._fn

    def map(self, n: int) -> ca.Function:
        return self.function().map(n)

    def __call__(self, *args):
        return self.function()(*args)


def _lagged(insts) -> list[bool]:
    """Per instance: a lag beyond the paper's loop (valve stage, oil resonance, hold, delay), so a phase crossover."""
    return [any(k in inst[5] for k in _LAG_KEYS) for inst in insts]


def build_full(nlp, sym, t, w_c, s, a, b, extra_syms, q_req=None):
    """Rows, structural rows and extra variables of the completed plant (see the module docstring).

    ``q_req``: per requirement, its numbers (:data:`REQUIREMENT_NUMBERS`) as symbols, so one
    build serves every problem of the structure; the requirements' own numbers as constants by default.

    Returns
    -------
    dict
        ``g, lbg, ubg`` (row expressions and bounds), ``rows`` (per requirement, contiguous),
        ``extra_x`` (the variables after the slacks), ``grids`` (requirement → refinement slot),
        ``dense`` (requirement → (a callable giving the row at ratio ``rho`` over the instances, ``rho``,
        dense range)).
    """
    from .nlp import _Rows  # the builder's row record

    insts = _instances(dict(sym), nlp.problem)
    has_gm = any(r.metric == "gain_margin_db" for r in nlp.requirements)
    lag = _lagged(insts)
    w_cs = [w_c] + [ca.SX.sym(f"w_c{i}") for i in range(1, len(insts))]
    w_180 = [ca.SX.sym(f"w_180_{i}") if has_gm and lag[i] else None for i in range(len(insts))]
    extra_x = w_cs[1:] + [w for w in w_180 if w is not None]
    rows_of = _GridRows(insts, w_cs, w_180, symbolic=True)

    g, lbg, ubg, rows = [], [], [], []
    grids, dense = {}, {}
    rho = ca.SX.sym("rho")

    size = [0]  # rows so far (the entries of g may be vectors)

    def add(name, exprs):
        start = size[0]
        for e in exprs:
            g.append(e)
            size[0] += e.numel() if hasattr(e, "numel") else 1
        lbg.extend([0.0] * (size[0] - start))
        ubg.extend([ca.inf] * (size[0] - start))
        rows.append(_Rows(name, start, size[0]))

    def grid(name, spec, which):
        """Rows of ``row_of(i, W, relax)`` at ``W = scale_of(i)·ρ`` on the grid and its refinement slots,
        and around each resonance when ``res``, for the instances ``which``; records the dense check."""
        slot, base_grid, scale_of, row_of, res, dense_range = spec
        # Each grid is one vector expression: the response is elementwise in W.
        ratios = ca.vertcat(ca.DM(base_grid), extra_syms[slot])
        exprs = []
        for i in which:
            exprs.append(row_of(i, scale_of(i) * ratios, False))
            if res:
                for key in ("Wv", "Wh"):
                    if key in insts[i][5]:
                        exprs.append(row_of(i, insts[i][5][key] * ca.DM(_RES_GRID), True))
        grids[name] = slot
        dense[name] = (lambda: ca.vertcat(*[row_of(i, scale_of(i) * rho, False) for i in which]), rho, dense_range)
        return exprs

    every = range(len(insts))
    for j, req in enumerate(nlp.requirements):
        lvl = a[j] * t + b[j] - s[j]
        nums = _numbers(req, None if q_req is None else q_req[j])
        ln_req = nums["ln_required"]
        name, metric = req.name, req.metric
        if metric in ("max_force", "no_load_speed", "omega_o", "spring_travel", "speed_at_power_point"):
            exprs = []
            for _, v, *_rest in insts:
                A, P_s, Q_o, k_s = v["piston_area"], v["supply_pressure"], v["valve_rated_flow"], v["spring_rate"]
                if metric == "max_force":
                    exprs.append(ca.log(P_s * A) - ln_req - lvl)
                elif metric == "no_load_speed":
                    exprs.append(ca.log(Q_o / A) - ln_req - lvl)
                elif metric == "omega_o":
                    exprs.append(ca.log(k_s * Q_o / (P_s * A**2)) - ln_req - lvl)
                elif metric == "spring_travel":
                    exprs.append(ln_req - ca.log(P_s * A / k_s) - lvl)
                else:  # eq 7's power point, squared: a posynomial ≤ 1
                    exprs.append(1.0 - nums["point_force"] / (P_s * A) - (nums["required"] * ca.exp(lvl) * A / Q_o) ** 2)
            add(name, exprs)
        elif metric in ("force_resolution", "hydraulic_power", "spring_rate"):
            exprs = []
            for _, v, *_rest in insts:  # each instance's: tolerance scenarios move the spring and the supply
                k_s, P_s, Q_o = v["spring_rate"], v["supply_pressure"], v["valve_rated_flow"]
                delta = v.get("sensor_resolution", ca.DM(1.0))
                achieved = {"force_resolution": k_s * delta, "hydraulic_power": P_s * Q_o, "spring_rate": k_s}[metric]
                exprs.append((ca.log(achieved) - ln_req if req.sense == "min" else ln_req - ca.log(achieved)) - lvl)
            add(name, exprs)
        elif metric == "phase_margin_deg":
            exprs = []
            for i in every:
                _, _, kappa, I, V, groups, _ = insts[i]
                pm = math.pi + plant.loop_phase(kappa, I, V, groups, ca.exp(w_cs[i]))
                exprs.append(pm - nums["radians"] * ca.exp(lvl))
            add(name, exprs + grid(name, rows_of.spec(req, lvl, every, nums), every))
        elif metric == "gain_margin_db":
            lagged = [i for i in every if lag[i]]
            if not lagged:  # no lag beyond the paper's loop: no phase crossover, an infinite margin
                add(name, [50.0 - lvl])
                continue
            add(name, grid(name, rows_of.spec(req, lvl, lagged, nums), lagged))
        elif metric in ("passivity_index", "resonance_peak_db", "closed_loop_bandwidth", "impedance_peak"):
            add(name, grid(name, rows_of.spec(req, lvl, every, nums), every))
        elif metric.startswith("duty_"):  # issue 15: the cycle's rows on each instance (codesign.duty)
            from .duty import direction_areas, nlp_rows

            exprs = []
            for iname, v, kappa, I, V, _, omega_o in insts:
                A, A_ret = direction_areas(v, iname)  # a single rod's flow: the area of each sample's direction
                exprs += nlp_rows(nlp.problem.duty_cycle, metric, req.required, {
                    "k_s": v["spring_rate"], "A": A, "A_ret": A_ret, "P_s": v["supply_pressure"],
                    "Q_o": v["valve_rated_flow"], "kappa": kappa, "I": I, "V": V, "omega_o": omega_o}, lvl)
            add(name, exprs)
        else:  # pragma: no cover - the spec admits no other requirement
            raise ValueError(f"no NLP form for the metric '{metric}'")

    # Structural rows: each crossover; each phase crossover, above its crossover.
    g = [ca.vertcat(*g)] if g else []
    for i in every:
        _, _, kappa, I, V, groups, _ = insts[i]
        g.append(rows_of.lnL2(i, ca.exp(w_cs[i])))
        lbg.append(0.0)
        ubg.append(0.0)
        if w_180[i] is not None:
            g.append(plant.loop_phase(kappa, I, V, groups, ca.exp(w_180[i])) + math.pi)
            lbg.append(0.0)
            ubg.append(0.0)
            g.append(w_180[i] - w_cs[i])
            lbg.append(0.0)
            ubg.append(ca.inf)
    return {"g": g, "lbg": lbg, "ubg": ubg, "rows": rows, "extra_x": extra_x, "grids": grids, "dense": dense,
            "w_180": [w is not None for w in w_180]}


def full_x0(nlp, values) -> np.ndarray:
    """The extra variables' start for a design: each instance's crossover and phase crossover (log)."""
    vals = {k: values[k] for k in (*DESIGN_KEYS, *PLANT_KEYS) if values.get(k) is not None}
    out_c, out_180 = [], []
    for k, (_, v, kappa, I, V, groups, omega_o) in enumerate(_instances(vals, nlp.problem)):
        kappa, I, V = float(kappa), float(I), float(V)
        groups = {key: float(val) for key, val in groups.items()}
        lo, hi = loopshape.frequency_span(kappa, I, V, groups)
        W = np.geomspace(lo, hi, 4000)
        _, _, L = loopshape.response(kappa, I, V, groups, W)
        above = np.nonzero(np.abs(L) < 1.0)[0]
        wc = W[above[0]] if len(above) else 1.0
        out_c.append(math.log(wc))
        if nlp._has_w180[k]:
            ph = plant.loop_phase(kappa, I, V, groups, W)
            cross = np.nonzero((ph < -math.pi) & (W > wc))[0]
            out_180.append(math.log(W[cross[0]] if len(cross) else 10.0 * wc))
    return np.array(out_c), np.array(out_180)


def dense_worst_full(nlp, name, x, params, slots=None):
    """Smallest row value of a grid requirement on a dense grid of ratios, and where (the ratio).

    The rows are the NLP's own (:class:`_GridRows`) evaluated in numpy on the
    design's numbers, over the dense ratios at once: the same values as the
    row's CasADi Function mapped over them, to rounding (~1e-13), at a fraction
    of its cost (a check is called after every solve of a front).  With
    ``slots`` (ratios), the row's values there are returned third.
    """
    _, (lo, hi) = nlp._dense[name]
    ratios = _DENSE_RATIOS.get((lo, hi))
    if ratios is None:
        ratios = _DENSE_RATIOS[(lo, hi)] = np.geomspace(lo, hi, _DENSE)
    j = nlp.index(name)
    req = nlp.requirements[j]
    x = np.asarray(x, dtype=float).ravel()
    params = np.asarray(params, dtype=float).ravel()
    n_free, n_req = nlp.n_free, nlp.n_req
    t, s_j = float(x[n_free]), float(x[n_free + 2 + j])
    lvl = float(params[j]) * t + float(params[n_req + j]) - s_j
    insts = _instances(nlp.design(x), nlp.problem)
    n = len(insts)
    extra = x[n_free + 2 + n_req:]
    w_cs = [float(x[n_free + 1])] + [float(v) for v in extra[:n - 1]]
    later = iter(float(v) for v in extra[n - 1:])
    w_180 = [next(later) if has else None for has in nlp._has_w180]
    which = [i for i in range(n) if w_180[i] is not None] if req.metric == "gain_margin_db" else range(n)
    _, _, scale_of, row_of, _, _ = _GridRows(insts, w_cs, w_180, symbolic=False).spec(req, lvl, which)

    def worst_at(r):
        return np.min([row_of(i, scale_of(i) * r, False) for i in which], axis=0)

    with np.errstate(all="ignore"):  # a hold's notch or a passivity index of −1 gives −inf, as CasADi does
        vals = worst_at(ratios)
        k = int(np.argmin(vals))
        out = (float(ratios[k]), float(vals[k]))
        if slots is not None:
            out += (worst_at(np.asarray(slots, dtype=float)),)
    return out
