"""Duty cycles: the task's own trajectory, its flow, its energy and its tracking error.

A cycle is one period of the load's motion: time, the force on the load and the
load's position (a CSV file, :func:`read_cycle`).  With a spring ``k_s`` in
series the piston sits at ``x_p = x_l + F/k_s``, so

* the flow is ``Q = A ẋ_p = A (ẋ_l + Ḟ/k_s)`` and the load pressure ``P_L = F/A``,
  ``A`` the area of the direction of motion: a single-rod cylinder drives its
  cap side ``A`` extending (``ẋ_p ≥ 0``) and the annulus ``A_ret`` retracting
  (:func:`direction_areas`), as :mod:`codesign.simulate_full` does;
* the valve passes at most ``Q_avail = Q_o √((P_s − s P_L)/P_s)``, ``s = sign(Q P_L)``
  (the drop across the valve is ``P_s − P_L`` when the load resists the motion,
  ``P_s + P_L`` when it overruns); the **flow margin** is ``min Q_avail/|Q|``;
* a constant-pressure supply delivers ``P_s ∫|Q| dt`` per cycle (**energy**), and
  that over the period is the **mean power**;
* the closed loop (eqs 13–14) commanded with the cycle's force while the load
  follows the cycle's motion gives ``F_l = T F_d + Z x_l``.  Since
  ``Z = −k_s (1 − T)`` the error is ``F_d − F_l = (1 − T)(F_d + k_s x_l)``: the
  loop's sensitivity applied to ``k_s x_p``, the spring force the piston must
  make by moving.  **Tracking error**: ``max |F_d − F_l| / max |F_d|`` on the
  cycle's harmonics (a single rod's loop differs by direction; each
  direction's loop is taken through the whole cycle and the worse counts);
* the spring deflects ``δ = F/k_s``: **spring travel** ``max |δ|``.

A spring matched to a bouncing load (``F = F_0 − m ω² x_l``, ``k_s = m ω²``)
makes ``x_p`` constant: no flow, no energy, no tracking error.

Derivatives are spectral (FFT) for a periodic cycle; a file that says
``# periodic: false`` gets second-order finite differences, a trapezoid
integral, and its tracking error from the even extension (the cycle played
forward and back, so the wrap-around adds no jump).

:func:`duty_metrics` evaluates one design (numpy); :func:`nlp_rows` writes the
same quantities as smooth CasADi rows ``g ≥ 0`` for the co-design NLP, the
flow-margin row at every sample.  This module is compute only.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

# The tracking error's FFT lives in codesign.duty_fft; its names are this module's too.
from .duty_fft import fft_pays, synthesis_rows

# The cycle itself and its file live in codesign.duty_file; they are this module's public names too.
from .duty_file import (
    CLOSURE_TOLERANCE,
    MIN_SAMPLES,
    CycleError,
    DutyCycle,
    make_cycle,
    read_cycle,
)

__all__ = [
    "CLOSURE_TOLERANCE",
    "DUTY_METRIC_KEYS",
    "DUTY_REQUIREMENTS",
    "MIN_SAMPLES",
    "SMOOTHING",
    "CycleError",
    "DutyCycle",
    "DutyResult",
    "analyze_cycle",
    "direction_areas",
    "duty_metrics",
    "fft_pays",
    "make_cycle",
    "nlp_rows",
    "read_cycle",
    "synthesis_rows",
]

DUTY_METRIC_KEYS = (
    "duty_flow_margin",
    "duty_peak_flow",
    "duty_energy_per_cycle",
    "duty_mean_power",
    "duty_tracking_error",
    "duty_spring_travel",
)

#: Requirement name → (metric, sense, dimension, task-file field under ``requirements``).
DUTY_REQUIREMENTS: dict[str, tuple[str, str, str, str]] = {
    "duty_flow": ("duty_flow_margin", "min", "dimensionless", "duty_cycle.flow_margin"),
    "duty_power": ("duty_mean_power", "max", "power", "duty_cycle.max_mean_power"),
    "duty_tracking": ("duty_tracking_error", "max", "dimensionless", "duty_cycle.tracking_error"),
    "duty_travel": ("duty_spring_travel", "max", "length", "duty_cycle.spring_travel"),
}

#: Relative smoothing of the NLP's ``|·|`` and ``sign`` of the piston speed
#: ``v = ẋ_l + Ḟ/k_s``: ``|v| ≈ √(v² + ε²)``, ``sign(v) ≈ tanh`` (see
#: :func:`nlp_rows`), with
#: ``ε`` this fraction of the largest ``|ẋ_l|`` (the energy is overstated, on
#: the safe side, by at most ``ε P_s A`` of mean power).  The energy is a sum
#: of ``|v_k|`` over the samples, piecewise linear in ``1/k_s`` with a kink per
#: sample.  On the hopping task 0.3 % lets IPOPT converge from 7 of 9 starts
#: (1e-3: 2 of 9, 1e-4: none), and the energy's argmin moves by about as much
#: (0.004 of log-margin on the impedance stage after it; 1 % gave 0.01).
SMOOTHING = 3e-3

# ---------------------------------------------------------------------------
# The metrics of one design (numpy).
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class DutyResult:
    """One design on one cycle: the metrics and the signals behind them (SI).

    Attributes
    ----------
    metrics : Mapping[str, float]
        Keys :data:`DUTY_METRIC_KEYS`.
    flow, available, load_pressure, tracked_force : numpy.ndarray
        ``Q`` (m³/s), ``Q_avail`` (m³/s), ``P_L`` (Pa) and ``F_l`` (N) at the samples.
    """

    metrics: Mapping[str, float]
    flow: np.ndarray
    available: np.ndarray
    load_pressure: np.ndarray
    tracked_force: np.ndarray


def _harmonics(cycle: DutyCycle):
    """What the tracking error needs: the even-extended series of F and x, and the base frequency.

    Returns ``(Fh, Xh, weights, n_samples, w1)``: rfft coefficients of force
    and position (on the extended grid for a cycle that is not periodic), the
    weight of each harmonic in the real inverse transform, the extended sample
    count and the base angular frequency (rad/s).
    """
    F, x = cycle.force, cycle.position
    if not cycle.periodic:
        F = np.concatenate([F, F[-2:0:-1]])
        x = np.concatenate([x, x[-2:0:-1]])
    n = F.size
    w = np.full(n // 2 + 1, 2.0)
    w[0] = 1.0
    if n % 2 == 0:
        w[-1] = 1.0
    return np.fft.rfft(F), np.fft.rfft(x), w, n, 2.0 * math.pi / (n * cycle.step)


def _synthesis(cycle: DutyCycle):
    """Matrices ``C, S`` with ``e_k = C @ Re(c) + S @ Im(c)`` for rfft coefficients ``c`` (at the samples)."""
    _, _, w, n, _ = _harmonics(cycle)
    m = cycle.time.size
    theta = 2.0 * math.pi * np.outer(np.arange(m), np.arange(w.size)) / n
    return w * np.cos(theta) / n, -w * np.sin(theta) / n


def _sensitivity(kappa, I, V, Omega):
    """``1 − T(jΩ)`` (eq 13) in real and imaginary parts."""
    from .plant import response_expressions

    with np.errstate(divide="ignore", invalid="ignore"):  # L's own pole at Ω = 0, unused here
        r = response_expressions(kappa, I, V, Omega)
    return 1.0 - r["T_re"], -r["T_im"]


def _drop(Q, P_L, P_s):
    """The pressure drop across the valve's metering edges: ``P_s − s |P_L|``, ``s = sign(Q P_L)``.

    ``s = +1`` when the load resists the motion (the valve has ``P_s − |P_L|``
    left), ``−1`` when it overruns (``P_s + |P_L|``); that is
    ``P_s − sign(Q) P_L``, the symmetric valve's four-quadrant law.  A piston
    at rest (``Q = 0``) is taken as resisting.
    """
    s = np.where(np.asarray(Q) * np.asarray(P_L) < 0.0, -1.0, 1.0)
    return P_s - s * np.abs(P_L)


def direction_areas(values: Mapping, instance: str = "nominal"):
    """``(A_ext, A_ret)``: the areas a cylinder drives extending and retracting, m².

    Parameters
    ----------
    values : mapping
        The physical values of one plant instance (:class:`codesign.scenarios.Instance`):
        ``piston_area`` is the area that instance drives, ``rod_diameter``
        (absent or None: a double-rod cylinder) the rod's.
    instance : str
        The instance's name; one ending in ``"retract"`` drives the annulus,
        so its ``piston_area`` is ``A_ret`` and the cap is ``A_ret + πd²/4``.

    Floats and CasADi expressions alike.
    """
    A, rod = values["piston_area"], values.get("rod_diameter")
    if rod is None:
        return A, A
    section = math.pi * rod**2 / 4.0
    if instance.endswith("retract"):
        return A + section, A
    return A, A - section


def analyze_cycle(cycle: DutyCycle, params: Mapping[str, float]) -> DutyResult:
    """The duty metrics of one design on ``cycle``.

    Parameters
    ----------
    cycle : DutyCycle
    params : mapping
        ``k_s`` (N/m), ``A`` (m², the area extending), ``P_s`` (Pa), ``Q_o``
        (m³/s), ``kappa``, ``I``, ``V`` (eq 12) and ``omega_o`` (rad/s, eq 11)
        of the loop the tracking error is taken on; optionally ``A_ret`` (m²,
        the area retracting, ``A`` by default: a double-rod cylinder).

    Returns
    -------
    DutyResult
    """
    k_s, A, P_s, Q_o = (float(params[k]) for k in ("k_s", "A", "P_s", "Q_o"))
    A_ret = float(params.get("A_ret", A))
    F = cycle.force
    xdot, Fdot = cycle.rates()
    v = xdot + Fdot / k_s  # the piston's speed
    area = np.where(v >= 0.0, A, A_ret)
    Q = area * v
    P_L = F / area
    avail = Q_o * np.sqrt(np.clip(_drop(Q, P_L, P_s) / P_s, 0.0, None))
    absQ = np.abs(Q)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(absQ > 0.0, avail / absQ, np.where(avail > 0.0, math.inf, 0.0))
    energy = P_s * float(np.dot(cycle.weights(), absQ))

    Fh, Xh, _, n, w1 = _harmonics(cycle)
    Sr, Si = _sensitivity(float(params["kappa"]), float(params["I"]), float(params["V"]),
                          w1 * np.arange(Fh.size) / float(params["omega_o"]))
    Yh = Fh + k_s * Xh  # k_s x_p's series
    E = (Sr + 1j * Si) * Yh
    error = np.fft.irfft(E, n)[: F.size]
    peak_force = float(np.max(np.abs(F)))
    metrics = {
        "duty_flow_margin": float(np.min(ratio)),
        "duty_peak_flow": float(np.max(absQ)),
        "duty_energy_per_cycle": energy,
        "duty_mean_power": energy / cycle.duration,
        "duty_tracking_error": float(np.max(np.abs(error))) / peak_force,
        "duty_spring_travel": peak_force / k_s,
    }
    return DutyResult(metrics, Q, avail, P_L, F - error)


def duty_metrics(cycle: DutyCycle, params: Mapping[str, float]) -> dict[str, float]:
    """The metrics of :func:`analyze_cycle` alone (keys :data:`DUTY_METRIC_KEYS`)."""
    return dict(analyze_cycle(cycle, params).metrics)


# ---------------------------------------------------------------------------
# The same, as smooth rows of the co-design NLP (CasADi).
# ---------------------------------------------------------------------------


def nlp_rows(cycle: DutyCycle, metric: str, required, sym: Mapping, level, smoothing: float = SMOOTHING):
    """Rows ``g ≥ 0`` of one duty requirement, each meaning ``ln margin ≥ level``.

    Parameters
    ----------
    cycle : DutyCycle
    metric : str
        A key of :data:`DUTY_METRIC_KEYS` that a requirement bounds
        (``duty_flow_margin`` as a floor, the others as ceilings).
    required : float or casadi.SX
        The bound (SI); a CasADi parameter lets the problems of one cycle that differ in the bound (a
        sweep over it) share one built NLP (:mod:`codesign.nlp_structure`).
    sym : mapping
        CasADi expressions ``k_s, A, P_s, Q_o, kappa, I, V, omega_o`` and
        optionally ``A_ret`` (as :func:`analyze_cycle`'s ``params``).
    level : casadi.SX
        The log-margin the rows must reach.
    smoothing : float
        See :data:`SMOOTHING`; 0 gives the exact (non-smooth) forms.

    Returns
    -------
    list of casadi.SX
        The flow margin and the tracking error give one row per sample, the
        others one row.  The flow-margin rows are the squared margin written
        without a logarithm, ``1 − s̃ P_L/P_s − (m e^level)² Q²/Q_o² ≥ 0``
        (defined, and smooth, even where the valve has no pressure left);
        the tracking error gives two rows per sample,
        ``m e^(−level) ∓ e_k/max|F| ≥ 0``, ``e_k`` synthesised from the harmonics by
        :func:`synthesis_rows` (an FFT) where :func:`fft_pays`, else by the matrices of
        :func:`_synthesis`; the others are log-margins.
    """
    import casadi as ca

    k_s, A, P_s, Q_o = (sym[k] for k in ("k_s", "A", "P_s", "Q_o"))
    A_ret = sym.get("A_ret", A)
    single = sym.get("A_ret") is not None
    F = cycle.force
    xdot, Fdot = cycle.rates()
    peak_force = float(np.max(np.abs(F)))
    ln_req = ca.log(required) if not isinstance(required, (int, float)) else math.log(required)
    if metric == "duty_spring_travel":
        return [ln_req - (math.log(peak_force) - ca.log(k_s)) - level]
    if metric == "duty_flow_margin":
        # The drop P_s − sign(Q) P_L with sign(Q) = sign(v) smoothed on the safe
        # side: tanh's step sits 10 ε into the overrunning half (a slow
        # overrunning piston counts as resisting), so it errs by ≤ 4e-9 where the
        # load resists.  Where v is that small so is Q²: the row then only asks
        # |F| < P_s A.
        eps = smoothing * float(np.max(np.abs(xdot))) + 1e-300
        scale = (required * ca.exp(level)) ** 2
        # Every sample at once, as vectors: the same operations on the same operands as one row at a
        # time (so the same values to the bit), written by a few calls instead of some 2000 (issue 17).
        # The scalars repeated, so that each row has its own P_s·A and Q_o² nodes, as one row at a time
        # made them: the same graph, hence the same derivatives to the bit (IPOPT's paths on the hopping
        # leg follow the rounding of the Hessian).
        n = len(F)
        P_s, Q_o, A, A_ret = (ca.repmat(x, n, 1) for x in (P_s, Q_o, A, A_ret))
        f = ca.DM(F)
        v = ca.DM(xdot) + ca.DM(Fdot) / k_s  # the piston's speed, Q over the area of its direction
        if smoothing > 0:
            s = ca.tanh((v + ca.DM(10.0 * eps * np.copysign(1.0, F))) / eps)
            # A single rod's area steps at v = 0; 10 ε into the extending half, so that
            # a slow piston counts the annulus's (higher) load pressure, as it errs above.
            area = A_ret + (A - A_ret) * 0.5 * (1.0 + ca.tanh((v - 10.0 * eps) / eps)) if single else A
        else:
            s = ca.if_else(v * f < 0, ca.sign(v), 1.0)
            area = ca.if_else(v >= 0, A, A_ret) if single else A
        rows = 1.0 - s * f / (P_s * area) - scale * (area * v) ** 2 / Q_o**2
        return [rows[k] for k in range(rows.numel())]
    if metric == "duty_mean_power":
        eps = smoothing * float(np.max(np.abs(xdot))) + 1e-300
        v = ca.DM(xdot) + ca.DM(Fdot) / k_s
        absv = ca.sqrt(v**2 + eps**2) if smoothing > 0 else ca.fabs(v)
        # |Q| = A max(v, 0) + A_ret max(−v, 0) = ½(A + A_ret)|v| + ½(A − A_ret) v.
        absQ = 0.5 * (A + A_ret) * absv + 0.5 * (A - A_ret) * v if single else A * absv
        power = P_s * ca.dot(ca.DM(cycle.weights()), absQ) / cycle.duration
        return [ln_req - ca.log(power) - level]
    if metric == "duty_tracking_error":
        Fh, Xh, w, n, w1 = _harmonics(cycle)
        Omega = ca.DM(w1 * np.arange(Fh.size)) / sym["omega_o"]
        Sr, Si = _sensitivity(sym["kappa"], sym["I"], sym["V"], Omega)
        Yr = ca.DM(Fh.real) + k_s * ca.DM(Xh.real)
        Yi = ca.DM(Fh.imag) + k_s * ca.DM(Xh.imag)
        re, im = Sr * Yr - Si * Yi, Sr * Yi + Si * Yr  # E = (1 − T)·Y, eq 13 on k_s x_p's series
        # Kept as written, to the bit: the hopping leg's IPOPT paths are sensitive to the rows' rounding
        # (1 − T written directly, with a quarter less Hessian, took 776 iterations in the first stage
        # instead of 603).  The vectors below are the same operations as one sample at a time.
        if fft_pays(n):
            # irfft's sum (the synthesis C, S of _synthesis) as a radix-2 FFT: a fraction of the
            # matrix products' expression graph, so of the NLP's Jacobian and Hessian (issue 17).
            e = ca.vertcat(*synthesis_rows((w / n) * re, (w / n) * im, n, cycle.time.size))
        else:
            C, S = _synthesis(cycle)
            e = ca.mtimes(ca.DM(C), re) + ca.mtimes(ca.DM(S), im)
        # |e_k| ≤ bound e^(−level) as two rows, ± e_k: exact and smooth.
        bound = required * ca.exp(-level)
        e = e / peak_force
        rows = ca.vertcat(bound - e, bound + e)
        return [rows[k] for k in range(rows.numel())]
    raise ValueError(f"no duty row for the metric '{metric}'")
