"""The paper's model over many box points at once: the margins of :func:`codesign.robust.margins_at`.

The dense checks of a toleranced task (:func:`codesign.robust.check`, the fronts' point checks, the
yield's constraint generation) evaluate one design on thousands of built plants.  On the paper's
model (no term of the completed plant) each plant's analysis is :func:`codesign.metrics.evaluate`'s
polynomial root finding; done one plant at a time it is almost all of a toleranced solve (the
``numpy.polynomial`` objects cost far more than the roots).  This module does the same arithmetic
on arrays, one row per plant:

* the built plant by :func:`codesign.scenarios.toleranced_values` (which takes arrays as it takes floats)
  and its static metrics by :func:`codesign.plant.static_expressions`;
* the polynomials of :func:`codesign.plant.magnitude_polynomials` and
  :func:`codesign.plant.crossover_polynomial` as coefficient arrays, their roots as the eigenvalues of
  the same companion matrices ``numpy.polynomial.polynomial.polyroots`` builds (batched), kept and
  polished by the same rules (:func:`codesign.metrics._positive_roots`);
* the margins by :func:`codesign.metrics.margin_of`'s rules, a margin the metrics cannot give counted 0.

The figures are the one-at-a-time route's to the last bit (``tests/test_robust_batch.py``): where
numpy's vectorised functions may round otherwise (``arctan2``, ``log10``, ``**``) Python's are taken
element by element, as :mod:`codesign.metrics` takes them.  A task this does not cover (the completed
plant, a duty cycle's metrics) returns None from :func:`margins`, and the caller takes the
one-at-a-time route.  :func:`metrics_of` serves a nonlinear spring's plants at its operating forces
(:mod:`codesign.springs_analysis`) the same way.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from . import plant, scenarios
from .spec import Problem

__all__ = ["SUPPORTED_METRICS", "ideal_metrics", "margins", "margins_many", "metrics_of", "plants_supported",
           "supported"]

_STATIC = ("omega_o", "V", "max_force", "no_load_speed", "speed_at_power_point", "max_power",
           "hydraulic_power", "force_resolution", "spring_travel")
_DYNAMIC = ("closed_loop_bandwidth", "resonance_peak_db", "phase_margin_deg", "impedance_peak")
#: Metrics a requirement of a batched task may bound.
SUPPORTED_METRICS = frozenset(_STATIC + _DYNAMIC + ("kappa", "I"))


def supported(problem: Problem, values: Mapping[str, float]) -> bool:
    """True when ``problem`` (without scenarios) is analysed in the paper's model and every requirement's
    metric is one of :data:`SUPPORTED_METRICS`."""
    if problem.scenarios or scenarios.is_extended(problem, values):
        return False
    return all(r.metric in SUPPORTED_METRICS for r in problem.requirements)


def _horner(c: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``Σ c[:, i] x^i`` row by row, in ``numpy.polynomial.polynomial.polyval``'s order."""
    out = c[:, -1] + 0.0 * x
    for i in range(2, c.shape[1] + 1):
        out = c[:, -i] + out * x
    return out


def _deriv(c: np.ndarray) -> np.ndarray:
    return c[:, 1:] * np.arange(1, c.shape[1], dtype=float)


def _mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    # numpy.convolve row by row, as polymul does: its sums' order (a dot product) is kept, so the
    # coefficients are the one-at-a-time route's to the last bit
    return np.array([np.convolve(x, y) for x, y in zip(a, b)]).reshape(a.shape[0], a.shape[1] + b.shape[1] - 1)


def _scalar(fn, *arrays) -> np.ndarray:
    """``fn`` of Python's math module element by element: numpy's vectorised atan2 and log10 may differ
    from libm's in the last bit, and metrics.py takes math's."""
    return np.array([fn(*xs) for xs in zip(*(a.tolist() for a in arrays))], dtype=float).reshape(arrays[0].shape)


def _sub(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    n = max(a.shape[1], b.shape[1])
    out = np.zeros((a.shape[0], n))
    out[:, :a.shape[1]] += a
    out[:, :b.shape[1]] -= b
    return out


def _roots(c: np.ndarray):
    """Every root of each row's polynomial (trailing zero coefficients trimmed, as ``polyroots`` does).

    Returns (row index, root) arrays, the roots complex."""
    nz = c != 0.0
    length = np.where(nz.any(axis=1), c.shape[1] - np.argmax(nz[:, ::-1], axis=1), 0)
    rows, found = [], []
    for n in np.unique(length):
        if n < 2:
            continue
        idx = np.flatnonzero(length == n)
        cc = c[idx, :n]
        if n == 2:
            r = (-cc[:, 0] / cc[:, 1]).astype(complex)[:, None]
        else:
            d = n - 1
            mat = np.zeros((len(idx), d, d))
            mat[:, np.arange(1, d), np.arange(d - 1)] = 1.0
            mat[:, :, -1] -= cc[:, :-1] / cc[:, -1:]
            r = np.linalg.eigvals(mat).astype(complex)
        rows.append(np.repeat(idx, r.shape[1]))
        found.append(r.reshape(-1))
    if not rows:
        return np.zeros(0, dtype=int), np.zeros(0, dtype=complex)
    return np.concatenate(rows), np.concatenate(found)


def _positive_roots(c: np.ndarray, upper=math.inf):
    """(row, x) of each row's positive real roots below ``upper`` (scalar or per row), Newton-polished
    by :func:`codesign.metrics._polish`'s rule."""
    rows, r = _roots(c)
    keep = (np.abs(r.imag) <= 1e-7 * np.maximum(1.0, np.abs(r.real))) & (r.real > 0.0)
    rows, x = rows[keep], r.real[keep].copy()
    cr, dr = c[rows], _deriv(c)[rows]
    active = np.ones(len(x), dtype=bool)
    for _ in range(3):
        slope = _horner(dr, x)
        active &= slope != 0.0
        with np.errstate(divide="ignore", invalid="ignore"):
            step = _horner(cr, x) / slope
        active &= np.isfinite(step) & ~(np.abs(step) > 0.1 * np.abs(x))
        x = np.where(active, x - step, x)
    up = np.broadcast_to(np.asarray(upper, dtype=float), (c.shape[0],))[rows]
    ok = (x > 0.0) & (x < up)
    return rows[ok], x[ok]


def _positive_roots_of(stacks, uppers=None) -> list:
    """:func:`_positive_roots` of each of several stacks of polynomials (``uppers``: each stack's upper
    end, scalar or per row; none by default), found in one call.  Each row's roots are its own whatever
    else is in the batch: its companion matrix is its own (trailing zero coefficients trimmed, so a
    narrower stack is padded with zeros at the high end), Horner's rule on a padded row is exact (its
    leading zeros stay zero at a finite x), and the order of the pairs found is not read (their minima
    and maxima are).  One call's overhead is most of a few plants' root finding.  Returns each stack's
    (row, x)."""
    width = max(c.shape[1] for c in stacks)
    padded = [np.hstack([c, np.zeros((c.shape[0], width - c.shape[1]))]) if c.shape[1] < width else c
              for c in stacks]
    uppers = [math.inf] * len(stacks) if uppers is None else uppers
    upper = np.concatenate([np.broadcast_to(np.asarray(u, dtype=float), (c.shape[0],)) for c, u in zip(stacks, uppers)])
    rows, x = _positive_roots(np.vstack(padded), upper)
    out, start = [], 0
    for c in stacks:
        mine = (rows >= start) & (rows < start + c.shape[0])
        out.append((rows[mine] - start, x[mine]))
        start += c.shape[0]
    return out


def _stationary(N: np.ndarray, D: np.ndarray) -> np.ndarray:
    """The numerator of d(N/D)/dx: N'D − ND'."""
    return _sub(_mul(_deriv(N), D), _mul(N, _deriv(D)))


def _peak(N: np.ndarray, D: np.ndarray, upper=None, roots=None) -> np.ndarray:
    """Row by row, max N/D over 0 ≤ x ≤ upper (:func:`codesign.metrics._peak`); None: no upper end.

    ``roots``: the positive roots (row, x) of :func:`_stationary` below ``upper``, when the caller found them.
    """
    n = N.shape[0]
    best = np.zeros(n)

    def offer(rows, x):
        den = _horner(D[rows], x)
        with np.errstate(divide="ignore", invalid="ignore"):
            value = np.where(den > 0.0, _horner(N[rows], x) / den, math.inf)
        np.fmax.at(best, rows, value)  # a NaN value leaves the best, as Python's max does

    everyone = np.arange(n)
    offer(everyone, np.zeros(n))
    if roots is None:
        roots = _positive_roots(_stationary(N, D), math.inf if upper is None else upper)
    offer(*roots)
    if upper is not None:
        offer(everyone, np.broadcast_to(np.asarray(upper, dtype=float), (n,)).copy())
    return best


def _dynamic(kappa, I, V, band, wanted=_DYNAMIC) -> dict:
    """The loop metrics of :func:`codesign.metrics._ideal_metrics`, over ``omega_o`` (frequencies
    normalised, the impedance over the spring rate), one row per plant.

    ``wanted``: the closed-loop bandwidth only if named there (the other three share the crossover
    and the peaks' denominator, and a loop-shape requirement is every task's); NaN otherwise.
    """
    n = len(V)
    a, b = kappa * I, kappa * V
    V2 = _sq(V)
    # plant.magnitude_polynomials, low order first: |den|² = V²(κI − x)² + x(κV − x)²
    D = np.column_stack([V2 * (a * a), V2 * (-2.0 * a) + b * b, V2 - 2.0 * b, np.ones(n)])
    N_T = np.column_stack([_sq(b) * _sq(I), _sq(b)])
    N_Z = np.column_stack([np.zeros(n), np.zeros(n), V2, np.ones(n)])
    # plant.crossover_polynomial: its single positive root is the unit-gain crossover
    kVI = b * I
    cross = np.column_stack([-_sq(kVI), -_sq(b), V2, np.ones(n)])
    # The crossover's, the two peaks' stationary points and (if wanted) the bandwidth's roots, together.
    bandwidth = "closed_loop_bandwidth" in wanted  # a nonlinear spring's task may bound no bandwidth
    h, band2 = _sub(2.0 * N_T, D), _sq(band)
    found = _positive_roots_of([cross, _stationary(N_T, D), _stationary(N_Z, D)] + ([h] if bandwidth else []),
                               [math.inf, math.inf, band2, math.inf])
    # metrics._closed_loop_bandwidth: the first positive root where 2N_T − D turns negative
    first = np.full(n, math.inf if bandwidth else math.nan)
    if bandwidth:
        rows, x = found[3]
        falls = _horner(h[rows], x * (1.0 + 1e-7)) < 0.0
        np.minimum.at(first, rows[falls], x[falls])
    rows, x = found[0]
    x_c = np.full(n, math.nan)
    np.fmin.at(x_c, rows, x)
    L = plant.response_expressions(kappa, I, V, np.sqrt(x_c))
    phase = 180.0 + np.degrees(_scalar(_atan2, L["L_im"], L["L_re"]))
    return {"closed_loop_bandwidth": np.sqrt(first),
            "resonance_peak_db": 10.0 * _scalar(_log10, _peak(N_T, D, roots=found[1])),
            "phase_margin_deg": np.mod(phase + 180.0, 360.0) - 180.0,
            "impedance_peak": np.sqrt(_peak(N_Z, D, band2, roots=found[2]))}


def _sq(x: np.ndarray) -> np.ndarray:
    """``x**2`` as Python computes it on a float (C ``pow``, which is not always ``x*x`` to the last bit)."""
    return _scalar(_pow2, np.asarray(x, dtype=float))


def _pow2(x: float) -> float:
    return x**2


def _exp10(x: float) -> float:
    try:
        return 10.0**x
    except OverflowError:
        return math.inf


def _atan2(y: float, x: float) -> float:
    return math.atan2(y, x) if not (math.isnan(y) or math.isnan(x)) else math.nan


def _log10(x: float) -> float:
    if math.isnan(x) or x < 0.0:
        return math.nan
    return math.log10(x) if x > 0.0 else -math.inf


def _margin(requirement, achieved: np.ndarray) -> np.ndarray:
    """:func:`codesign.metrics.margin_of`'s margin, 0 where the metric is missing (as ``margins_at``)."""
    req = requirement.required
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        if requirement.dimension == "decibel":
            diff = (achieved - req) if requirement.sense == "min" else (req - achieved)
            out = _scalar(_exp10, diff / 20.0)
        elif requirement.sense == "min":
            out = achieved / req
        else:
            out = np.where(achieved > 0.0, req / achieved, math.inf)
    return np.where(np.isnan(achieved), 0.0, out)


def plants_supported(problem: Problem, plants) -> bool:
    """True when each of ``plants`` (design mappings) is analysed in the paper's model by ``problem``
    (no scenarios, no completed-plant term) and every requirement's metric is in :data:`SUPPORTED_METRICS`."""
    if problem.scenarios or any(scenarios.is_extended(problem, p) for p in plants):
        return False
    return all(r.metric in SUPPORTED_METRICS for r in problem.requirements)


def ideal_metrics(problem: Problem, plants, wanted=None) -> dict[str, np.ndarray]:
    """The metrics of :data:`SUPPORTED_METRICS` of many plants of the paper's model, one entry per plant.

    Parameters
    ----------
    problem : Problem
        Supplies the power point's force and the impedance band, as :func:`codesign.metrics.evaluate`.
    plants : sequence of mapping, or mapping of arrays
        Design keys to SI values: one mapping per plant, or one array (or float) per key.
    wanted : collection of str, optional
        The metrics the caller reads; the closed-loop bandwidth is computed only if it is among them
        (NaN otherwise).  Every metric by default.

    Returns
    -------
    dict
        Metric name to an array over the plants; NaN where :func:`codesign.metrics.evaluate` gives None.
    """
    if not isinstance(plants, Mapping):
        keys = {k for p in plants for k, v in p.items() if v is not None}
        plants = {k: np.array([float(p[k]) if p.get(k) is not None else math.nan for p in plants]) for k in keys}
    n = max((np.size(v) for v in plants.values()), default=0)

    def col(key):
        v = plants.get(key)
        return None if v is None else np.broadcast_to(np.asarray(v, dtype=float), (n,)).copy()

    power = problem.requirement("power")
    impedance = problem.requirement("impedance")
    delta = col("sensor_resolution")
    k_s = col("spring_rate")
    static = plant.static_expressions(k_s, col("piston_area"), col("supply_pressure"), col("valve_rated_flow"),
                                      col("valve_time_constant"), power.point_force if power else 0.0,
                                      delta if delta is not None else math.nan)
    metrics = {k: np.broadcast_to(np.asarray(static[k], dtype=float), (n,)).copy() for k in _STATIC}
    # static_expressions squares the area: numpy's x*x where a float's ** takes C pow; redo those rows
    A = col("piston_area")
    for i in np.flatnonzero(_sq(A) != A * A):
        one = plant.static_expressions(*(float(c[i]) for c in (k_s, A, col("supply_pressure"),
                                                               col("valve_rated_flow"), col("valve_time_constant"))),
                                       power.point_force if power else 0.0,
                                       float(delta[i]) if delta is not None else math.nan)
        for k in _STATIC:
            metrics[k][i] = float(one[k])
    omega_o, V = metrics["omega_o"], metrics["V"]
    metrics.update(kappa=col("kappa"), I=col("I"))
    if delta is None:
        metrics["force_resolution"] = np.full(n, math.nan)
    if not power:
        metrics["speed_at_power_point"] = np.full(n, math.nan)
    if any(r.metric in _DYNAMIC for r in problem.requirements):
        band = (impedance.band if impedance else omega_o) / omega_o
        dyn = _dynamic(metrics["kappa"], metrics["I"], V, band, _DYNAMIC if wanted is None else frozenset(wanted))
        dyn["closed_loop_bandwidth"] = dyn["closed_loop_bandwidth"] * omega_o
        dyn["impedance_peak"] = k_s * dyn["impedance_peak"]
        metrics.update(dyn)
    return metrics


def margins(problem: Problem, values: Mapping[str, float], points: np.ndarray) -> np.ndarray | None:
    """Margins (rows: box points, columns: requirements) of a design, as :func:`codesign.robust.margins_at`.

    Returns None when the task is not :func:`supported`.
    """
    if not supported(problem, values):
        return None
    points = np.asarray(points, dtype=float).reshape(-1, len(problem.tolerances))
    n = points.shape[0]
    coords = {t.name: points[:, j] for j, t in enumerate(problem.tolerances)}
    built = scenarios.toleranced_values(problem, dict(values), coords)
    built = {k: np.broadcast_to(np.asarray(v, dtype=float), (n,)) for k, v in built.items() if v is not None}
    metrics = ideal_metrics(problem, built, {r.metric for r in problem.requirements})
    if not problem.requirements:
        return np.zeros((n, 0))
    return np.column_stack([_margin(r, metrics[r.metric]) for r in problem.requirements])


def margins_many(problem: Problem, designs, points: np.ndarray) -> list[np.ndarray] | None:
    """:func:`margins` of each of several designs at the same box points, every plant analysed at once.

    Each design's plants are built as :func:`margins` builds them (its own floats, the points' arrays),
    then all are analysed in one batch: a plant's figures do not depend on the rest of its batch, so each
    design's array is :func:`margins`' to the last bit, for one call's overhead instead of one per design
    (a front's point checks, :func:`codesign.robust_front.robust_front`).

    Returns None when the task is not :func:`supported` for every design (or their plants' keys differ).
    """
    designs = [dict(v) for v in designs]
    if not designs:
        return []
    if not all(supported(problem, v) for v in designs):
        return None
    points = np.asarray(points, dtype=float).reshape(-1, len(problem.tolerances))
    n = points.shape[0]
    coords = {t.name: points[:, j] for j, t in enumerate(problem.tolerances)}
    built = []
    for values in designs:
        one = scenarios.toleranced_values(problem, values, coords)
        built.append({k: np.broadcast_to(np.asarray(v, dtype=float), (n,)) for k, v in one.items() if v is not None})
    if any(set(b) != set(built[0]) for b in built):
        return None
    together = {k: np.concatenate([b[k] for b in built]) for k in built[0]}
    metrics = ideal_metrics(problem, together, {r.metric for r in problem.requirements})
    if not problem.requirements:
        return [np.zeros((n, 0)) for _ in designs]
    allm = np.column_stack([_margin(r, metrics[r.metric]) for r in problem.requirements])
    return [allm[i * n:(i + 1) * n] for i in range(len(designs))]


def metrics_of(problem: Problem, plants: Mapping) -> dict:
    """Each plant's metrics by its key (``plants``: key to design mapping): all at once on arrays in the
    paper's model (:func:`ideal_metrics`; only the requirements' metrics), else one
    :func:`codesign.metrics.evaluate` each."""
    from .metrics import Design, evaluate
    from .spec import DESIGN_KEYS, PLANT_KEYS

    keys = list(plants)
    # Design.from_mapping(...).to_dict() without the dataclass round trip (asdict copies deeply)
    names = (*DESIGN_KEYS, *PLANT_KEYS)
    designs = [{n: float(plants[k][n]) for n in names if plants[k].get(n) is not None} for k in keys]
    if not plants_supported(problem, designs):
        return {k: evaluate(problem, Design.from_mapping(d)).metrics for k, d in zip(keys, designs)}
    wanted = {r.metric for r in problem.requirements if r.metric in SUPPORTED_METRICS}
    arrays = ideal_metrics(problem, designs, wanted)
    return {k: {m: float(arrays[m][i]) for m in wanted} for i, k in enumerate(keys)}
