"""Nonlinear time-domain check of a design: what the linear model leaves out.

The model (the paper's section III with its saturation of section IV-A kept):

* spool: first order, ``τ_v ẋ_v = u − x_v``, with the command ``u`` in units
  of the rated current, clipped to ``[−1, 1]``;
* valve flow through a square-root orifice, ``Q = Q_o x_v √(1 − sign(x_v)
  p_L/P_s)`` with ``p_L = F_l/A`` (eq 7), the flow reversing when the load
  pressure exceeds the supply;
* an incompressible piston, ``ẋ_p = Q/A``, and the spring,
  ``F_l = k_s (x_p − x_l)``;
* the PI controller of eq 3, ``u = G (e + K_i ∫e)``, ``G = κ ω_o A/(k_s Q_o)``
  (which makes the small-signal loop exactly eqs 1–3), with back-calculation
  anti-windup: while the command is clipped the integrator is pulled back to
  the limit within ``τ_v``.

Fixed load (``x_l = 0``) or imposed motion (``x_l = X sin ωt``, zero command).
Every experiment integrates its cases — frequencies, amplitudes — as the lanes
of one vectorised ODE with scipy's ``solve_ivp``, and returns data; nothing here
plots.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy.integrate import solve_ivp

from . import plant
from .metrics import Design

__all__ = ["Actuator", "SmallSignal", "LargeForce", "StepResult", "Backdrive", "Simulation",
           "small_signal", "large_force", "step", "backdrive", "simulate", "summary", "DISTORTION", "RESOLUTION",
           "linear_T",
           "linear_Z"]

#: A force amplitude is tracked when the output's fundamental is within this share
#: of the linear model's (eq 5 at that frequency) and its harmonics are at most
#: this share of the fundamental (RMS).
DISTORTION = 0.10


@dataclass(frozen=True)
class Actuator:
    """The physical constants of one design for simulation (SI)."""

    k_s: float
    A: float
    P_s: float
    Q_o: float
    tau_v: float
    kappa: float
    I: float
    #: The completed plant's terms (keys of :data:`codesign.spec.PLANT_KEYS`, SI), empty for the
    #: paper's model; with any, :mod:`codesign.simulate_full` integrates the completed model.
    terms: tuple[tuple[str, float], ...] = ()

    @classmethod
    def of(cls, d: Design) -> "Actuator":
        from .spec import PLANT_KEYS

        terms = tuple((k, float(getattr(d, k))) for k in PLANT_KEYS if getattr(d, k) is not None)
        return cls(d.spring_rate, d.piston_area, d.supply_pressure, d.valve_rated_flow, d.valve_time_constant,
                   d.kappa, d.I, terms)

    @property
    def groups(self) -> dict:
        """The completed plant's groups (:data:`codesign.plant.EXTENDED_GROUPS`) of the cap side."""
        from .scenarios import instance_values

        values = instance_values({"spring_rate": self.k_s, "piston_area": self.A, "kappa": self.kappa,
                                  "I": self.I, **dict(self.terms)}, None)
        return plant.extended_groups(values, self.omega_o, self.k_s, values.get("oil_stiffness"))

    @property
    def omega_o(self) -> float:
        return self.k_s * self.Q_o / (self.P_s * self.A**2)

    @property
    def V(self) -> float:
        return 1.0 / (self.tau_v * self.omega_o)

    @property
    def K_i(self) -> float:
        return self.I * self.omega_o

    @property
    def G(self) -> float:
        """Proportional gain in rated-current units per newton (K/i_rated)."""
        return self.kappa * self.omega_o * self.A / (self.k_s * self.Q_o)

    @property
    def stall(self) -> float:
        return self.P_s * self.A

    def slowest(self) -> float:
        """Time constant of the slowest closed-loop pole of the linear model, s."""
        if self.terms:
            from .loopshape import poles as full_poles

            poles = full_poles(self.kappa, self.I, self.V, self.groups) * self.omega_o
            return 1.0 / max(1e-9, float(np.min(np.abs(poles.real))))
        poles = np.roots(plant.characteristic_polynomial(self.kappa, self.I, self.V)) * self.omega_o
        return 1.0 / max(1e-9, float(np.min(np.abs(poles.real))))


def linear_T(act: Actuator, omega: np.ndarray) -> np.ndarray:
    """eq 13 at ``s = jω`` (complex), from the plant's expressions."""
    if act.terms:  # the completed plant (cap side)
        r = plant.full_response_expressions(act.kappa, act.I, act.V, act.groups, np.asarray(omega) / act.omega_o)
    else:
        r = plant.response_expressions(act.kappa, act.I, act.V, np.asarray(omega) / act.omega_o)
    return r["T_re"] + 1j * r["T_im"]


def linear_Z(act: Actuator, omega: np.ndarray) -> np.ndarray:
    """eq 6 at ``s = jω`` (complex), N/m."""
    if act.terms:
        r = plant.full_response_expressions(act.kappa, act.I, act.V, act.groups, np.asarray(omega) / act.omega_o)
    else:
        r = plant.response_expressions(act.kappa, act.I, act.V, np.asarray(omega) / act.omega_o)
    return act.k_s * (r["Z_re"] + 1j * r["Z_im"])


#: Below this pressure drop (a share of supply) the orifice flow is taken as laminar
#: (linear in the drop, continuous with the square root), as hydraulic simulators do:
#: the square root's slope is unbounded at zero drop, where the piston stalls.
LAMINAR = 1e-3


def _flow(act: Actuator, x_v: np.ndarray, F_l: np.ndarray) -> np.ndarray:
    drop = 1.0 - np.sign(x_v) * F_l / act.stall
    root = np.where(np.abs(drop) >= LAMINAR, np.sign(drop) * np.sqrt(np.abs(drop)), drop / math.sqrt(LAMINAR))
    return act.Q_o * x_v * root


def _run(act: Actuator, t_end: float, command: Callable, motion: Callable, n_out: int, n_lanes: int,
         method: str = "LSODA"):
    """Integrate ``n_lanes`` cases of one duration ``t_end`` (s) as one vectorised ODE.

    ``command(t)``/``motion(t)`` give F_d and x_l (arrays over lanes) at time ``t``.
    Returns the sample times and, per lane, F_l, x_p and the integrated valve flow.
    """
    if act.terms:  # oil, piston mass, valve stage, digital PI: the completed model
        from .simulate_full import run_full

        return run_full(act, t_end, command, motion, n_out, n_lanes)

    def rhs(t, y):
        x_v, x_p, z, vol = y.reshape(4, n_lanes)
        F_l = act.k_s * (x_p - motion(t))
        e = command(t) - F_l
        raw = act.G * (e + act.K_i * z)
        u = np.clip(raw, -1.0, 1.0)
        Q = _flow(act, x_v, F_l)
        # Back-calculation anti-windup: while the command is clipped the integrator is
        # pulled back towards the limit within τ_v; continuous, so no chattering.
        dz = e + (u - raw) / (act.G * act.K_i * act.tau_v)
        return np.concatenate([(u - x_v) / act.tau_v, Q / act.A, dz, Q])

    t_eval = np.linspace(0.0, t_end, n_out)
    # Tolerances on the scale of each state: spool (1), piston (stall travel), integral, volume.
    travel = act.stall / act.k_s
    atol = np.repeat([1e-8, 1e-9 * travel, 1e-8 * act.stall * t_end, 1e-9 * travel * act.A], n_lanes)
    sol = solve_ivp(rhs, (0.0, t_end), np.zeros(4 * n_lanes), method=method, t_eval=t_eval, rtol=1e-7,
                    atol=atol, max_step=t_end / 200)
    if not sol.success:
        raise RuntimeError(f"the integrator failed: {sol.message}")
    x_v, x_p, z, vol = sol.y.reshape(4, n_lanes, -1)
    F_l = act.k_s * (x_p - np.stack([motion(ti) for ti in t_eval], axis=1))
    return t_eval, F_l, x_p, vol


def _fit(t: np.ndarray, y: np.ndarray, omega: float) -> complex:
    """Least-squares phasor of ``y ≈ Re(P e^{jωt}) + c``: returns P."""
    M = np.column_stack([np.cos(omega * t), -np.sin(omega * t), np.ones_like(t)])
    (a, b, _), *_ = np.linalg.lstsq(M, y, rcond=None)
    return complex(a, b)


def _duration(act: Actuator, omega: float, periods_fit: int = 3) -> float:
    """Long enough for the transient to die (8 slowest time constants) and then ``periods_fit`` periods."""
    period = 2 * math.pi / omega
    return max(4 * period, 8.0 * act.slowest() + periods_fit * period)


def _phasors(act, omegas, command_amp, motion_amp):
    """Steady phasor of F_l at each frequency, one integration per frequency."""
    out = []
    for w in omegas:
        t_end = _duration(act, w)
        t, F_l, _, _ = _run(act, t_end, lambda t: np.array([command_amp * math.sin(w * t)]),
                            lambda t: np.array([motion_amp * math.sin(w * t)]), 3000, 1)
        keep = t >= t_end - 3 * 2 * math.pi / w
        out.append(_fit(t[keep], F_l[0][keep], w))
    return np.array(out)


@dataclass(frozen=True)
class SmallSignal:
    """Small-amplitude fixed-load force response by sine fits (compare eq 5).

    ``frequency`` rad/s; ``gain`` |F_l/F_d|; ``phase_deg``; ``linear_gain`` and
    ``linear_phase_deg`` of eq 5; ``amplitude`` N.
    """

    frequency: np.ndarray
    gain: np.ndarray
    phase_deg: np.ndarray
    linear_gain: np.ndarray
    linear_phase_deg: np.ndarray
    amplitude: float


def small_signal(act: Actuator, omegas: np.ndarray, amplitude: float | None = None) -> SmallSignal:
    """Sine fits of the fixed-load force response at ``omegas`` (rad/s), at 1 % of stall by default."""
    omegas = np.asarray(omegas, dtype=float)
    amp = 0.01 * act.stall if amplitude is None else amplitude
    # F_d = amp sin ωt has the phasor −j·amp.
    ratio = _phasors(act, omegas, amp, 0.0) / (-1j * amp)
    lin = linear_T(act, omegas)
    return SmallSignal(omegas, np.abs(ratio), np.degrees(np.angle(ratio)), np.abs(lin), np.degrees(np.angle(lin)),
                       amp)


@dataclass(frozen=True)
class LargeForce:
    """Largest sinusoidal output force amplitude tracked within :data:`DISTORTION`, per frequency.

    ``frequency`` rad/s; ``amplitude`` N (the output's fundamental); ``first_order`` eq 10's profile
    ``P_s A/|1 + jω/ω_o|``; ``slew_limit`` ``ω_o P_s A/ω`` (the no-load speed
    turned into a force rate through the spring); ``commanded`` the largest
    commanded amplitude found tracked, N (within :data:`RESOLUTION` of one that is not).
    """

    frequency: np.ndarray
    amplitude: np.ndarray
    first_order: np.ndarray
    slew_limit: np.ndarray
    distortion: float
    commanded: np.ndarray | None = None


def _tracking(act, omega: float, amps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per commanded amplitude: the output's fundamental amplitude, and its distortion.

    Distortion is the larger of (a) the error of the output's fundamental phasor
    against the linear model's ``a·T(jω)``, relative to its size (gain
    compression and phase lag from saturation), and (b) the RMS of what is not
    the fundamental (harmonics) relative to the fundamental's RMS.
    """
    t_end = _duration(act, omega, periods_fit=2)
    t, F_l, _, _ = _run(act, t_end, lambda t: amps * math.sin(omega * t), lambda t: 0.0 * amps, 3000, len(amps))
    lin = linear_T(act, np.array([omega]))[0]
    keep = t >= t_end - 2 * 2 * math.pi / omega
    tk = t[keep]
    out_amp, distortion = np.empty(len(amps)), np.empty(len(amps))
    for k, a in enumerate(amps):
        y = F_l[k][keep]
        P = _fit(tk, y, omega)
        expected = -1j * a * lin  # the phasor of a·|T| sin(ωt + ∠T)
        fundamental = np.real(P * np.exp(1j * omega * tk))
        residual = y - fundamental - np.mean(y - fundamental)
        out_amp[k] = abs(P)
        distortion[k] = max(abs(P - expected) / abs(expected),
                            np.sqrt(np.mean(residual**2)) / max(abs(P) / math.sqrt(2), 1e-300))
    return out_amp, distortion


#: The amplitude search stops when the commanded amplitudes tracked and not tracked are this close
#: (relative).
RESOLUTION = 0.005


def _tracked(act, omega: float, amp: float) -> tuple[bool, float]:
    out, dist = _tracking(act, omega, np.array([amp]))
    return bool(dist[0] <= DISTORTION), float(out[0])


def large_force(act: Actuator, omegas: np.ndarray, resolution: float = RESOLUTION) -> LargeForce:
    """For each frequency, the largest output force amplitude tracked within :data:`DISTORTION`.

    A bisection in log space on the commanded amplitude, to ``resolution``
    (relative), between one that is tracked and one that is not; the answer is
    the output's fundamental amplitude at the largest tracked command. The
    bracket starts from physics, not a cap: the output can exceed neither the
    stall force ``P_s A`` (the flow reverses beyond it) nor ``√2`` times the
    slew limit (the piston's fastest, with the load aiding the flow), so twice
    that over ``|T(jω)|`` cannot be tracked; a quarter of it is tried as the
    tracked end, halved until it is.  The bracket is checked, never assumed.
    """
    omegas = np.asarray(omegas, dtype=float)
    best, commanded = np.zeros(len(omegas)), np.zeros(len(omegas))
    for k, w in enumerate(omegas):
        gain = abs(linear_T(act, np.array([w]))[0])
        ceiling = min(act.stall, math.sqrt(2.0) * act.omega_o * act.stall / w) / gain
        hi = 2.0 * ceiling
        for _ in range(6):  # the physical argument says one pass; the check keeps it honest
            ok, _ = _tracked(act, w, hi)
            if not ok:
                break
            hi *= 2.0
        else:
            raise RuntimeError(f"no untracked amplitude found at {w:.4g} rad/s")
        lo = hi / 8.0
        for _ in range(30):
            ok, out_lo = _tracked(act, w, lo)
            if ok:
                break
            hi, lo = lo, lo / 2.0
        else:  # nothing tracked down to a millionth of the ceiling: report zero
            continue
        while hi / lo > 1.0 + resolution:
            mid = math.sqrt(lo * hi)
            ok, out_mid = _tracked(act, w, mid)
            if ok:
                lo, out_lo = mid, out_mid
            else:
                hi = mid
        best[k], commanded[k] = out_lo, lo
    first = act.stall / np.abs(1 + 1j * omegas / act.omega_o)
    return LargeForce(omegas, best, first, act.omega_o * act.stall / omegas, DISTORTION, commanded)


@dataclass(frozen=True)
class StepResult:
    """Force step responses at fixed load.

    Per level (share of stall force): ``rise_time`` (10–90 %, s), ``overshoot``
    (share of the step), ``settling_time`` (to within 2 %, s); and the traces.
    """

    level: np.ndarray
    force: np.ndarray
    rise_time: np.ndarray
    overshoot: np.ndarray
    settling_time: np.ndarray
    t: np.ndarray
    F_l: np.ndarray


def step(act: Actuator, levels=(0.1, 0.8)) -> StepResult:
    """Steps of ``levels × P_s A`` from rest, as lanes of one integration."""
    levels = np.asarray(levels, dtype=float)
    forces = levels * act.stall
    t_end = max(12.0 * act.slowest(), 40.0 / act.omega_o)
    t, F_l, _, _ = _run(act, t_end, lambda t: forces, lambda t: 0.0 * forces, 6000, len(levels))
    rise, over, settle = [], [], []
    for k, F in enumerate(forces):
        y = F_l[k] / F
        t10 = t[np.argmax(y >= 0.1)]
        t90 = t[np.argmax(y >= 0.9)] if np.any(y >= 0.9) else math.inf
        rise.append(t90 - t10)
        over.append(max(0.0, float(y.max() - 1.0)))
        outside = np.nonzero(np.abs(y - 1.0) > 0.02)[0]
        if not len(outside):
            settle.append(0.0)
        elif outside[-1] + 1 < len(y):
            settle.append(float(t[outside[-1] + 1]))
        else:
            settle.append(math.inf)
    return StepResult(levels, forces, np.array(rise), np.array(over), np.array(settle), t, F_l)


@dataclass(frozen=True)
class Backdrive:
    """Force under imposed sinusoidal motion at zero command (compare eq 6).

    ``frequency`` rad/s; ``stiffness`` |F_l/x_l| N/m from sine fits;
    ``linear`` eq 6's |F_l/x_l|; ``motion`` the amplitude X, m.
    """

    frequency: np.ndarray
    stiffness: np.ndarray
    linear: np.ndarray
    motion: float


def backdrive(act: Actuator, omegas: np.ndarray, motion: float | None = None) -> Backdrive:
    """Impedance by imposed motion: a small sinusoid (1 % of the stall travel by default) at zero command."""
    omegas = np.asarray(omegas, dtype=float)
    X = 0.01 * act.stall / act.k_s if motion is None else motion
    # x_l = X sin ωt has the phasor −j·X.
    stiffness = np.abs(_phasors(act, omegas, 0.0, X) / (-1j * X))
    return Backdrive(omegas, stiffness, np.abs(linear_Z(act, omegas)), X)


@dataclass(frozen=True)
class Simulation:
    """The default experiments on one design."""

    design: Design
    small_signal: SmallSignal
    large_force: LargeForce
    step: StepResult
    backdrive: Backdrive

    def to_json(self) -> dict:
        ss, lf, st, bd = self.small_signal, self.large_force, self.step, self.backdrive
        return {
            "design": self.design.to_dict(),
            "small_signal": {"frequency": ss.frequency.tolist(), "gain": ss.gain.tolist(),
                             "phase_deg": ss.phase_deg.tolist(), "linear_gain": ss.linear_gain.tolist(),
                             "linear_phase_deg": ss.linear_phase_deg.tolist(), "amplitude": ss.amplitude},
            "large_force": {"frequency": lf.frequency.tolist(), "amplitude": lf.amplitude.tolist(),
                            "first_order": lf.first_order.tolist(), "slew_limit": lf.slew_limit.tolist(),
                            "distortion": lf.distortion,
                            "commanded": None if lf.commanded is None else lf.commanded.tolist()},
            "step": {"level": st.level.tolist(), "force": st.force.tolist(), "rise_time": st.rise_time.tolist(),
                     "overshoot": st.overshoot.tolist(), "settling_time": st.settling_time.tolist()},
            "backdrive": {"frequency": bd.frequency.tolist(), "stiffness": bd.stiffness.tolist(),
                          "linear": bd.linear.tolist(), "motion": bd.motion},
        }


def simulate(design: Design, progress=None) -> Simulation:
    """The default experiments (small signal, large force, steps, backdrivability) on ``design``."""
    act = Actuator.of(design)
    w_o = act.omega_o
    report = progress or (lambda done, total: None)
    ratios_ss = np.array([0.05, 0.1, 0.2, 0.5, 1.0, 1.5, 2.0, 3.0])
    ratios_lf = np.array([0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 4.0, 8.0])
    ratios_bd = np.array([0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0])
    total = 3 + len(ratios_lf)
    ss = small_signal(act, ratios_ss * w_o)
    report(1, total)
    lf_parts = []
    for k, r in enumerate(ratios_lf):
        lf_parts.append(large_force(act, np.array([r * w_o])))
        report(2 + k, total)
    lf = LargeForce(ratios_lf * w_o, np.concatenate([p.amplitude for p in lf_parts]),
                    np.concatenate([p.first_order for p in lf_parts]),
                    np.concatenate([p.slew_limit for p in lf_parts]), DISTORTION,
                    np.concatenate([p.commanded for p in lf_parts]))
    st = step(act)
    report(total - 1, total)
    bd = backdrive(act, ratios_bd * w_o)
    report(total, total)
    return Simulation(design, ss, lf, st, bd)


def summary(sim: Simulation) -> dict:
    """The figures a reviewer reads off the experiments (computed here, shown by the report).

    ``gain_error`` and ``phase_error_deg``: the largest small-signal deviation
    from eq 5 below the closed-loop bandwidth; ``low_frequency_share_of_stall``:
    the largest tracked amplitude at the lowest frequency over ``P_s A``;
    ``slope_above_omega_o``: the log–log slope of the largest amplitude above
    ``2 ω_o`` (the slew limit's is −1); ``backdrive_error``: the largest
    deviation of the backdriven stiffness from eq 6; the steps' figures.
    """
    ss, lf, bd, st = sim.small_signal, sim.large_force, sim.backdrive, sim.step
    below = ss.linear_gain >= 1.0 / math.sqrt(2.0)
    act = Actuator.of(sim.design)
    high = lf.frequency >= 2.0 * act.omega_o
    slope = (float(np.polyfit(np.log(lf.frequency[high]), np.log(lf.amplitude[high]), 1)[0])
             if np.count_nonzero(high) >= 2 and np.all(lf.amplitude[high] > 0) else None)
    return {
        "gain_error": float(np.max(np.abs(ss.gain[below] / ss.linear_gain[below] - 1.0))),
        "phase_error_deg": float(np.max(np.abs(ss.phase_deg[below] - ss.linear_phase_deg[below]))),
        "low_frequency_share_of_stall": float(lf.amplitude[0] / act.stall),
        "slope_above_omega_o": slope,
        "backdrive_error": float(np.max(np.abs(bd.stiffness / bd.linear - 1.0))),
        "step": [{"level": float(l), "rise_time": float(r), "overshoot": float(o), "settling_time": float(s)}
                 for l, r, o, s in zip(st.level, st.rise_time, st.overshoot, st.settling_time)],
    }
