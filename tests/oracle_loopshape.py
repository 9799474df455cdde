"""The scalar route of ``codesign.loopshape.loop_shape`` before issue 17, kept as the tests' oracle.

Every bracket is polished one at a time (scipy's ``brentq``; extrema by
``minimize_scalar``), and the response is the real/imaginary-part arithmetic of
``codesign.plant`` as it stood (copied here, so a change there cannot move the
oracle with it).  Only the grid, the span, the poles and the Nyquist count are
shared with the package (they are not what issue 17 changed).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import brentq, minimize_scalar

from codesign import loopshape

_PER_DECADE = 400


def _cdiv(a_re, a_im, b_re, b_im):
    den = b_re**2 + b_im**2
    return (a_re * b_re + a_im * b_im) / den, (a_im * b_re - a_re * b_im) / den


def _cmul(a_re, a_im, b_re, b_im):
    return a_re * b_re - a_im * b_im, a_re * b_im + a_im * b_re


def _old_response_expressions(kappa, I, V, W):
    """``T``, ``Z/k_s`` and ``L`` at ``S = jW`` in real and imaginary parts.

    Parameters
    ----------
    kappa, I, V : dimensionless groups of eq 12
    W : frequency over ``omega_o`` (Ω ≥ 0)

    Returns
    -------
    dict
        Keys of :data:`RESPONSE_OUTPUTS`.
    """
    # Denominator of eqs 13–14, (S+V)S² + κVS + κIV at S = jW:
    den_re = kappa * I * V - V * W**2
    den_im = kappa * V * W - W**3
    T_re, T_im = _cdiv(kappa * V * I, kappa * V * W, den_re, den_im)
    # eq 14: −(S+V)S² = W²(V + jW).
    Z_re, Z_im = _cdiv(V * W**2, W**3, den_re, den_im)
    # L = κV(S+I)/(S²(S+V)) = κV(I + jW)/(−W²V − jW³).
    L_re, L_im = _cdiv(kappa * V * I, kappa * V * W, -V * W**2, -(W**3))
    return {"T_re": T_re, "T_im": T_im, "Z_re": Z_re, "Z_im": Z_im, "L_re": L_re, "L_im": L_im}


def _old_extra_factors(groups: dict, W):
    """The completed plant's loop factor ``H(jW)`` and oil factor ``1/N_h(jW)``, each (re, im).

    Parameters
    ----------
    groups : dict
        Some keys of :data:`EXTENDED_GROUPS` (a missing key is the term's limit).
    W : frequency over ω_o (> 0), numpy array or CasADi expression.

    Returns
    -------
    (H_re, H_im, Nh_re, Nh_im)
        ``H`` = digital · valve stage · ``r/N_h``; ``1/N_h`` (1 without a piston mass).
    """
    sin, cos = np.sin, np.cos
    one = 1.0 + 0.0 * W
    H_re, H_im = one, 0.0 * W
    if "Wv" in groups:
        x = W / groups["Wv"]
        H_re, H_im = _cdiv(H_re, H_im, 1.0 - x**2, 2.0 * groups["zv"] * x)
    n_re, n_im = one, 0.0 * W
    if "Wh" in groups:
        x = W / groups["Wh"]
        n_re, n_im = _cdiv(one, 0.0 * W, 1.0 - x**2, 2.0 * groups["zh"] * x)
    r = groups.get("r", 1.0)
    H_re, H_im = _cmul(H_re, H_im, r * n_re, r * n_im)
    if "th" in groups:
        # Zero-order hold (1 − e^{−jWθ})/(jWθ) = e^{−jWθ/2}·sin(Wθ/2)/(Wθ/2).
        half = 0.5 * W * groups["th"]
        sinc = sin(half) / half
        H_re, H_im = _cmul(H_re, H_im, sinc * cos(half), -sinc * sin(half))
    if "td" in groups:
        phi = W * groups["td"]
        H_re, H_im = _cmul(H_re, H_im, cos(phi), -sin(phi))
    return H_re, H_im, n_re, n_im


def _old_full_response(kappa, I, V, groups: dict, W):
    """``T``, ``Z/k_s`` and ``L`` of the completed plant at ``S = jW``, in real and imaginary parts.

    With ``groups`` empty this is :func:`response_expressions` (the same
    numbers up to rounding); the first wave keeps that function.

    Returns
    -------
    dict
        Keys of :data:`RESPONSE_OUTPUTS`.
    """
    base = _old_response_expressions(kappa, I, V, W)
    H_re, H_im, n_re, n_im = _old_extra_factors(groups, W)
    L_re, L_im = _cmul(base["L_re"], base["L_im"], H_re, H_im)
    T_re, T_im = _cdiv(L_re, L_im, 1.0 + L_re, L_im)
    r = groups.get("r", 1.0)
    # Z/k_s = −(1 − (1 − r)/N_h)/(1 + L)
    z_re, z_im = -(1.0 - (1.0 - r) * n_re), (1.0 - r) * n_im
    Z_re, Z_im = _cdiv(z_re, z_im, 1.0 + L_re, L_im)
    return {"T_re": T_re, "T_im": T_im, "Z_re": Z_re, "Z_im": Z_im, "L_re": L_re, "L_im": L_im}


def response(kappa, I, V, groups, W):
    """Complex ``T``, ``Z/k_s`` and ``L`` at ``S = jW`` (numpy arrays)."""
    r = _old_full_response(kappa, I, V, groups, np.asarray(W, dtype=float))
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
    return math.exp(brentq(lambda y: f(math.exp(y)), a, b, xtol=1e-13, rtol=1e-13))


def _crossings(f, W, values):
    """Roots of ``f`` (in log W) between grid points where ``values`` changes sign."""
    idx = np.nonzero(np.sign(values[:-1]) * np.sign(values[1:]) < 0)[0]
    return [_root(f, math.log(W[k]), math.log(W[k + 1])) for k in idx]


def _extremum(f, W, values, largest=True):
    """The largest (or smallest) value of ``f`` near the grid's best point, polished."""
    k = int(np.argmax(values) if largest else np.argmin(values))
    best = float(values[k])
    if 0 < k < len(W) - 1:
        sign = -1.0 if largest else 1.0
        res = minimize_scalar(lambda y: sign * f(math.exp(y)), bounds=(math.log(W[k - 1]), math.log(W[k + 1])),
                              method="bounded", options={"xatol": 1e-12})
        best = max(best, -res.fun) if largest else min(best, res.fun)
    return best


def scalar_loop_shape(kappa, I, V, groups, impedance_band: float, passive_band: float | None = None) -> loopshape.LoopShape:
    """Every figure of one instance's loop (see :class:`LoopShape`).

    Parameters
    ----------
    kappa, I, V : eq 12's groups of the instance
    groups : dict
        :data:`codesign.plant.EXTENDED_GROUPS` of the instance.
    impedance_band, passive_band : float
        Upper ends of the impedance and passivity bands over ω_o.
    """
    lo, hi = loopshape.frequency_span(kappa, I, V, groups)
    W = _grid(lo, hi)
    T, _, L = response(kappa, I, V, groups, W)

    def T2(w):
        return float(abs(response(kappa, I, V, groups, w)[0]) ** 2)

    def lnL2(w):
        return float(np.log(abs(response(kappa, I, V, groups, w)[2]) ** 2))

    def imL(w):
        L1 = response(kappa, I, V, groups, w)[2]
        return float(L1.imag / abs(L1))

    p = loopshape.poles(kappa, I, V, groups)
    unstable = int(np.count_nonzero(p.real >= 0.0))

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
    return loopshape.LoopShape(unstable == 0, unstable, bandwidth, 10.0 * math.log10(peak), imp,
                     crossovers, pm, tuple(phase_x), gm, passivity, (kappa, I, V, dict(groups)))
