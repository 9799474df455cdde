"""The dense check of the paper's NLP (:meth:`codesign.nlp.CoDesignNLP.refine`): a grid requirement's
row on 4000 frequencies, its minimum polished where the grid leaves room for a violation."""

from __future__ import annotations

import math

import numpy as np

from . import plant

__all__ = ["DENSE", "clearly_met", "dense_worst_ideal", "polish_min"]

DENSE = 4000  # points of the dense check
# The dense check's ratios: to Ω_c for the resonance peak, to the band's end for the others.
_DENSE_PEAK = np.logspace(-3.0, 1.5, DENSE)
_DENSE_BAND = np.linspace(1e-3, 1.0, DENSE)


def dense_worst_ideal(nlp, name: str, values, x, params, slots=None, polish: bool = False):
    """:meth:`codesign.nlp.CoDesignNLP._dense_worst` on the paper's NLP ``nlp`` (its docstring says what)."""
    j = nlp.index(name)
    req = nlp.requirements[j]
    a, b = params[j], params[nlp.n_req + j]
    t, w_c, s_j = x[nlp.n_free], x[nlp.n_free + 1], x[nlp.n_free + 2 + j]
    lvl = a * t + b - s_j
    static = plant.static_expressions(values["spring_rate"], values["piston_area"], values["supply_pressure"],
                                      values["valve_rated_flow"], values["valve_time_constant"], 0.0, 1.0)
    omega_o, V = float(static["omega_o"]), float(static["V"])
    kappa, I = values["kappa"], values["I"]
    # plant.response_part: only the response the row needs, by response_expressions' own arithmetic.
    if req.metric == "resonance_peak_db":
        ratios = _DENSE_PEAK

        def row(r):
            T_re, T_im = plant.response_part(kappa, I, V, math.exp(w_c) * r, "T")
            return req.required * math.log(10.0) / 10.0 - 2.0 * lvl - np.log(T_re ** 2 + T_im ** 2)
    elif req.metric == "closed_loop_bandwidth":
        ratios = _DENSE_BAND
        target = req.required * math.exp(lvl) / omega_o

        def row(r):
            T_re, T_im = plant.response_part(kappa, I, V, target * r, "T")
            return np.log(2.0 * (T_re ** 2 + T_im ** 2))
    else:
        ratios = _DENSE_BAND
        band = (req.band / omega_o) if req.band is not None else 1.0

        def row(r):
            Z_re, Z_im = plant.response_part(kappa, I, V, band * r, "Z")
            return (math.log(req.required) - math.log(values["spring_rate"])
                    - 0.5 * np.log(Z_re ** 2 + Z_im ** 2) - lvl)
    vals = row(ratios)
    k = int(np.argmin(vals))
    best_r, best_v = float(ratios[k]), float(vals[k])
    if 0 < k < len(ratios) - 1 and (polish or not clearly_met(vals, k)):
        best_r, best_v = polish_min(row, math.log(ratios[k - 1]), math.log(ratios[k + 1]), best_r, best_v)
    if slots is not None:
        return best_r, best_v, row(np.asarray(slots, dtype=float))
    return best_r, best_v


def clearly_met(vals: np.ndarray, k: int) -> bool:
    """Whether a dense grid's minimum ``vals[k]`` (an interior point) leaves no room for a violation
    between its neighbours: above zero by 100 times what the parabola through the three points can
    dip below its middle one (an eighth of their second difference), and by 1e-6 at least.

    The row is smooth, and the grid fine beside its features (4000 points), so between two
    points the row stays within a parabola's reach of them; the factor 100 covers a sharp
    resonance's higher derivatives."""
    curvature = max(float(vals[k - 1] - 2.0 * vals[k] + vals[k + 1]), 0.0)
    return float(vals[k]) > max(1e-6, 100.0 * curvature / 8.0)


#: Zoom of :func:`polish_min`: points per round and rounds (the bracket shrinks 16× a round).
_ZOOM_POINTS, _ZOOM_ROUNDS = 33, 7


def polish_min(row, lo: float, hi: float, best_r: float, best_v: float) -> tuple[float, float]:
    """The minimum of the vectorised ``row(ratios)`` for ``ln ratio`` in ``[lo, hi]``, as (ratio, value).

    A dense grid's bracket zoomed on: each round evaluates 33 points at once and
    keeps the best one's neighbours, so after 7 rounds the bracket is 16⁻⁷ of
    its width (≤ 1e-9 in ``ln ratio`` for the widest bracket, ~0.5) and the
    value is the minimum's to rounding (the row is smooth: the error is
    quadratic in the bracket).  It replaces a scalar search that cost a
    Python call per point and scipy.optimize's import in every command that
    refines a grid.  ``best_r, best_v``: the grid's own minimum, never
    worsened.
    """
    for _ in range(_ZOOM_ROUNDS):
        logs = np.linspace(lo, hi, _ZOOM_POINTS)
        vals = np.asarray(row(np.exp(logs)), dtype=float)
        k = int(np.argmin(vals))
        if vals[k] < best_v:
            best_r, best_v = math.exp(float(logs[k])), float(vals[k])
        lo, hi = logs[max(k - 1, 0)], logs[min(k + 1, _ZOOM_POINTS - 1)]
    return best_r, best_v
