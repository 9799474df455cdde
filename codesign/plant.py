"""The hydro-elastic actuator model of Robinson & Pratt (2000), eqs 1–14.

Everything here is the model itself, built once and frozen:

* :func:`static_function` — CasADi Function of the physical parameters giving
  the large-force bandwidth ``omega_o`` (eq 11), the valve group ``V`` (eq 12)
  and the steady-state ratings (stall force, no-load speed, the square-root
  force–speed curve of eq 7, power, resolution, spring travel).
* :func:`response_function` — CasADi Function of ``(kappa, I, V, Omega)``
  giving the real and imaginary parts of the closed-loop force response ``T``
  (eq 13), the free-load impedance ``Z/k_s`` (eq 14) and the loop gain ``L``
  at ``S = jΩ``.  CasADi has no complex type, so the complex algebra is
  written out in real and imaginary parts.
* :func:`magnitude_polynomials` and :func:`characteristic_polynomial` — the
  same model as polynomials in ``x = Ω²`` and ``S``, for exact root finding.

The optimizers differentiate the CasADi Functions; :mod:`codesign.metrics`
evaluates them.  Inputs are SI; ``Omega`` is frequency over ``omega_o``.
"""

from __future__ import annotations

import math
from functools import lru_cache

import casadi as ca
import numpy as np

__all__ = [
    "EXTENDED_GROUPS",
    "MAX_POWER_FACTOR",
    "PADE_ORDER",
    "PHYSICAL_INPUTS",
    "RESPONSE_OUTPUTS",
    "STATIC_OUTPUTS",
    "characteristic_polynomial",
    "crossover_polynomial",
    "extended_groups",
    "extra_factors",
    "full_loop_complex",
    "full_response_complex",
    "full_response_expressions",
    "loop_phase",
    "magnitude_polynomials",
    "oil_stiffness",
    "pade",
    "physical_gains",
    "rational_loop",
    "response_expressions",
    "response_function",
    "static_expressions",
    "static_function",
]

#: ``max F·v`` on the square-root force–speed curve is this times ``P_s Q_o``
#: (at ``F = 2/3 P_s A``, ``v = Q_o/(A√3)``).
MAX_POWER_FACTOR = 2.0 / (3.0 * np.sqrt(3.0))

#: Inputs of :func:`static_function`, in order (SI units).  ``F_p`` is the
#: power point's force (0 when the task has none), ``delta`` the sensor's
#: deflection resolution.
PHYSICAL_INPUTS = ("k_s", "A", "P_s", "Q_o", "tau_v", "kappa", "I", "F_p", "delta")

STATIC_OUTPUTS = (
    "omega_o",
    "V",
    "max_force",
    "no_load_speed",
    "speed_at_power_point",
    "max_power",
    "hydraulic_power",
    "force_resolution",
    "spring_travel",
)

RESPONSE_OUTPUTS = ("T_re", "T_im", "Z_re", "Z_im", "L_re", "L_im")


def static_expressions(k_s, A, P_s, Q_o, tau_v, F_p, delta):
    """The steady-state model as expressions (CasADi or numpy).

    Parameters
    ----------
    k_s : spring rate, N/m
    A : piston area, m²
    P_s : supply pressure, Pa
    Q_o : valve's rated no-load flow at ``P_s``, m³/s
    tau_v : valve time constant, s
    F_p : force of the power point, N
    delta : sensor deflection resolution, m

    Returns
    -------
    dict
        Keys of :data:`STATIC_OUTPUTS`, SI units (``omega_o`` in rad/s).
    """
    symbolic = any(isinstance(v, (ca.SX, ca.MX, ca.DM)) for v in (k_s, A, P_s, Q_o, tau_v, F_p, delta))
    fmax, sqrt = (ca.fmax, ca.sqrt) if symbolic else (np.fmax, np.sqrt)
    stall = P_s * A
    v_nl = Q_o / A
    # eq 11 with C_l = Q_o/P_s (the linearised saturation of eq 8).
    omega_o = k_s * Q_o / (P_s * A**2)
    return {
        "omega_o": omega_o,
        "V": 1.0 / (tau_v * omega_o),
        "max_force": stall,
        "no_load_speed": v_nl,
        # eq 7: the square-root orifice; zero beyond stall.
        "speed_at_power_point": v_nl * sqrt(fmax(0.0, 1.0 - F_p / stall)),
        "max_power": MAX_POWER_FACTOR * P_s * Q_o,
        "hydraulic_power": P_s * Q_o,
        "force_resolution": k_s * delta,
        "spring_travel": stall / k_s,
    }


def _cdiv(a_re, a_im, b_re, b_im):
    den = b_re**2 + b_im**2
    return (a_re * b_re + a_im * b_im) / den, (a_im * b_re - a_re * b_im) / den


def response_expressions(kappa, I, V, W):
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


def response_part(kappa, I, V, W, which: str):
    """One of ``T``, ``Z/k_s``, ``L`` (``which``: ``"T"``, ``"Z"``, ``"L"``) of
    :func:`response_expressions` as (real, imaginary), by the same arithmetic, so to the bit
    the same numbers, without the other two (a dense check of 4000 frequencies needs one)."""
    if which == "L":
        return _cdiv(kappa * V * I, kappa * V * W, -V * W**2, -(W**3))
    den_re = kappa * I * V - V * W**2
    den_im = kappa * V * W - W**3
    if which == "T":
        return _cdiv(kappa * V * I, kappa * V * W, den_re, den_im)
    return _cdiv(V * W**2, W**3, den_re, den_im)


@lru_cache(maxsize=1)
def static_function() -> ca.Function:
    """CasADi Function ``static(k_s, A, P_s, Q_o, tau_v, kappa, I, F_p, delta)``.

    Returns
    -------
    casadi.Function
        Named outputs :data:`STATIC_OUTPUTS`.
    """
    args = {name: ca.SX.sym(name) for name in PHYSICAL_INPUTS}
    out = static_expressions(args["k_s"], args["A"], args["P_s"], args["Q_o"], args["tau_v"],
                             args["F_p"], args["delta"])
    return ca.Function("static", list(args.values()), [out[k] for k in STATIC_OUTPUTS],
                       list(args), list(STATIC_OUTPUTS))


@lru_cache(maxsize=1)
def response_function() -> ca.Function:
    """CasADi Function ``response(kappa, I, V, Omega)`` of eqs 13–14 and ``L``.

    Scalar in, scalar out; ``.map(n)`` evaluates it on a grid of ``n``
    frequencies.

    Returns
    -------
    casadi.Function
        Named outputs :data:`RESPONSE_OUTPUTS`.
    """
    kappa, I, V, W = (ca.SX.sym(n) for n in ("kappa", "I", "V", "Omega"))
    out = response_expressions(kappa, I, V, W)
    return ca.Function("response", [kappa, I, V, W], [out[k] for k in RESPONSE_OUTPUTS],
                       ["kappa", "I", "V", "Omega"], list(RESPONSE_OUTPUTS))


def characteristic_polynomial(kappa: float, I: float, V: float) -> np.ndarray:
    """Closed-loop characteristic polynomial ``S³ + V S² + κV S + κIV`` (highest power first)."""
    return np.array([1.0, V, kappa * V, kappa * I * V])


def magnitude_polynomials(kappa: float, I: float, V: float):
    """``|T|²`` and ``|Z/k_s|²`` as ratios of polynomials in ``x = Ω²``.

    Returns
    -------
    (N_T, N_Z, D) : numpy.polynomial.Polynomial
        ``|T(jΩ)|² = N_T(x)/D(x)`` and ``|Z(jΩ)/k_s|² = N_Z(x)/D(x)``.
    """
    P = np.polynomial.Polynomial
    # |den|² = V²(κI − x)² + x(κV − x)²
    D = V**2 * P([kappa * I, -1.0]) ** 2 + P([0.0, 1.0]) * P([kappa * V, -1.0]) ** 2
    N_T = (kappa * V) ** 2 * P([I**2, 1.0])
    N_Z = P([0.0, 0.0, 1.0]) * P([V**2, 1.0])
    return N_T, N_Z, D


def crossover_polynomial(kappa: float, I: float, V: float):
    """``|L(jΩ)|² = 1`` as a cubic in ``x = Ω²``: ``x³ + V²x² − κ²V²x − κ²V²I²``.

    It has exactly one positive root (one sign change), and ``|L|`` falls
    monotonically, so that root is the unique unit-gain crossover.
    """
    P = np.polynomial.Polynomial
    return P([-(kappa * V * I) ** 2, -(kappa * V) ** 2, V**2, 1.0])


def physical_gains(kappa: float, I: float, omega_o: float, k_s: float, A: float, K_v: float):
    """PI gains of eq 3 from the dimensionless groups (eq 12).

    Parameters
    ----------
    kappa, I : dimensionless loop gain and integral zero
    omega_o : rad/s
    k_s : N/m
    A : m²
    K_v : valve flow gain, m³/s per A (rated flow over rated current)

    Returns
    -------
    (K, K_i) : tuple of float
        ``K`` in A/N (current per newton of force error), ``K_i`` in rad/s.
    """
    return kappa * omega_o * A / (k_s * K_v), I * omega_o


# ---------------------------------------------------------------------------
# The completed plant (DESIGN.md Part 2): oil column, piston mass, the valve's
# second-order stage and the digital PI, as factors of the loop gain.
#
# With the oil column a spring k_h between the "ideal" piston position
# x_q = Q/(A s) and the piston, and the piston's mass m_p damped by c,
#     m_p s² x_p = k_h (x_q − x_p) − k_s (x_p − x_l) − c s x_p,
# the spring force at a fixed load is F = k_s k_h x_q / M(s) with
# M = m_p s² + c s + k_h + k_s = (k_s + k_h) N_h(s),
# N_h = s²/ω_h² + 2ζ_h s/ω_h + 1, ω_h² = (k_s + k_h)/m_p.  So the loop is the
# paper's times H = D·W_v·r/N_h, r = k_h/(k_s + k_h), and with x_l free
#     Z/k_s = −(1 − (1 − r)/N_h)/(1 + L).
# Every factor is 1 in its limit (β → ∞, m_p → 0, ω_v → ∞, T → 0).
# ---------------------------------------------------------------------------

#: Dimensionless groups of the completed plant beyond eq 12's, each absent when
#: its term is: ``r`` = k_h/(k_s + k_h); ``Wh``, ``zh`` the oil-column resonance
#: over ω_o and its damping; ``Wv``, ``zv`` the valve's second-order stage;
#: ``th`` = T ω_o (sample period) and ``td`` = T_d ω_o (computation delay).
EXTENDED_GROUPS = ("r", "Wh", "zh", "Wv", "zv", "th", "td")


def _cmul(a_re, a_im, b_re, b_im):
    return a_re * b_re - a_im * b_im, a_re * b_im + a_im * b_re


def _is_symbolic(*values) -> bool:
    return any(isinstance(v, (ca.SX, ca.MX, ca.DM)) for v in values)


def _extra_complex(groups: dict, W: np.ndarray):
    """:func:`extra_factors` in numpy's complex arithmetic: ``(H, 1/N_h)`` as complex arrays."""
    H = np.ones(W.shape, dtype=complex)
    if "Wv" in groups:
        x = W / groups["Wv"]
        H /= 1.0 - x * x + 2j * groups["zv"] * x
    if "Wh" in groups:
        x = W / groups["Wh"]
        n = 1.0 / (1.0 - x * x + 2j * groups["zh"] * x)
    else:
        n = np.ones(W.shape, dtype=complex)
    H *= groups.get("r", 1.0) * n
    if "th" in groups:
        # Zero-order hold (1 − e^{−jWθ})/(jWθ) = e^{−jWθ/2}·sin(Wθ/2)/(Wθ/2).
        half = 0.5 * W * groups["th"]
        H *= np.sin(half) / half * np.exp(-1j * half)
    if "td" in groups:
        H *= np.exp(-1j * W * groups["td"])
    return H, n


def extra_factors(groups: dict, W):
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
    if not _is_symbolic(W, *groups.values()):
        H, n = _extra_complex(groups, np.asarray(W, dtype=float))
        return H.real, H.imag, n.real, n.imag
    sin, cos = ca.sin, ca.cos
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


def _loop_complex(kappa, I, V, groups: dict, W: np.ndarray):
    """``L(jW)`` as a complex array, and ``1/N_h`` (re, im) for the impedance."""
    S = 1j * W
    H_re, H_im, n_re, n_im = extra_factors(groups, W)  # looked up here: the tests mutate the model there
    # The paper's loop κV(S + I)/(S²(S + V)) times H: digital · valve stage · r/N_h.
    return kappa * V * (S + I) / (S * S * (S + V)) * (H_re + 1j * H_im), n_re, n_im


def full_loop_complex(kappa, I, V, groups: dict, W):
    """``L(jW)`` of the completed plant alone, a complex numpy array (what the Nyquist count needs)."""
    return _loop_complex(kappa, I, V, groups, np.asarray(W, dtype=float))[0]


def full_response_complex(kappa, I, V, groups: dict, W):
    """``T``, ``Z/k_s`` and ``L`` of the completed plant at ``S = jW`` as complex numpy arrays.

    The numeric twin of :func:`full_response_expressions` (the same formulas
    in numpy's complex arithmetic, the same numbers up to rounding): one
    product per factor instead of the real/imaginary temporaries the CasADi
    form needs, so the analysis (:mod:`codesign.loopshape`) pays little per call.
    """
    W = np.asarray(W, dtype=float)
    L, n_re, n_im = _loop_complex(kappa, I, V, groups, W)
    one_L = 1.0 + L
    r = groups.get("r", 1.0)
    # Z/k_s = −(1 − (1 − r)/N_h)/(1 + L)
    return L / one_L, -(1.0 - (1.0 - r) * (n_re + 1j * n_im)) / one_L, L


def full_response_expressions(kappa, I, V, groups: dict, W):
    """``T``, ``Z/k_s`` and ``L`` of the completed plant at ``S = jW``, in real and imaginary parts.

    With ``groups`` empty this is :func:`response_expressions` (the same
    numbers up to rounding); the first wave keeps that function.

    Returns
    -------
    dict
        Keys of :data:`RESPONSE_OUTPUTS`.
    """
    if not _is_symbolic(kappa, I, V, W, *groups.values()):
        T, Z, L = full_response_complex(kappa, I, V, groups, W)
        return {"T_re": T.real, "T_im": T.imag, "Z_re": Z.real, "Z_im": Z.imag, "L_re": L.real, "L_im": L.imag}
    base = response_expressions(kappa, I, V, W)
    H_re, H_im, n_re, n_im = extra_factors(groups, W)
    L_re, L_im = _cmul(base["L_re"], base["L_im"], H_re, H_im)
    T_re, T_im = _cdiv(L_re, L_im, 1.0 + L_re, L_im)
    r = groups.get("r", 1.0)
    # Z/k_s = −(1 − (1 − r)/N_h)/(1 + L)
    z_re, z_im = -(1.0 - (1.0 - r) * n_re), (1.0 - r) * n_im
    Z_re, Z_im = _cdiv(z_re, z_im, 1.0 + L_re, L_im)
    return {"T_re": T_re, "T_im": T_im, "Z_re": Z_re, "Z_im": Z_im, "L_re": L_re, "L_im": L_im}


def loop_phase(kappa, I, V, groups: dict, W):
    """Continuous phase of ``L(jW)`` in rad (no wrapping): the sum of its factors' phases.

    Valid while ``Wθ < 2π`` (below the hold's first notch), which covers every
    crossover a sane loop has.
    """
    symbolic = _is_symbolic(W, I, V, *groups.values())
    atan, atan2 = (ca.atan, ca.atan2) if symbolic else (np.arctan, np.arctan2)
    phase = -math.pi + atan(W / I) - atan(W / V)
    if "Wv" in groups:
        x = W / groups["Wv"]
        phase = phase - atan2(2.0 * groups["zv"] * x, 1.0 - x**2)
    if "Wh" in groups:
        x = W / groups["Wh"]
        phase = phase - atan2(2.0 * groups["zh"] * x, 1.0 - x**2)
    if "th" in groups:
        phase = phase - 0.5 * W * groups["th"]
    if "td" in groups:
        phase = phase - W * groups["td"]
    return phase


def oil_stiffness(bulk_modulus, oil_volume, area, annulus=None):
    """``k_h`` of the oil column, N/m: both chambers at mid-stroke, ``β(A_1² + A_2²)/V``.

    For a double-rod cylinder (``annulus`` None, both sides ``A``) this is
    DESIGN.md's ``2βA²/V``.
    """
    A2 = area if annulus is None else annulus
    return bulk_modulus * (area**2 + A2**2) / oil_volume


def extended_groups(values: dict, omega_o: float, k_s: float, k_h=None) -> dict:
    """The :data:`EXTENDED_GROUPS` of one plant instance from its physical values (SI).

    Parameters
    ----------
    values : dict
        Optional keys ``piston_mass``, ``hydraulic_damping``,
        ``valve_natural_frequency`` (rad/s), ``valve_damping``,
        ``control_rate`` (rad/s, of the sampling), ``control_delay`` (s).
    omega_o : eq 11 of the instance, rad/s
    k_s : N/m
    k_h : oil-column stiffness, N/m, or None for incompressible oil
    """
    out = {}
    if k_h is not None:
        out["r"] = k_h / (k_s + k_h)
        if values.get("piston_mass") is not None:
            sqrt = ca.sqrt if _is_symbolic(k_h, k_s, values["piston_mass"]) else np.sqrt
            out["Wh"] = sqrt((k_s + k_h) / values["piston_mass"]) / omega_o
            out["zh"] = values.get("hydraulic_damping", 0.1)
    if values.get("valve_natural_frequency") is not None:
        out["Wv"] = values["valve_natural_frequency"] / omega_o
        out["zv"] = values.get("valve_damping", 0.7)
    if values.get("control_rate") is not None:
        out["th"] = 2.0 * math.pi / values["control_rate"] * omega_o
    if values.get("control_delay") is not None:
        out["td"] = values["control_delay"] * omega_o
    return out


def pade(order: int) -> tuple[np.ndarray, np.ndarray]:
    """(numerator, denominator) of the ``(n, n)`` Padé approximant of ``e^{−x}``, lowest power first."""
    n = order
    c = [math.factorial(2 * n - k) * math.factorial(n) / (math.factorial(2 * n) * math.factorial(k)
                                                        * math.factorial(n - k)) for k in range(n + 1)]
    den = np.array(c)
    num = np.array([ck * (-1.0) ** k for k, ck in enumerate(c)])
    return num, den


#: Padé order of each delay in the rational model (poles only; never used in the metrics' responses).
PADE_ORDER = 8


def rational_loop(kappa: float, I: float, V: float, groups: dict, order: int = PADE_ORDER):
    """``L(S)`` of the completed plant as (numerator, denominator) Polynomials in ``S``.

    The delay and the hold's ``e^{−Sθ}`` are Padé approximants of ``order``;
    the hold's ``(1 − e^{−Sθ})/(Sθ)`` becomes ``(d − n)/(Sθ d)`` with the odd
    polynomial ``d − n`` divided by ``S`` exactly.
    """
    P = np.polynomial.Polynomial
    num = P([kappa * V * I, kappa * V])
    den = P([0.0, 0.0, V, 1.0])
    if "Wv" in groups:
        den = den * P([1.0, 2.0 * groups["zv"] / groups["Wv"], 1.0 / groups["Wv"] ** 2])
    num = num * groups.get("r", 1.0)
    if "Wh" in groups:
        den = den * P([1.0, 2.0 * groups["zh"] / groups["Wh"], 1.0 / groups["Wh"] ** 2])
    for key in ("th", "td"):
        if key not in groups:
            continue
        theta = groups[key]
        pn, pd = pade(order)
        scale = theta ** np.arange(order + 1)
        pn, pd = P(pn * scale), P(pd * scale)
        if key == "td":
            num, den = num * pn, den * pd
        else:
            diff = (pd - pn).coef  # only odd powers: divisible by S
            num = num * P(diff[1:] / theta)
            den = den * pd
    return num, den
