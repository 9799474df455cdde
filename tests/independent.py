"""An independent implementation of the paper's eqs 11–14, for tests.

It imports nothing from ``codesign``: complex numpy arithmetic straight from the
paper's formulas, and frequencies found by a dense logarithmic grid refined with
scipy (bounded scalar search and Brent's root finder), a different route from
the package's polynomial roots.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import brentq, minimize_scalar


def omega_o(k_s, A, P_s, Q_o):
    """eq 11 with C_l = Q_o/P_s (eq 8)."""
    C_l = Q_o / P_s
    return k_s * C_l / A**2


def T(S, kappa, I, V):
    """eq 13."""
    return kappa * V * (S + I) / ((S + V) * S**2 + kappa * V * S + kappa * I * V)


def Z_over_ks(S, kappa, I, V):
    """eq 14."""
    return -(S + V) * S**2 / ((S + V) * S**2 + kappa * V * S + kappa * I * V)


def L(S, kappa, I, V):
    return kappa * V * (S + I) / (S**2 * (S + V))


_GRID = np.logspace(-5, 4, 40001)


def _refine_max(f, grid):
    values = f(grid)
    k = int(np.nanargmax(values))
    lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]
    if hi <= lo:
        return values[k]
    res = minimize_scalar(lambda w: -f(np.array([w]))[0], bounds=(lo, hi), method="bounded",
                          options={"xatol": 1e-12 * hi})
    return max(values[k], -res.fun)


def bandwidth(kappa, I, V):
    """Lowest Ω with |T(jΩ)| < 1/√2."""
    mag = np.abs(T(1j * _GRID, kappa, I, V))
    below = np.nonzero(mag < 1 / math.sqrt(2))[0]
    k = below[0]
    f = lambda w: abs(T(1j * w, kappa, I, V)) - 1 / math.sqrt(2)
    return brentq(f, _GRID[k - 1], _GRID[k], xtol=1e-14, rtol=1e-13)


def peak_db(kappa, I, V):
    f = lambda w: np.abs(T(1j * w, kappa, I, V))
    return 20 * math.log10(max(1.0, _refine_max(f, _GRID)))


def impedance_peak_over_ks(kappa, I, V, band):
    grid = np.concatenate([[0.0], np.logspace(-6, 0, 20001) * band])
    f = lambda w: np.abs(Z_over_ks(1j * w, kappa, I, V))
    return _refine_max(f, grid)


def crossover(kappa, I, V):
    f = lambda w: abs(L(1j * w, kappa, I, V)) - 1.0
    return brentq(f, 1e-8, 1e8, xtol=1e-14, rtol=1e-13)


def phase_margin_deg(kappa, I, V):
    w = crossover(kappa, I, V)
    return math.degrees(math.atan(w / I) - math.atan(w / V))


def routh_stable(kappa, I, V):
    """Routh–Hurwitz on s³ + V s² + κV s + κIV: all coefficients positive and V·κV > κIV."""
    a2, a1, a0 = V, kappa * V, kappa * I * V
    return a2 > 0 and a1 > 0 and a0 > 0 and a2 * a1 > a0


# ---------------------------------------------------------------------------
# Requirement margins of a design, computed from the paper's formulas alone.
# ---------------------------------------------------------------------------

_COARSE = np.logspace(-4, 4, 1601)


def _first_crossing(f, grid):
    vals = f(grid)
    idx = np.nonzero(vals < 0)[0]
    if len(idx) == 0:
        return math.inf
    k = idx[0]
    if k == 0:
        return grid[0]
    return brentq(lambda w: f(np.array([w]))[0], grid[k - 1], grid[k], xtol=1e-14, rtol=1e-12)


def design_metrics(d, power_force=None, band=None):
    """Metrics of a design dict (SI keys as in design.json) from eqs 7, 11–14."""
    k_s, A, P_s, Q_o, tau = (d["spring_rate"], d["piston_area"], d["supply_pressure"],
                             d["valve_rated_flow"], d["valve_time_constant"])
    kappa, I = d["kappa"], d["I"]
    w_o = omega_o(k_s, A, P_s, Q_o)
    V = 1 / (tau * w_o)
    out = {"omega_o": w_o, "V": V, "max_force": P_s * A, "no_load_speed": Q_o / A,
           "spring_travel": P_s * A / k_s}
    if d.get("sensor_resolution"):
        out["force_resolution"] = k_s * d["sensor_resolution"]
    if power_force is not None:
        out["speed_at_power_point"] = Q_o / A * math.sqrt(max(0.0, 1 - power_force / (P_s * A)))
    magT = lambda w: np.abs(T(1j * w, kappa, I, V))
    out["closed_loop_bandwidth"] = w_o * _first_crossing(lambda w: magT(w) - 1 / math.sqrt(2), _COARSE)
    out["resonance_peak_db"] = 20 * math.log10(max(1.0, _refine_max(magT, _COARSE)))
    out["phase_margin_deg"] = phase_margin_deg(kappa, I, V)
    b = (band if band is not None else w_o) / w_o
    grid = np.concatenate([[0.0], np.logspace(-5, 0, 801) * b])
    out["impedance_peak"] = k_s * _refine_max(lambda w: np.abs(Z_over_ks(1j * w, kappa, I, V)), grid)
    return out


def _cycle_arrays(t, F, x):
    """What :func:`duty_metrics` needs of a sampled cycle alone, not of the design: the DFT matrix and its
    conjugate transpose, the harmonic numbers, and the derivatives of ``x`` and ``F``.  Kept per cycle (by
    its bytes), because an SLSQP oracle asks for thousands of designs on one cycle and building the n×n
    matrix each time was most of the suite's time on the hopping leg; each array is the one the formulas
    below made per call, so the metrics are the same to the bit."""
    key = (t.tobytes(), F.tobytes(), x.tobytes())
    got = _CYCLES.get(key)
    if got is None:
        n, h = len(t), t[1] - t[0]
        harm = np.fft.fftfreq(n, d=1.0 / n)
        if n % 2 == 0:
            harm[n // 2] = 0.0  # the Nyquist mode: no derivative, and tracked as at DC
        W = np.exp(2j * np.pi * np.outer(np.arange(n), np.fft.fftfreq(n, d=1.0 / n)) / n)
        Wh = np.conj(W).T
        w1 = 2 * np.pi / (n * h)
        deriv = lambda y: np.real(W @ (1j * harm * w1 * (Wh @ y / n)))
        if len(_CYCLES) >= 8:  # a few cycles at a time: an n×n matrix each
            _CYCLES.pop(next(iter(_CYCLES)))
        got = _CYCLES[key] = (W, Wh, deriv(x), deriv(F))
    return got


_CYCLES: dict = {}  # the arrays of the cycles last asked for, oldest first


def duty_metrics(t, F, x, d):
    """The duty metrics of DESIGN.md of a design dict on one period sampled at uniform ``t`` (no closing
    sample): derivatives and the closed loop through an explicit DFT (complex exponentials, Nyquist
    mode left without a derivative), the valve law written per quadrant."""
    k_s, A, P_s, Q_o, tau = (d["spring_rate"], d["piston_area"], d["supply_pressure"],
                             d["valve_rated_flow"], d["valve_time_constant"])
    n, h = len(t), t[1] - t[0]
    W, Wh, dx, dF = _cycle_arrays(t, F, x)
    coef = lambda y: Wh @ y / n
    w1 = 2 * np.pi / (n * h)
    Q = A * (dx + dF / k_s)
    P_L = F / A
    resisting = Q * P_L >= 0
    left = np.where(resisting, P_s - np.abs(P_L), P_s + np.abs(P_L))
    avail = Q_o * np.sqrt(np.clip(left / P_s, 0, None))
    with np.errstate(divide="ignore"):
        ratio = np.where(np.abs(Q) > 0, avail / np.abs(Q), np.inf)
    E = P_s * np.sum(np.abs(Q)) * h
    w_o = omega_o(k_s, A, P_s, Q_o)
    V = 1 / (tau * w_o)
    full = np.fft.fftfreq(n, d=1.0 / n)
    with np.errstate(divide="ignore", invalid="ignore"):
        S = 1j * full * w1 / w_o
        sens = np.where(full == 0, 0.0, 1 - T(S, d["kappa"], d["I"], V))
    if n % 2 == 0:
        sens[n // 2] = np.real(sens[n // 2])
    err = np.real(W @ (sens * coef(F + k_s * x)))
    return {"duty_flow_margin": float(np.min(ratio)), "duty_peak_flow": float(np.max(np.abs(Q))),
            "duty_energy_per_cycle": E, "duty_mean_power": E / (n * h),
            "duty_tracking_error": float(np.max(np.abs(err)) / np.max(np.abs(F))),
            "duty_spring_travel": float(np.max(np.abs(F)) / k_s)}


def log_margins(problem, d):
    """ln(margin) of every requirement of a codesign Problem at design dict ``d``."""
    power = problem.requirement("power")
    imp = problem.requirement("impedance")
    m = design_metrics(d, power.point_force if power else None, imp.band if imp else None)
    cycle = getattr(problem, "duty_cycle", None)
    if cycle is not None and cycle.periodic:  # its samples as read; the reading is tested in test_duty
        m.update(duty_metrics(np.asarray(cycle.time), np.asarray(cycle.force), np.asarray(cycle.position), d))
    out = {}
    for r in problem.requirements:
        achieved = m[r.metric]
        if r.dimension == "decibel":
            lm = (r.required - achieved) * math.log(10) / 20
        elif achieved <= 0:
            lm = -50.0
        elif r.sense == "min":
            lm = math.log(achieved / r.required)
        else:
            lm = math.log(r.required / achieved)
        out[r.name] = lm
    return out


# ---------------------------------------------------------------------------
# An independent leximin: the textbook sequential algorithm (Ogryczak) with scipy
# SLSQP.  Each stage maximises the common level t; each remaining requirement is
# then probed — can it rise above t* with the others held at t*? — and those
# that cannot are fixed.  No multipliers: a different route from codesign's.
# ---------------------------------------------------------------------------


def independent_leximin(problem, n_starts=4, seed=3, tol=1e-7):
    from scipy.optimize import minimize

    free = [p for p in problem.parameters if not p.fixed]
    fixed_values = {p.name: p.value for p in problem.parameters if p.fixed}
    lo = np.array([math.log(p.lower) for p in free])
    hi = np.array([math.log(p.upper) for p in free])
    weights = dict(problem.weights)
    nz = len(free)
    cache = {}

    def y(z):
        key = tuple(np.round(z, 13))
        if key not in cache:
            d = dict(fixed_values)
            d.update({p.name: math.exp(v) for p, v in zip(free, z)})
            m = log_margins(problem, d)
            cache[key] = {r: m[r] / weights[r] if r in weights else m[r] for r in m}
        return cache[key]

    hard = [r.name for r in problem.requirements if r.name not in weights]
    rng = np.random.default_rng(seed)
    starts = [lo + rng.uniform(0.1, 0.9, nz) * (hi - lo) for _ in range(n_starts)]
    bounds = [(a, b) for a, b in zip(lo, hi)] + [(-20.0, 10.0)]

    def best_of(objective, constraints, candidates):
        best = None
        for z0 in candidates:
            yy = y(z0)
            x0 = np.concatenate([z0, [min(yy.values())]])
            res = minimize(objective, x0, method="SLSQP", bounds=bounds,
                           constraints=[{"type": "ineq", "fun": constraints}],
                           options={"maxiter": 400, "ftol": 1e-13})
            if np.all(constraints(res.x) > -1e-7) and (best is None or res.fun < best.fun):
                best = res
        return best

    levels: dict[str, float] = {}
    z_best = None
    remaining = list(weights)
    while remaining:
        def stage_cons(x, remaining=tuple(remaining)):
            yy = y(x[:nz])
            return np.array([yy[r] - x[nz] for r in remaining] + [yy[r] - levels[r] + tol for r in levels]
                            + [yy[r] for r in hard])

        candidates = ([z_best] if z_best is not None else []) + starts
        res = best_of(lambda x: -x[nz], stage_cons, candidates)
        if res is None:
            raise RuntimeError("independent leximin: a stage failed from every start")
        t_star, z_best = res.x[nz], res.x[:nz]
        blocking = []
        for r in remaining:
            def probe_cons(x, r=r, remaining=tuple(remaining)):
                yy = y(x[:nz])
                return np.array([yy[q] - t_star + tol for q in remaining if q != r]
                                + [yy[q] - levels[q] + tol for q in levels] + [yy[q] for q in hard])

            probe = best_of(lambda x, r=r: -y(x[:nz])[r], probe_cons, [z_best])
            if probe is None or -probe.fun <= t_star + 1e-5:
                blocking.append(r)
        if not blocking:
            blocking = list(remaining)
        for r in blocking:
            levels[r] = t_star
        remaining = [r for r in remaining if r not in blocking]
    return np.array(sorted(levels.values())), z_best


def independent_max(problem, metric_key, sense, constraints=(), n_starts=4, seed=7):
    """max (or min) one metric over the free parameters with every requirement met, by SLSQP.

    ``constraints``: (metric key, "max" or "min", value) extra bounds, e.g. an
    impedance ceiling for an ε-constraint point.  Returns the best value found.
    """
    from scipy.optimize import minimize

    free = [p for p in problem.parameters if not p.fixed]
    fixed_values = {p.name: p.value for p in problem.parameters if p.fixed}
    lo = np.array([math.log(p.lower) for p in free])
    hi = np.array([math.log(p.upper) for p in free])
    power = problem.requirement("power")
    imp = problem.requirement("impedance")
    cache = {}

    def evaluate(z):
        key = tuple(np.round(z, 13))
        if key not in cache:
            d = dict(fixed_values)
            d.update({p.name: math.exp(v) for p, v in zip(free, z)})
            m = design_metrics(d, power.point_force if power else None, imp.band if imp else None)
            m["hydraulic_power"] = d["supply_pressure"] * d["valve_rated_flow"]
            cache[key] = (log_margins(problem, d), m)
        return cache[key]

    def objective(z):
        value = math.log(evaluate(z)[1][metric_key])
        return -value if sense == "max" else value

    def cons(z):
        lm, m = evaluate(z)
        extra = [math.log(v / m[k]) if s == "max" else math.log(m[k] / v) for k, s, v in constraints]
        return np.array(list(lm.values()) + extra)

    rng = np.random.default_rng(seed)
    best = None
    for _ in range(n_starts):
        z0 = lo + rng.uniform(0.1, 0.9, len(free)) * (hi - lo)
        res = minimize(objective, z0, method="SLSQP", bounds=list(zip(lo, hi)),
                       constraints=[{"type": "ineq", "fun": cons}], options={"maxiter": 500, "ftol": 1e-13})
        if np.all(cons(res.x) > -1e-7) and (best is None or res.fun < best.fun):
            best = res
    if best is None:
        return None
    return evaluate(best.x)[1][metric_key]
