"""NSGA-II on a codesign task, written as a pymoo user writes it: the model vectorised in numpy.

Usage::

    python benchmarks/_nsga2_run.py TASK.json OUT.json [--generations 400] [--population 100] [--seed 1]
    python benchmarks/_nsga2_run.py TASK.json OUT.json --random 40000 [--seed 1]

``TASK.json`` holds the task's numbers in SI (written by ``benchmarks/pareto_vs_nsga2.py``
from the YAML task): the free parameters with their bounds, the fixed values, and every
requirement as ``{name, metric, sense, required, dimension}`` plus the power point's force
and the impedance band.  This process imports numpy and pymoo only (no YAML, no units, no
CasADi): the most generous baseline a pymoo user could write, timed as a whole process.

The model is Robinson & Pratt (2000), eqs 7 and 11–14, evaluated for the whole population
at once.  On ``S = jΩ`` the squared magnitudes of eqs 13–14 are ratios of polynomials in
``x = Ω²`` (the closed forms of :mod:`codesign.plant`'s docstrings), so the −3 dB point, the
resonance peak, the impedance peak and the unit-gain crossover are roots of low-degree
polynomials: found for every design in one batched eigenvalue call on stacked companion
matrices and polished by three Newton steps.  Exact, not sampled on a grid.

Decision variables: the free parameters in log coordinates scaled to [0, 1].  Objectives:
``−ln ω_o`` and ``ln Z_peak``.  Constraints: ``−ln(margin) ≤ 0`` for every requirement
(``margin`` as in :class:`codesign.metrics.Margin`), 50 where the metric does not exist.

``OUT.json``: the final non-dominated set (``X`` as SI values by parameter name, ``F``,
``G``), the number of model evaluations, and the time inside this process after imports.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

MAX_POWER_FACTOR = 2.0 / (3.0 * math.sqrt(3.0))
INFEASIBLE = 50.0


# --- batched polynomials: coefficient arrays (N, degree + 1), lowest power first -------------


def _pmul(a, b):
    out = np.zeros((a.shape[0], a.shape[1] + b.shape[1] - 1))
    for i in range(a.shape[1]):
        out[:, i:i + b.shape[1]] += a[:, i:i + 1] * b
    return out


def _psub(a, b):
    n = max(a.shape[1], b.shape[1])
    return np.pad(a, ((0, 0), (0, n - a.shape[1]))) - np.pad(b, ((0, 0), (0, n - b.shape[1])))


def _pder(a):
    return a[:, 1:] * np.arange(1, a.shape[1])


def _pval(a, x):
    """Each row's polynomial at that row's points ``x`` (N, k)."""
    out = np.zeros_like(x)
    for j in range(a.shape[1] - 1, -1, -1):
        out = out * x + a[:, j:j + 1]
    return out


def _positive_roots(a, upper=None):
    """Positive real roots of each row (NaN where none), polished; shape (N, degree).

    ``a``'s top coefficient must be non-zero in every row (true of every polynomial here).
    """
    n = a.shape[1] - 1
    companion = np.zeros((a.shape[0], n, n))
    companion[:, 1:, :-1] = np.eye(n - 1)
    companion[:, :, -1] = -a[:, :-1] / a[:, -1:]
    r = np.linalg.eigvals(companion)
    real = (np.abs(r.imag) <= 1e-7 * np.maximum(1.0, np.abs(r.real))) & (r.real > 0.0)
    x = np.where(real, r.real, np.nan)
    d = _pder(a)
    for _ in range(3):
        with np.errstate(all="ignore"):
            step = _pval(a, x) / _pval(d, x)
        ok = np.isfinite(step) & (np.abs(step) <= 0.1 * np.abs(x))
        x = np.where(ok, x - step, x)
    x = np.where(x > 0.0, x, np.nan)
    if upper is not None:
        x = np.where(x < upper[:, None], x, np.nan)
    return x


def _max_ratio(N, D, candidates):
    """Row-wise max of N/D over candidate points (NaN candidates ignored)."""
    with np.errstate(all="ignore"):
        den = _pval(D, candidates)
        value = np.where(den > 0.0, _pval(N, candidates) / den, np.inf)
    return np.nanmax(np.where(np.isnan(candidates), -np.inf, value), axis=1)


def metrics(v: dict, point_force: float, band: float | None) -> dict:
    """Every first-wave metric of a population of designs (arrays of SI values).

    Parameters
    ----------
    v : dict
        ``spring_rate, piston_area, supply_pressure, valve_rated_flow, valve_time_constant,
        kappa, I, sensor_resolution`` as arrays (or scalars) broadcast to one shape (N,).
    point_force : float
        The power point's force, N (0 without a power requirement).
    band : float or None
        Upper end of the impedance band, rad/s (``omega_o`` of each design when None).

    Returns
    -------
    dict
        Arrays (N,) under the keys of :data:`codesign.metrics.METRIC_KEYS` (SI, rad/s, deg, dB).
    """
    k_s, A, P_s, Q_o, tau_v, kappa, I, delta = np.broadcast_arrays(*(
        np.asarray(v[k], dtype=float) for k in ("spring_rate", "piston_area", "supply_pressure",
                                                "valve_rated_flow", "valve_time_constant", "kappa", "I",
                                                "sensor_resolution")))
    k_s, A, P_s, Q_o, tau_v, kappa, I, delta = (np.atleast_1d(a).ravel() for a in (k_s, A, P_s, Q_o, tau_v,
                                                                                   kappa, I, delta))
    stall, v_nl = P_s * A, Q_o / A
    omega_o = k_s * Q_o / (P_s * A**2)                      # eq 11
    V = 1.0 / (tau_v * omega_o)                             # eq 12
    ones, zeros = np.ones_like(V), np.zeros_like(V)
    col = np.column_stack
    # |den(jΩ)|² = V²(κI − x)² + x(κV − x)², |T|² = κ²V²(I² + x)/D, |Z/k_s|² = x²(V² + x)/D.
    D = col([(kappa * I * V) ** 2, (kappa * V) ** 2 - 2 * kappa * I * V**2, V**2 - 2 * kappa * V, ones])
    N_T = col([(kappa * V * I) ** 2, (kappa * V) ** 2])
    N_Z = col([zeros, zeros, V**2, ones])

    # −3 dB: the lowest positive x where 2N_T − D changes sign from + to −.
    h = _psub(2.0 * N_T, D)
    h = -h  # top coefficient +1
    xs = _positive_roots(h)
    with np.errstate(all="ignore"):
        crossing = _pval(h, xs * (1.0 + 1e-7)) > 0.0   # −h < 0 just after the root
    x_bw = np.nanmin(np.where(crossing, xs, np.nan), axis=1, initial=np.inf)

    # Resonance peak: max |T|² over x ≥ 0 (stationary points and x = 0).
    s_T = _psub(_pmul(_pder(N_T), D), _pmul(N_T, _pder(D)))
    cand = np.column_stack([zeros, _positive_roots(s_T)])
    resonance = _max_ratio(N_T, D, cand)

    # Impedance peak over 0 ≤ Ω ≤ band: the x⁵ terms of N_Z'D − N_Z D' cancel exactly.
    upper = ((band if band is not None else omega_o) / omega_o) ** 2 * ones
    s_Z = _psub(_pmul(_pder(N_Z), D), _pmul(N_Z, _pder(D)))[:, :5]
    cand = np.column_stack([zeros, upper, _positive_roots(s_Z, upper)])
    impedance = k_s * np.sqrt(_max_ratio(N_Z, D, cand))

    # Phase margin at the single positive root of |L|² = 1: x³ + V²x² − κ²V²x − κ²V²I².
    cross = col([-(kappa * V * I) ** 2, -(kappa * V) ** 2, V**2, ones])
    W = np.sqrt(np.nanmax(_positive_roots(cross), axis=1))
    # L = κV(I + jW)/(−W²V − jW³)
    num_re, num_im, den_re, den_im = kappa * V * I, kappa * V * W, -V * W**2, -(W**3)
    den = den_re**2 + den_im**2
    L_re, L_im = (num_re * den_re + num_im * den_im) / den, (num_im * den_re - num_re * den_im) / den
    phase = 180.0 + np.degrees(np.arctan2(L_im, L_re))

    # Closed loop S³ + VS² + κVS + κIV: all coefficients positive and V·κV > κIV (Routh–Hurwitz).
    stable = (V > 0) & (kappa > 0) & (I > 0) & (V > I)
    return {
        "omega_o": omega_o, "kappa": kappa, "I": I, "V": V, "stable": stable,
        "closed_loop_bandwidth": np.sqrt(x_bw) * omega_o,
        "resonance_peak_db": 10.0 * np.log10(resonance),
        "phase_margin_deg": (phase + 180.0) % 360.0 - 180.0,
        "impedance_peak": impedance,
        "max_force": stall, "no_load_speed": v_nl,
        "speed_at_power_point": v_nl * np.sqrt(np.fmax(0.0, 1.0 - point_force / stall)),  # eq 7
        "max_power": MAX_POWER_FACTOR * P_s * Q_o, "hydraulic_power": P_s * Q_o,
        "force_resolution": k_s * delta, "spring_travel": stall / k_s,
    }


def log_margins(task: dict, m: dict) -> np.ndarray:
    """``ln(margin)`` of every requirement, (N, requirements); NaN where the metric is missing."""
    out = []
    for r in task["requirements"]:
        achieved, req = m[r["metric"]], r["required"]
        with np.errstate(all="ignore"):
            if r["dimension"] == "decibel":
                lm = (achieved - req) / 20.0 * math.log(10.0)
                lm = lm if r["sense"] == "min" else -lm
            elif r["sense"] == "min":
                lm = np.log(achieved / req)
            else:
                lm = np.where(achieved > 0.0, np.log(req / achieved), np.inf)
        out.append(np.where(np.isnan(achieved), np.nan, lm))
    return np.column_stack(out)


class Evaluator:
    """Unit cube (N, n_free) → objectives (N, 2) and constraints (N, requirements)."""

    def __init__(self, task: dict):
        self.task = task
        self.names = [p["name"] for p in task["free"]]
        self.lo = np.log([p["lower"] for p in task["free"]])
        self.hi = np.log([p["upper"] for p in task["free"]])
        self.count = 0

    def values(self, U):
        U = np.atleast_2d(U)
        v = {k: np.full(len(U), x) for k, x in self.task["fixed"].items()}
        v.setdefault("sensor_resolution", np.full(len(U), np.nan))
        v.update({n: np.exp(self.lo[i] + U[:, i] * (self.hi[i] - self.lo[i])) for i, n in enumerate(self.names)})
        return v

    def __call__(self, U):
        m = metrics(self.values(U), self.task["point_force"], self.task["band"])
        self.count += len(np.atleast_2d(U))
        with np.errstate(all="ignore"):
            F = np.column_stack([-np.log(m["omega_o"]), np.log(m["impedance_peak"])])
            G = -log_margins(self.task, m)
        G = np.where(np.isfinite(G) | (G == -np.inf), G, INFEASIBLE)
        return F, np.minimum(G, INFEASIBLE)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("task")
    parser.add_argument("out")
    parser.add_argument("--generations", type=int, default=400)
    parser.add_argument("--population", type=int, default=100)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--random", type=int, default=0, help="random sampling of this many designs instead")
    args = parser.parse_args()
    with open(args.task) as fh:
        task = json.load(fh)
    ev = Evaluator(task)
    if not args.random:
        from pymoo.algorithms.moo.nsga2 import NSGA2
        from pymoo.core.problem import Problem
        from pymoo.optimize import minimize
    start = time.perf_counter()
    if args.random:
        U = np.random.default_rng(args.seed).uniform(0.0, 1.0, (args.random, len(ev.names)))
        F, G = ev(U)
        keep = np.all(G <= 0.0, axis=1)
        X, F, G = U[keep], F[keep], G[keep]
    else:

        class Task(Problem):
            def __init__(self):
                super().__init__(n_var=len(ev.names), n_obj=2, n_ieq_constr=len(task["requirements"]),
                                 xl=0.0, xu=1.0)

            def _evaluate(self, X, out, *args, **kwargs):
                out["F"], out["G"] = ev(X)

        res = minimize(Task(), NSGA2(pop_size=args.population), ("n_gen", args.generations), seed=args.seed,
                       verbose=False)
        if res.X is None:
            X, F, G = np.empty((0, len(ev.names))), np.empty((0, 2)), np.empty((0, len(task["requirements"])))
        else:
            X, F, G = np.atleast_2d(res.X), np.atleast_2d(res.F), np.atleast_2d(res.G)
            keep = np.all(G <= 0.0, axis=1)
            X, F, G = X[keep], F[keep], G[keep]
    elapsed = time.perf_counter() - start
    values = ev.values(X) if len(X) else {n: np.empty(0) for n in ev.names}
    with open(args.out, "w") as fh:
        json.dump({"X": {n: values[n].tolist() for n in ev.names}, "F": F.tolist(), "G": G.tolist(),
                   "evaluations": ev.count, "seconds_after_imports": elapsed}, fh)


if __name__ == "__main__":
    main()
