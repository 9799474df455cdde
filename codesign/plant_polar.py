"""The completed plant's loop in polar form, for the NLP's rows (issue 17).

``ln |L|²`` as the sum of its factors' log-magnitudes and ``L = m e^{jφ}``
with the continuous phase of :func:`codesign.plant.loop_phase`: the same
numbers as :func:`codesign.plant.full_response_expressions` up to rounding,
but a sum of logs and arctangents instead of a chain of complex products,
which costs IPOPT's exact Hessian of the completed-plant NLP about half
(:mod:`codesign.nlp_full`).  Works on CasADi expressions and numpy arrays.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .plant import _is_symbolic, loop_phase

__all__ = ["ideal_log_mag2", "loop_gain_log2", "loop_polar", "polar_response"]


def loop_gain_log2(kappa, I, V, groups: dict, W, hold: bool = True):
    """``ln |L(jW)|²`` of the completed plant as the sum of its factors' log-magnitudes.

    The same number as ``ln(L_re² + L_im²)`` from :func:`full_response_expressions`
    (up to rounding), without the complex products: the delay has no
    magnitude, the hold only ``sinc²``.  The NLP's gain rows use it, so IPOPT
    differentiates a sum of logs instead of a chain of products (a smaller Hessian).
    """
    symbolic = _is_symbolic(W, kappa, I, V, *groups.values())
    log, sin = (ca.log, ca.sin) if symbolic else (np.log, np.sin)
    W2 = W * W
    # |κV(jW + I)/((jW)²(jW + V))|²
    out = 2.0 * log(kappa * V) + log(I * I + W2) - 2.0 * log(W2) - log(V * V + W2)
    for key, z in (("Wv", "zv"), ("Wh", "zh")):
        if key in groups:
            x2 = W2 / groups[key] ** 2
            out = out - log((1.0 - x2) ** 2 + 4.0 * groups[z] ** 2 * x2)
    if "r" in groups:
        out = out + 2.0 * log(groups["r"])
    if hold and "th" in groups:
        half = 0.5 * W * groups["th"]
        out = out + log(sin(half) ** 2) - 2.0 * log(half)
    return out


def ideal_log_mag2(kappa, I, V, W, which: str):
    """``ln|T|²``, ``ln|Z/k_s|²`` or ``ln|L|²`` (``which``: ``"T"``, ``"Z"``, ``"L"``) of the paper's loop.

    The log of :func:`codesign.plant.response_part`'s ``re² + im²`` written as
    ``ln|numerator|² − ln|denominator|²`` of eqs 13–14, each a sum of logs of
    real polynomials in ``W``: the same numbers up to rounding, without the
    complex division, so the paper's NLP rows (:meth:`codesign.nlp.CoDesignNLP._build_ideal`)
    cost IPOPT's exact Hessian 40 % of the nodes (issue 17).  Works on
    CasADi expressions and numpy arrays.
    """
    log = ca.log if _is_symbolic(W, kappa, I, V) else np.log
    W2 = W * W
    if which == "L":  # κV(I + jW) / ((jW)²(jW + V))
        return 2.0 * log(kappa * V) + log(I * I + W2) - 2.0 * log(W2) - log(V * V + W2)
    # the characteristic polynomial κV(I + jW) − W²(jW + V) = (κIV − VW²) + jW(κV − W²)
    ln_den = log((kappa * I * V - V * W2) ** 2 + W2 * (kappa * V - W2) ** 2)
    if which == "T":  # κV(I + jW) / den
        return 2.0 * log(kappa * V) + log(I * I + W2) - ln_den
    return 2.0 * log(W2) + log(V * V + W2) - ln_den  # Z/k_s = (jW)²(jW + V) / den


def loop_polar(kappa, I, V, groups: dict, W):
    """``L(jW)`` of the completed plant in polar form: ``(ln |L|², Re L, Im L)``.

    ``L = m e^{jφ}`` with ``φ`` the continuous phase of :func:`loop_phase`
    and ``m`` the magnitude of the other factors times the hold's signed
    ``sin(Wθ/2)/(Wθ/2)`` (its sign carries the half-turns past each notch, so
    this is exact at every frequency).  The same numbers as
    :func:`full_response_expressions` up to rounding; the NLP's rows through
    ``1 + L`` use it because a sum of logs and arctangents costs IPOPT's
    Hessian a fraction of the chain of complex products.
    """
    symbolic = _is_symbolic(W, kappa, I, V, *groups.values())
    exp, sin, cos, log = (ca.exp, ca.sin, ca.cos, ca.log) if symbolic else (np.exp, np.sin, np.cos, np.log)
    ln_rest = loop_gain_log2(kappa, I, V, groups, W, hold=False)
    m = exp(0.5 * ln_rest)
    ln2 = ln_rest
    if "th" in groups:
        half = 0.5 * W * groups["th"]
        sinc = sin(half) / half
        m = m * sinc
        ln2 = ln2 + log(sinc**2)
    phi = loop_phase(kappa, I, V, groups, W)
    return ln2, m * cos(phi), m * sin(phi)


def polar_response(kappa, I, V, groups: dict, W):
    """The NLP's rows through ``1 + L``, from :func:`loop_polar` (the same values, a smaller Hessian).

    Returns
    -------
    dict
        ``lnL2`` = ``ln|L|²``, ``lnT2`` = ``ln|T|²``, ``lnZ2`` = ``ln|Z/k_s|²`` and
        ``index`` = ``Re Z_m/|Z_m|`` = ``−Im Z/|Z|`` of the motion impedance ``Z_m = −Z/(jW)``.
    """
    log, sqrt = (ca.log, ca.sqrt) if _is_symbolic(W, kappa, I, V, *groups.values()) else (np.log, np.sqrt)
    ln2, L_re, L_im = loop_polar(kappa, I, V, groups, W)
    w_re, w_im = 1.0 + L_re, L_im
    w2 = w_re**2 + w_im**2
    # z = 1 − (1 − r)/N_h, and Z/k_s = −z/w = −z·conj(w)/|w|²
    r = groups.get("r", 1.0)
    if "Wh" in groups:
        x = W / groups["Wh"]
        d = (1.0 - x**2) ** 2 + (2.0 * groups["zh"] * x) ** 2
        z_re, z_im = 1.0 - (1.0 - r) * (1.0 - x**2) / d, (1.0 - r) * 2.0 * groups["zh"] * x / d
    else:
        z_re, z_im = r + 0.0 * W, 0.0 * W
    z2 = z_re**2 + z_im**2
    return {"lnL2": ln2, "lnT2": ln2 - log(w2), "lnZ2": log(z2) - log(w2),
            "index": (z_im * w_re - z_re * w_im) / sqrt(z2 * w2)}
