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
``−ln ω_o`` and ``ln Z_peak`` (or the task's own pareto objectives, ``−ln`` of a metric to raise,
``ln`` of one to lower).  Constraints: ``−ln(margin) ≤ 0`` for every requirement
(``margin`` as in :class:`codesign.metrics.Margin`), 50 where the metric does not exist.

Two of the second wave's features are modelled as a pymoo user would add them to the same model:

* tolerances (``worst_case``): every vertex of the tolerance box is a plant of its own (the
  physical PI gains exact, so κ ∝ P_s A and I ∝ 1/ω_o move with it), the whole population on
  every vertex in one batch; each constraint and objective is its worst over the vertices;
* a periodic duty cycle: its metrics for the whole population at once (flows from the spectral
  derivative of the load's position and the spring's deflection, the valve law per quadrant, the
  tracking error through eq 13 harmonic by harmonic, numpy's FFT over the samples).

``OUT.json``: the final non-dominated set (``X`` as SI values by parameter name, ``F``,
``G``), the number of model evaluations, and the time inside this process after imports.
"""

from __future__ import annotations

import argparse
import itertools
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
    st = statics(k_s, A, P_s, Q_o, tau_v, delta, point_force)
    omega_o, V = st["omega_o"], st["V"]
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
        **st, "kappa": kappa, "I": I, "stable": stable,
        "closed_loop_bandwidth": np.sqrt(x_bw) * omega_o,
        "resonance_peak_db": 10.0 * np.log10(resonance),
        "phase_margin_deg": (phase + 180.0) % 360.0 - 180.0,
        "impedance_peak": impedance,
    }


def statics(k_s, A, P_s, Q_o, tau_v, delta, point_force) -> dict:
    """The steady-state metrics and eq 11–12's ω_o and V (arrays of one shape)."""
    stall, v_nl = P_s * A, Q_o / A
    omega_o = k_s * Q_o / (P_s * A**2)                      # eq 11
    return {
        "omega_o": omega_o, "V": 1.0 / (tau_v * omega_o),   # eq 12
        "max_force": stall, "no_load_speed": v_nl,
        "speed_at_power_point": v_nl * np.sqrt(np.fmax(0.0, 1.0 - point_force / stall)),  # eq 7
        "max_power": MAX_POWER_FACTOR * P_s * Q_o, "hydraulic_power": P_s * Q_o,
        "force_resolution": k_s * delta, "spring_travel": stall / k_s,
    }


#: The completed plant's design keys (DESIGN.md Part 2) this model takes.
PLANT_KEYS = ("rod_diameter", "bulk_modulus", "oil_volume", "piston_mass", "hydraulic_damping",
              "valve_natural_frequency", "valve_damping", "control_rate", "control_delay")

#: The frequency grid of the completed plant's loop over each instance's ω_o: from a decade below the PI's
#: zero and κ at their bounds to past the valve, oil and hold features, 50 points a decade: the coarsest
#: grid on which every constraint near its bound agrees with codesign's analysis to 2e-3 in ln margin
#: (``pareto_vs_nsga2.check_model``; 37 a decade does not), so that the baseline pays for no more.
GRID = np.geomspace(1e-3, 1e5, 401)


def directions(v: dict) -> list[dict]:
    """A single-rod cylinder's two plants (``[v]`` without a rod): extending on the cap side's area, retracting
    on the annulus ``A − πd²/4``; the physical gains exact, so κ ∝ A_d and I ∝ A_d² (DESIGN.md Part 2)."""
    cap = dict(v, cap_area=v["piston_area"])
    if "rod_diameter" not in v:
        return [cap]
    annulus = v["piston_area"] - math.pi * v["rod_diameter"] ** 2 / 4.0
    ratio = annulus / v["piston_area"]
    return [cap, dict(cap, piston_area=annulus, kappa=v["kappa"] * ratio, I=v["I"] * ratio**2)]


def _polish(fn, lo, hi, f_lo, f_hi, steps=4):
    """Roots of ``fn`` (of ln ω) in each bracket ``[lo, hi]`` at once: regula falsi, Illinois-style."""
    for _ in range(steps):
        with np.errstate(all="ignore"):
            mid = np.where(f_hi != f_lo, hi - f_hi * (hi - lo) / (f_hi - f_lo), 0.5 * (lo + hi))
        mid = np.clip(np.nan_to_num(mid, nan=0.5), lo, hi)
        f_mid = fn(mid)
        left = np.sign(f_mid) == np.sign(f_lo)
        lo, f_lo, f_hi = np.where(left, mid, lo), np.where(left, f_mid, f_lo), np.where(left, 0.5 * f_hi, f_mid)
        hi = np.where(left, hi, mid)
        f_lo = np.where(left, f_lo, 0.5 * f_lo)
    with np.errstate(all="ignore"):
        return np.where(f_hi != f_lo, hi - f_hi * (hi - lo) / (f_hi - f_lo), 0.5 * (lo + hi))


def _parabola_top(y0, y1, y2):
    """The top of the parabola through three equally spaced values (``y1`` where it opens upwards)."""
    with np.errstate(all="ignore"):
        den = y0 - 2.0 * y1 + y2
        top = np.where(den < 0.0, y1 - 0.125 * (y0 - y2) ** 2 / den, y1)
    return np.fmax(top, y1)


def full_metrics(v: dict, point_force: float, band, passive_band) -> dict:
    """Every metric a completed-plant task bounds, for a population of plant instances (arrays (N,)).

    The loop is DESIGN.md Part 2's: the paper's ``κV(S + I)/(S²(S + V))`` times the valve's second-order
    stage, the oil column ``r/N_h`` with ``r = k_h/(k_s + k_h)``, the hold ``(1 − e^{−sT})/(sT)`` and the
    delay ``e^{−sT_d}``, exact in frequency; ``Z/k_s = −(1 − (1 − r)/N_h)/(1 + L)``.  Sampled on
    :data:`GRID` for the whole population at once: the −3 dB point and every crossover bracketed there
    and polished by regula falsi, the peaks by a parabola through the best point and its neighbours.
    """
    k_s, A, P_s, Q_o, tau_v, kappa, I, delta, A_cap = (np.asarray(v[k], dtype=float) for k in (
        "spring_rate", "piston_area", "supply_pressure", "valve_rated_flow", "valve_time_constant", "kappa", "I",
        "sensor_resolution", "cap_area"))
    m = statics(k_s, A, P_s, Q_o, tau_v, delta, point_force)  # on this instance's area
    omega_o, V = m["omega_o"], m["V"]
    n = len(omega_o)
    col = lambda a: np.asarray(a, dtype=float).reshape(-1, 1) * np.ones((n, 1))
    factors = []  # (kind, parameters (N, 1)) of the extra terms present
    r = np.ones(n)
    if "bulk_modulus" in v:
        A_rod = A_cap - math.pi * np.asarray(v["rod_diameter"]) ** 2 / 4.0 if "rod_diameter" in v else A_cap
        k_h = np.asarray(v["bulk_modulus"]) * (A_cap**2 + A_rod**2) / np.asarray(v["oil_volume"])
        r = k_h / (k_s + k_h)
        if "piston_mass" in v:
            factors.append(("oil", col(np.sqrt((k_s + k_h) / np.asarray(v["piston_mass"]))),
                            col(v.get("hydraulic_damping", 0.1))))
    if "valve_natural_frequency" in v:
        factors.append(("valve", col(v["valve_natural_frequency"]), col(v.get("valve_damping", 0.7))))
    T_hold = col(2.0 * math.pi / np.asarray(v["control_rate"])) if "control_rate" in v else None
    T_d = col(v["control_delay"]) if "control_delay" in v else None
    w_o, kap, ii, vv, rr = (col(a) for a in (omega_o, kappa, I, V, r))

    def responses(rows, w, impedance=False):
        """``L`` (and ``Z/k_s``) of instances ``rows`` at ``w`` rad/s (arrays of one shape)."""
        S = 1j * w / w_o[rows, 0]
        H = rr[rows, 0] + 0j
        n_h = np.ones_like(H)
        for kind, wn, zeta in factors:
            x = w / wn[rows, 0]
            stage = 1.0 / (1.0 - x * x + 2j * zeta[rows, 0] * x)
            H = H * stage
            if kind == "oil":
                n_h = stage
        lag = 0.0  # the hold's and the delay's phase lag, one exponential for both
        if T_hold is not None:
            half = 0.5 * w * T_hold[rows, 0]
            H = H * (np.sin(half) / half)
            lag = lag + half
        if T_d is not None:
            lag = lag + w * T_d[rows, 0]
        if T_hold is not None or T_d is not None:
            H = H * np.exp(-1j * lag)
        L = (kap[rows, 0] * vv[rows, 0]) * (S + ii[rows, 0]) / (S * S * (S + vv[rows, 0])) * H
        if not impedance:
            return L
        return L, -(1.0 - (1.0 - rr[rows, 0]) * n_h) / (1.0 + L)

    w = GRID[None, :] * w_o  # rad/s, each instance's own
    L, Z = responses(np.arange(n)[:, None], w, impedance=True)  # (N, 1) rows: broadcast, not gathered
    lnW, ln_o = np.log(GRID), np.log(omega_o)
    T2 = np.abs(L / (1.0 + L)) ** 2

    def brackets(f):
        """Every grid cell where ``f`` changes sign: (instance, cell) index arrays."""
        return np.nonzero(np.sign(f[:, :-1]) * np.sign(f[:, 1:]) < 0)

    def roots(i, k, fn):
        lo, hi = lnW[k] + ln_o[i], lnW[k + 1] + ln_o[i]
        return np.exp(_polish(lambda x: fn(i, np.exp(x)), lo, hi, fn(i, np.exp(lo)), fn(i, np.exp(hi))))

    # The −3 dB point: the first cell where |T|² falls through 1/2.
    below = T2 < 0.5
    first = np.argmax(below, axis=1)
    has = below.any(axis=1) & (first > 0)
    i = np.nonzero(has)[0]
    f_bw = lambda i, w: np.abs(1.0 / (1.0 + 1.0 / responses(i, w))) ** 2 - 0.5
    bw = np.full(n, np.inf)
    bw[i] = roots(i, first[i] - 1, f_bw) if len(i) else bw[i]
    bw[below[:, 0]] = GRID[0] * omega_o[below[:, 0]]

    # Every unit-gain crossover; the phase margin is the smallest over them.
    i, k = brackets(np.log(np.abs(L) ** 2))
    f_c = lambda i, w: np.log(np.abs(responses(i, w)) ** 2)
    pm = np.full(n, np.inf)
    if len(i):
        Lc = responses(i, roots(i, k, f_c))
        phase = 180.0 + np.degrees(np.arctan2(Lc.imag, Lc.real))
        np.minimum.at(pm, i, (phase + 180.0) % 360.0 - 180.0)

    # Every phase crossover (Im L through 0 with Re L < 0 on both sides); the gain margin is the smallest.
    im = L.imag / np.abs(L)
    flip = (np.sign(im[:, :-1]) * np.sign(im[:, 1:]) < 0) & (L.real[:, :-1] < 0) & (L.real[:, 1:] < 0)
    i, k = np.nonzero(flip)
    f_p = lambda i, w: (lambda L: L.imag / np.abs(L))(responses(i, w))
    gm = np.full(n, np.inf)
    if len(i):
        np.minimum.at(gm, i, -20.0 * np.log10(np.abs(responses(i, roots(i, k, f_p)))))

    def peak(y, upto=None):
        """Each instance's largest ``y`` over the grid (up to ``upto`` rad/s), refined by a parabola in ln ω."""
        yy = y if upto is None else np.where(w <= np.asarray(upto)[:, None], y, -np.inf)
        k = np.clip(np.argmax(yy, axis=1), 1, len(GRID) - 2)
        j = np.arange(n)
        y0, y1, y2 = yy[j, k - 1], yy[j, k], yy[j, k + 1]
        inner = np.isfinite(y0) & np.isfinite(y2)
        top = _parabola_top(np.where(inner, y0, y1), y1, np.where(inner, y2, y1))
        return np.fmax(np.where(inner, top, y1), np.max(yy, axis=1))

    resonance = np.fmax(1.0, peak(T2))
    upper = np.full(n, band) if band is not None else omega_o
    imp2 = peak(np.abs(Z) ** 2, upto=upper)
    _, Z_band = responses(np.arange(n), upper, impedance=True)
    imp = np.sqrt(np.fmax(imp2, np.abs(Z_band) ** 2))

    out = dict(m, kappa=kappa, I=I)
    out.update({"closed_loop_bandwidth": bw, "resonance_peak_db": 10.0 * np.log10(resonance),
                "phase_margin_deg": pm, "gain_margin_db": gm, "impedance_peak": k_s * imp})
    if passive_band is not None:
        Zm = -Z / (1j * GRID[None, :])  # the motion impedance, over W = ω/ω_o
        index = np.where(w <= passive_band, np.real(Zm) / np.abs(Zm), np.inf)
        _, Zb = responses(np.arange(n), np.full(n, passive_band), impedance=True)
        Zmb = -Zb / (1j * passive_band / omega_o)
        low = -peak(-index, upto=np.full(n, passive_band))
        out["passivity_index"] = np.fmin(0.0, np.fmin(low, np.real(Zmb) / np.abs(Zmb)))
    return out


def duty_metrics(cycle: dict, v: dict, omega_o, kappa, I, V) -> dict:
    """The duty cycle's metrics (DESIGN.md Part 2) of a population on one periodic cycle, arrays (N,).

    ``cycle``: ``time`` (uniform, without the closing sample), ``force`` and ``position`` (SI);
    ``v``: the designs' values as arrays (N,); ``omega_o, kappa, I, V``: their eq 11–12 groups.
    """
    t, F, x = (np.asarray(cycle[k], dtype=float) for k in ("time", "force", "position"))
    n, h = len(t), t[1] - t[0]
    harm = np.fft.fftfreq(n, d=1.0 / n)  # harmonic numbers
    w1 = 2.0 * math.pi / (n * h)
    d_harm = np.where(np.arange(n) == n // 2, 0.0, harm) if n % 2 == 0 else harm  # Nyquist mode: no slope

    def deriv(y):
        return np.real(np.fft.ifft(1j * d_harm * w1 * np.fft.fft(y)))

    dx, dF = deriv(x), deriv(F)
    k_s, A, P_s, Q_o = (np.asarray(v[k], dtype=float)[:, None] for k in
                        ("spring_rate", "piston_area", "supply_pressure", "valve_rated_flow"))
    Q = A * (dx[None, :] + dF[None, :] / k_s)  # piston flow: the load's motion plus the spring's
    P_L = F[None, :] / A
    left = np.where(Q * P_L >= 0.0, P_s - np.abs(P_L), P_s + np.abs(P_L))  # resisting / overrunning
    avail = Q_o * np.sqrt(np.clip(left / P_s, 0.0, None))
    with np.errstate(divide="ignore"):
        ratio = np.where(np.abs(Q) > 0.0, avail / np.abs(Q), np.inf)
    energy = P_s[:, 0] * np.sum(np.abs(Q), axis=1) * h
    # The tracking error: (1 − T) on each harmonic of the spring force F + k_s x the loop must make.
    S = 1j * harm[None, :] * w1 / omega_o[:, None]
    kV, kIV = (kappa * V)[:, None], (kappa * I * V)[:, None]
    with np.errstate(all="ignore"):
        T = kV * (S + I[:, None]) / ((S + V[:, None]) * S**2 + kV * S + kIV)
    sens = np.where(harm[None, :] == 0.0, 0.0, 1.0 - T)
    if n % 2 == 0:
        sens[:, n // 2] = np.real(sens[:, n // 2])
    err = np.real(np.fft.ifft(sens * np.fft.fft(F[None, :] + k_s * x[None, :], axis=1), axis=1))
    peak = np.max(np.abs(F))
    return {"duty_flow_margin": np.min(ratio, axis=1), "duty_peak_flow": np.max(np.abs(Q), axis=1),
            "duty_energy_per_cycle": energy, "duty_mean_power": energy / (n * h),
            "duty_tracking_error": np.max(np.abs(err), axis=1) / peak, "duty_spring_travel": peak / k_s[:, 0]}


def toleranced(task: dict, v: dict) -> list[dict]:
    """The plants built from each design: one per vertex of the task's tolerance box (``[v]`` without one).

    A toleranced parameter takes its edge (a factor on the design's value, or an SI value); the physical
    PI gains are exact, so κ = K k_s K_v/(ω_o A) ∝ P_s A and I = K_i/ω_o move with the plant.
    """
    tols = task.get("tolerances") or []
    if not tols:
        return [v]

    def omega(d):  # eq 11, up to its constant
        return d["spring_rate"] * d["valve_rated_flow"] / (d["supply_pressure"] * d["piston_area"] ** 2)

    plants = []
    for corner in itertools.product((0.0, 1.0), repeat=len(tols)):
        d = dict(v)
        for tol, c in zip(tols, corner):
            edge = tol["lower"] + c * (tol["upper"] - tol["lower"])
            d[tol["name"]] = v[tol["name"]] * edge if tol["relative"] else np.full_like(v[tol["name"]], edge)
        d["kappa"] = v["kappa"] * d["supply_pressure"] * d["piston_area"] / (v["supply_pressure"] * v["piston_area"])
        d["I"] = v["I"] * omega(v) / omega(d)
        plants.append(d)
    return plants


def log_margins(task: dict, m: dict) -> np.ndarray:
    """``ln(margin)`` of every requirement, (N, requirements); NaN where the metric is missing."""
    out = []
    for r in task["requirements"]:
        achieved, req = m[r["metric"]], r["required"]
        with np.errstate(all="ignore"):
            if r["metric"] == "passivity_index":  # a floor at zero: the margin is one plus the index
                lm = np.log1p(achieved)
            elif r["dimension"] == "decibel":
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

    def model(self, v: dict) -> dict:
        """Every metric of each design in ``v`` (arrays (N,)) on one plant: the first wave's, then its cycle's."""
        if any(k in v for k in PLANT_KEYS):
            m = full_metrics(v, self.task["point_force"], self.task["band"], self.task.get("passive_band"))
        else:
            m = metrics(v, self.task["point_force"], self.task["band"])
        if self.task.get("duty"):
            m.update(duty_metrics(self.task["duty"], v, m["omega_o"], m["kappa"], m["I"], m["V"]))
        return m

    def __call__(self, U):
        v = self.values(U)
        n = len(np.atleast_2d(U))
        plants = [d for p in toleranced(self.task, v) for d in directions(p)]
        # Every plant of every design in one batch: (plants · N,) arrays.
        m = self.model({k: np.concatenate([np.broadcast_to(p[k], (n,)) for p in plants]) for k in plants[0]})
        self.count += n
        objectives = self.task.get("objectives") or [["omega_o", "max"], ["impedance_peak", "min"]]
        with np.errstate(all="ignore"):
            F = np.column_stack([(-1.0 if sense == "max" else 1.0) * np.log(m[k]) for k, sense in objectives])
            G = -log_margins(self.task, m)
        G = np.where(np.isfinite(G) | (G == -np.inf), G, INFEASIBLE)
        # The worst plant of each design decides each constraint and objective.
        F = np.max(F.reshape(len(plants), n, -1), axis=0)
        G = np.max(np.minimum(G, INFEASIBLE).reshape(len(plants), n, -1), axis=0)
        return F, G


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
                super().__init__(n_var=len(ev.names), n_obj=len(task.get("objectives") or [0, 0]),
                                 n_ieq_constr=len(task["requirements"]),
                                 xl=0.0, xu=1.0)

            def _evaluate(self, X, out, *args, **kwargs):
                out["F"], out["G"] = ev(X)

        res = minimize(Task(), NSGA2(pop_size=args.population), ("n_gen", args.generations), seed=args.seed,
                       verbose=False)
        if res.X is None:
            X, F, G = (np.empty((0, len(ev.names))), np.empty((0, len(task.get("objectives") or [0, 0]))),
                       np.empty((0, len(task["requirements"]))))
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
