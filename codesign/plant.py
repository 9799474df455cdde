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

from functools import lru_cache

import casadi as ca
import numpy as np

__all__ = [
    "PHYSICAL_INPUTS",
    "STATIC_OUTPUTS",
    "RESPONSE_OUTPUTS",
    "static_function",
    "response_function",
    "static_expressions",
    "response_expressions",
    "characteristic_polynomial",
    "magnitude_polynomials",
    "crossover_polynomial",
    "physical_gains",
    "MAX_POWER_FACTOR",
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
