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
