"""Frequency-domain analysis of the completed loop (one plant instance).

The completed plant has no polynomial form once the digital PI's hold and
delay are in (they are exact in frequency), and it can have several unit-gain
crossovers (a lightly damped oil or valve resonance lifts ``|L|`` again), so
every figure here is found on a dense logarithmic grid, bracketed, and
polished: crossings by Brent's method, extrema by a bounded scalar search.
Stability is decided from the poles of the rational model (each delay a Padé
approximant, :func:`codesign.plant.rational_loop`) and cross-checked by the
Nyquist criterion on the exact loop (:func:`nyquist_unstable`).

Frequencies are over ``ω_o`` (``W``); the caller turns them into rad/s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import plant

__all__ = ["LoopShape", "frequency_span", "loop_shape", "nyquist_unstable", "poles", "response"]

_PER_DECADE = 400


@dataclass(frozen=True)
class LoopShape:
    """The figures of one instance's loop (frequencies over ω_o).

    ``crossovers`` every unit-gain crossover; ``phase_margin_deg`` the
    smallest over them; ``phase_crossovers`` where ``∠L = −180°``;
    ``gain_margin_db`` the smallest ``−20 log10 |L|`` there (∞ without one);
    ``impedance_peak`` is ``max |Z/k_s|`` over the impedance band;
    ``passivity_index`` ``min Re{Z_m}/|Z_m|`` over the passive band (None
    without a band); ``unstable_poles`` from the rational model and
    ``nyquist_unstable`` from the exact loop.
    """

    stable: bool
    unstable_poles: int
    nyquist_unstable: int
    bandwidth: float
    resonance_peak_db: float
    impedance_peak: float
    crossovers: tuple[float, ...]
    phase_margin_deg: float
    phase_crossovers: tuple[float, ...]
    gain_margin_db: float
    passivity_index: float | None


def response(kappa, I, V, groups, W):
    """Complex ``T``, ``Z/k_s`` and ``L`` at ``S = jW`` (numpy arrays)."""
    r = plant.full_response_expressions(kappa, I, V, groups, np.asarray(W, dtype=float))
    return (np.asarray(r["T_re"]) + 1j * np.asarray(r["T_im"]), np.asarray(r["Z_re"]) + 1j * np.asarray(r["Z_im"]),
            np.asarray(r["L_re"]) + 1j * np.asarray(r["L_im"]))


def frequency_span(kappa, I, V, groups) -> tuple[float, float]:
    """A band ``(lo, hi)`` over ω_o that holds every feature of the loop with decades to spare."""
    marks = [kappa, I, V, math.sqrt(kappa * V), 1.0]
    for key in ("Wv", "Wh"):
        if key in groups:
            marks.append(groups[key])
    for key in ("th", "td"):
        if key in groups:
            marks.append(2.0 * math.pi / groups[key])
    marks = [m for m in marks if m > 0 and math.isfinite(m)]
    return 1e-3 * min(marks), 1e3 * max(marks)


def _grid(lo, hi):
    n = max(int(_PER_DECADE * math.log10(hi / lo)), 50)
    return np.geomspace(lo, hi, n)


def _root(f, a, b):
    """Root of ``f`` in log-frequency between ``a`` and ``b`` (the grid's bracket), as a frequency."""
    fa, fb = f(math.exp(a)), f(math.exp(b))
    if fa == 0.0 or fb == 0.0 or fa * fb > 0.0:  # the bracket is at rounding level: its middle
        return math.exp(a) if fa == 0.0 else math.exp(b) if fb == 0.0 else math.exp(0.5 * (a + b))
    # Here, not at import: scipy.optimize costs ~0.3 s of every command.
    from scipy.optimize import brentq

    return math.exp(brentq(lambda y: f(math.exp(y)), a, b, xtol=1e-13, rtol=1e-13))


def _crossings(f, W, values):
    """Roots of ``f`` (in log W) between grid points where ``values`` changes sign."""
    out = []
    idx = np.nonzero(np.sign(values[:-1]) * np.sign(values[1:]) < 0)[0]
    return [_root(f, math.log(W[k]), math.log(W[k + 1])) for k in idx]


def _extremum(f, W, values, largest=True):
    """The largest (or smallest) value of ``f`` near the grid's best point, polished."""
    k = int(np.argmax(values) if largest else np.argmin(values))
    best = float(values[k])
    if 0 < k < len(W) - 1:
        from scipy.optimize import minimize_scalar  # here, not at import (see _root)

        sign = -1.0 if largest else 1.0
        res = minimize_scalar(lambda y: sign * f(math.exp(y)), bounds=(math.log(W[k - 1]), math.log(W[k + 1])),
                              method="bounded", options={"xatol": 1e-12})
        best = max(best, -res.fun) if largest else min(best, res.fun)
    return best


def poles(kappa, I, V, groups) -> np.ndarray:
    """Closed-loop poles of the rational model, over ω_o."""
    num, den = plant.rational_loop(kappa, I, V, groups)
    char = (num + den).coef
    char = char / char[-1]
    return np.roots(char[::-1])


def nyquist_unstable(kappa, I, V, groups, n: int = 40000) -> int:
    """Closed-loop poles in the right half plane by the Nyquist criterion on the exact loop.

    ``L`` has two poles at the origin (the PI's and the piston's integrators)
    and none elsewhere in the closed right half plane.  Indenting the contour
    to the right of the origin, ``1 + L`` turns by ``−2π`` there, so the count
    is ``Z = 1 − Δ/π``, ``Δ`` the continuous change of ``arg(1 + L(jW))`` from
    ``W → 0⁺`` to ``W → ∞``.
    """
    lo, hi = frequency_span(kappa, I, V, groups)
    W = np.geomspace(lo * 1e-3, hi * 1e2, n)
    _, _, L = response(kappa, I, V, groups, W)
    arg = np.unwrap(np.angle(1.0 + L))
    return int(round(1.0 - (arg[-1] - arg[0]) / math.pi))


def loop_shape(kappa, I, V, groups, impedance_band: float, passive_band: float | None = None) -> LoopShape:
    """Every figure of one instance's loop (see :class:`LoopShape`).

    Parameters
    ----------
    kappa, I, V : eq 12's groups of the instance
    groups : dict
        :data:`codesign.plant.EXTENDED_GROUPS` of the instance.
    impedance_band, passive_band : float
        Upper ends of the impedance and passivity bands over ω_o.
    """
    lo, hi = frequency_span(kappa, I, V, groups)
    W = _grid(lo, hi)
    T, Z, L = response(kappa, I, V, groups, W)

    def T2(w):
        return float(abs(response(kappa, I, V, groups, w)[0]) ** 2)

    def lnL2(w):
        return float(np.log(abs(response(kappa, I, V, groups, w)[2]) ** 2))

    def imL(w):
        L1 = response(kappa, I, V, groups, w)[2]
        return float(L1.imag / abs(L1))

    p = poles(kappa, I, V, groups)
    unstable = int(np.count_nonzero(p.real >= 0.0))
    nyq = nyquist_unstable(kappa, I, V, groups)

    below = np.abs(T) ** 2 - 0.5
    first = np.nonzero(below < 0.0)[0]
    if len(first) == 0:
        bandwidth = math.inf
    elif first[0] == 0:
        bandwidth = W[0]
    else:
        k = first[0]
        bandwidth = _root(lambda w: T2(w) - 0.5, math.log(W[k - 1]), math.log(W[k]))
    peak = max(1.0, _extremum(T2, W, np.abs(T) ** 2))

    Wz = _grid(lo, impedance_band) if impedance_band > lo else np.array([impedance_band])
    Zz = np.abs(response(kappa, I, V, groups, Wz)[1]) ** 2
    imp = math.sqrt(max(_extremum(lambda w: float(abs(response(kappa, I, V, groups, w)[1]) ** 2), Wz, Zz),
                        float(np.abs(response(kappa, I, V, groups, impedance_band)[1]) ** 2)))

    mag = np.log(np.abs(L) ** 2)
    crossovers = tuple(_crossings(lnL2, W, mag))
    pms = []
    for wc in crossovers:
        L1 = response(kappa, I, V, groups, wc)[2]
        phase = 180.0 + math.degrees(math.atan2(L1.imag, L1.real))
        pms.append((phase + 180.0) % 360.0 - 180.0)
    pm = min(pms) if pms else math.inf

    # Phase crossovers: Im L changes sign while Re L < 0 on both sides (a notch of the hold, where
    # L passes through 0, is not one).
    im = L.imag / np.abs(L)
    neg = (L.real[:-1] < 0) & (L.real[1:] < 0)
    flips = np.nonzero((np.sign(im[:-1]) * np.sign(im[1:]) < 0) & neg)[0]
    phase_x = []
    for k in flips:
        phase_x.append(_root(imL, math.log(W[k]), math.log(W[k + 1])))
    gms = [-10.0 * math.log10(float(abs(response(kappa, I, V, groups, w)[2]) ** 2)) for w in phase_x]
    gm = min(gms) if gms else math.inf

    passivity = None
    if passive_band is not None:
        Wp = _grid(lo, passive_band)

        def index(w):
            Zm = -response(kappa, I, V, groups, w)[1] / (1j * w)
            return np.real(Zm) / np.abs(Zm)

        # The index tends to 0 as W → 0 (the loop's integrators make Z_m mass-like there), so the
        # infimum over the band is at most 0: 0 for a passive actuator, negative otherwise.
        passivity = min(0.0, _extremum(lambda w: float(index(w)), Wp, index(Wp), largest=False),
                        float(index(passive_band)))
    return LoopShape(unstable == 0, unstable, nyq, bandwidth, 10.0 * math.log10(peak), imp,
                     crossovers, pm, tuple(phase_x), gm, passivity)
