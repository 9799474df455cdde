"""The nonlinear actuator driven through a duty cycle (``codesign simulate --duty-cycle``).

The model is :mod:`codesign.simulate`'s (square-root orifice, clipped command,
PI with anti-windup); the command is the cycle's force and the load follows
the cycle's position.  A periodic cycle is played as its trigonometric
interpolant (the same series the linear metrics use) for enough periods that
the start-up transient has died away, and the last period is measured: the
tracking error, the peak flow and the energy the supply delivers, beside the
linear prediction of :func:`codesign.duty.analyze_cycle`.  Compute only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .duty import DutyCycle, analyze_cycle, direction_areas
from .metrics import Design

__all__ = ["CycleRun", "simulate_cycle"]

_MAX_PERIODS = 40
_OVERSAMPLE = 4  # output points per cycle sample, for the flow by differences


@dataclass(frozen=True)
class CycleRun:
    """The last simulated period of a cycle (SI), and the linear prediction.

    Attributes
    ----------
    time, force_command, force, flow : numpy.ndarray
        s from the period's start, N, N, m³/s.
    load_position, piston_position : numpy.ndarray
        m, in the cycle file's frame: ``x_l`` as the file gives it, and the
        piston at ``x_l + F/k_s`` (the spring's deflection added).
    tracking_error, peak_flow, energy_per_cycle, mean_power : float
        Nonlinear: ``max|F_d − F_l| / max|F_d|``, m³/s, J, W.
    linear : dict
        :func:`codesign.duty.duty_metrics` of the same design.
    periods : int
        Periods simulated (the last one is measured).
    """

    time: np.ndarray
    force_command: np.ndarray
    force: np.ndarray
    flow: np.ndarray
    load_position: np.ndarray
    piston_position: np.ndarray
    tracking_error: float
    peak_flow: float
    energy_per_cycle: float
    mean_power: float
    linear: dict
    periods: int

    def to_json(self) -> dict:
        return {"periods": self.periods,
                "nonlinear": {"duty_tracking_error": self.tracking_error, "duty_peak_flow": self.peak_flow,
                              "duty_energy_per_cycle": self.energy_per_cycle, "duty_mean_power": self.mean_power},
                "linear": {k: self.linear[k] for k in ("duty_tracking_error", "duty_peak_flow",
                                                       "duty_energy_per_cycle", "duty_mean_power")}}


def _series(cycle: DutyCycle, y: np.ndarray):
    """A callable ``t ↦ y(t)``: the periodic trigonometric interpolant (or linear, not periodic)."""
    if not cycle.periodic:
        return lambda t: np.interp(t, cycle.time, y)
    n = y.size
    c = np.fft.rfft(y) / n
    w = np.full(c.size, 2.0)
    w[0] = 1.0
    if n % 2 == 0:
        w[-1] = 1.0
    k = 2.0 * math.pi * np.arange(c.size) / cycle.duration
    return lambda t: float(np.sum(w * np.real(c * np.exp(1j * k * t))))


def simulate_cycle(design: Design, cycle: DutyCycle, periods: int | None = None) -> CycleRun:
    """Drive the nonlinear actuator of ``design`` through ``cycle``.

    Parameters
    ----------
    design : Design
    cycle : DutyCycle
    periods : int, optional
        How many periods to run; by default enough for five time constants of
        the slowest closed-loop pole, plus the measured one.

    Returns
    -------
    CycleRun
    """
    from .simulate import Actuator, _run

    act = Actuator.of(design)
    T = cycle.duration
    if periods is None:
        periods = min(_MAX_PERIODS, max(3, 1 + math.ceil(5.0 * act.slowest() / T))) if cycle.periodic else 1
    F_of, x_of = _series(cycle, cycle.force), _series(cycle, cycle.position)
    # The dynamics see only x_p − x_l: shifting x_l so that x_p = 0 starts the
    # spring at the cycle's first force is exact, and skips most of the transient.
    shift = x_of(0.0) + F_of(0.0) / act.k_s
    wrap = (lambda t: t % T) if cycle.periodic else (lambda t: t)
    command = lambda t: np.array([F_of(wrap(t))])
    motion = lambda t: np.array([x_of(wrap(t)) - shift])
    n = cycle.time.size * _OVERSAMPLE
    t_end = periods * T
    t, F_l, x_p, _ = _run(act, t_end, command, motion, periods * n + 1, 1)
    last = slice((periods - 1) * n, periods * n + 1)
    tt, F, xp = t[last] - (periods - 1) * T, F_l[0, last], x_p[0, last]
    A, A_ret = direction_areas({"piston_area": act.A, **dict(act.terms)})
    speed = np.gradient(xp, tt, edge_order=2)
    Q = np.where(speed >= 0.0, A, A_ret) * speed  # a single rod drives its annulus retracting
    Fd = np.array([F_of(wrap(ti)) for ti in tt])
    x_l = np.array([x_of(wrap(ti)) for ti in tt])
    energy = act.P_s * float(np.trapezoid(np.abs(Q), tt))
    linear = analyze_cycle(cycle, {"k_s": act.k_s, "A": A, "A_ret": A_ret, "P_s": act.P_s, "Q_o": act.Q_o,
                                   "kappa": act.kappa, "I": act.I, "V": act.V, "omega_o": act.omega_o}).metrics
    frozen = [np.array(a, dtype=float) for a in (tt, Fd, F, Q, x_l, xp + shift)]
    for a in frozen:
        a.setflags(write=False)
    return CycleRun(*frozen, float(np.max(np.abs(Fd - F)) / np.max(np.abs(Fd))), float(np.max(np.abs(Q))),
                    energy, float(energy / (tt[-1] - tt[0])), dict(linear), periods)
