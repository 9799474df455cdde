"""The nonlinear spring in the time-domain model (issue 16): force steps that cross the
transition, large-force sines, and backdriving through the soft stage.

The model is :mod:`codesign.simulate`'s (first-order spool clipped at the rated
current, the square-root orifice of eq 7, an incompressible piston, the PI of eq 3
with back-calculation anti-windup) with the linear spring ``F_l = k_s (x_p − x_l)``
replaced by the profile's force at its deflection, ``F_l = F(x_p − x_l)``, the
inverse of :meth:`codesign.springs.Profile.deflection`.  The PI gains are the
physical ones, which do not change with force: ``G = κ ω_o A/(k Q_o) = κ/(P_s A)``
(rated-current units per newton; no spring in it) and ``K_i = I ω_o`` at ``k(0)``.
Each experiment's linear reference is the paper's model at the local stiffness
``k(F)`` of its force (:func:`codesign.springs.design_at_force`).  Compute only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from . import springs
from .simulate import LAMINAR, Actuator, linear_T, linear_Z

__all__ = [
    "ProfileActuator",
    "ProfileSimulation",
    "SineRun",
    "StepRun",
    "cli_simulate",
    "profile_backdrive",
    "profile_sines",
    "profile_steps",
    "read_profile_design",
    "report_parts",
    "simulate_profile",
    "summary_lines",
    "time_text",
]


@dataclass(frozen=True)
class ProfileActuator:
    """One design with a nonlinear spring, for simulation (SI; ``kappa`` and ``I`` at ``k(0)``)."""

    profile: springs.Profile
    A: float
    P_s: float
    Q_o: float
    tau_v: float
    kappa: float
    I: float

    @classmethod
    def of(cls, values) -> ProfileActuator:
        prof = springs.Profile(**{k: v for k, v in _profile_fields(values).items()})
        return cls(prof, values["piston_area"], values["supply_pressure"], values["valve_rated_flow"],
                   values["valve_time_constant"], values["kappa"], values["I"])

    @property
    def stall(self) -> float:
        return self.P_s * self.A

    @property
    def G(self) -> float:
        """Proportional gain in rated-current units per newton, the same at every force."""
        return self.kappa / (self.P_s * self.A)

    @property
    def K_i(self) -> float:
        """Integral gain, rad/s, the same at every force."""
        return self.I * self.profile.rate_at_zero * self.Q_o / (self.P_s * self.A**2)

    def local(self, force: float) -> Actuator:
        """The linear actuator at the local stiffness ``k(force)`` with the same physical gains."""
        k = self.profile.stiffness(force)
        return Actuator(k, self.A, self.P_s, self.Q_o, self.tau_v, self.kappa, self.I * self.profile.rate_at_zero / k)

    def force(self, deflection: np.ndarray) -> np.ndarray:
        """``F(δ)``, the inverse of the profile's deflection (odd), N."""
        d = np.asarray(deflection, dtype=float)
        p, x = self.profile, np.abs(d)
        if p.type == "linear":
            f = p.rate * x
        elif p.type == "dual_rate":
            k0, Ft = p.rate_at_zero, p.transition_force
            f = np.where(x <= Ft / k0, k0 * x, Ft + p.stiff_rate * (x - Ft / k0))
        else:  # the table's points read the other way: a monotone PCHIP of force against deflection
            from scipy.interpolate import PchipInterpolator

            f = PchipInterpolator(np.array(p.deflections), np.array(p.forces), extrapolate=True)(x)
        return np.sign(d) * f


def _profile_fields(values) -> dict:
    if "soft_rate" in values:
        return {"type": "dual_rate", "soft_rate": values["soft_rate"], "stiff_rate": values["stiff_rate"],
                "transition_force": values["transition_force"]}
    if "forces" in values:
        return {"type": "table", "forces": tuple(values["forces"]), "deflections": tuple(values["deflections"])}
    return {"type": "linear", "rate": values["spring_rate"]}


def _flow(act, x_v, F_l):
    drop = 1.0 - np.sign(x_v) * F_l / act.stall
    root = np.where(np.abs(drop) >= LAMINAR, np.sign(drop) * np.sqrt(np.abs(drop)), drop / math.sqrt(LAMINAR))
    return act.Q_o * x_v * root


def _run(act: ProfileActuator, t_end, command, motion, n_out, n_lanes, x0=None, geometric=False):
    """Integrate ``n_lanes`` cases as one ODE, each from rest or from the piston at ``x0`` (m, the spring
    deflected, the spool closed); returns times, F_l, x_p and the piston travel from the integrated valve
    flow (``∫Q dt / A``), per lane."""

    def rhs(t, y):
        x_v, x_p, z, vol = y.reshape(4, n_lanes)
        F_l = act.force(x_p - motion(t))
        e = command(t) - F_l
        raw = act.G * (e + act.K_i * z)
        u = np.clip(raw, -1.0, 1.0)
        Q = _flow(act, x_v, F_l)
        dz = e + (u - raw) / (act.G * act.K_i * act.tau_v)  # anti-windup as in codesign.simulate
        return np.concatenate([(u - x_v) / act.tau_v, Q / act.A, dz, Q])

    t_eval = np.linspace(0.0, t_end, n_out)
    if geometric:  # a step: the stiff stage rises in milliseconds, the soft one settles in minutes
        t_eval = np.concatenate([[0.0], np.geomspace(min(0.05 * act.tau_v, 1e-4 * t_end), t_end, n_out - 1)])
    travel = abs(act.profile.deflection(act.stall))
    atol = np.repeat([1e-8, 1e-9 * travel, 1e-8 * act.stall * t_end, 1e-9 * travel * act.A], n_lanes)
    y0 = np.zeros(4 * n_lanes)
    if x0 is not None:
        y0[n_lanes:2 * n_lanes] = x0
    sol = solve_ivp(rhs, (0.0, t_end), y0, method="LSODA", t_eval=t_eval, rtol=1e-7, atol=atol,
                    max_step=t_end / 400)
    if not sol.success:
        raise RuntimeError(f"the integrator failed: {sol.message}")
    x_v, x_p, z, vol = sol.y.reshape(4, n_lanes, -1)
    F_l = act.force(x_p - np.stack([np.broadcast_to(motion(ti), (n_lanes,)) for ti in t_eval], axis=1))
    return t_eval, F_l, x_p, vol / act.A


def _settle_time(act: ProfileActuator, force: float) -> float:
    """A horizon for the loop at ``force`` to settle: 10 of its dominant time constants, the
    closed loop's ``1/(κ ω_o)`` or the valve's, whichever is slower (the PI's slow pole–zero pair,
    its zero at ``K_i``, leaves a tail of small residue, not waited for)."""
    loc = act.local(force)
    return 10.0 * max(1.0 / (max(act.kappa, 1e-3) * loc.omega_o), 1.0 / loc.omega_o, act.tau_v)


@dataclass(frozen=True)
class StepRun:
    """Force steps at fixed load, per level (N): rise (10–90 %), overshoot (share), settling (2 %) and the
    steady state: the force held and the piston's travel from the integrated flow, beside the profile's
    deflection at that force."""

    force: np.ndarray
    rise_time: np.ndarray
    overshoot: np.ndarray
    settling_time: np.ndarray
    steady_force: np.ndarray
    steady_travel: np.ndarray
    deflection: np.ndarray
    t: np.ndarray
    F_l: np.ndarray


def step_forces(act: ProfileActuator) -> np.ndarray:
    """Step levels: half the transition force, three times it (across it), and 80 % of stall."""
    p = act.profile
    if p.type == "dual_rate" and 2.0 * p.transition_force < 0.8 * act.stall:
        return np.array([0.5 * p.transition_force, min(3.0 * p.transition_force, 0.5 * act.stall), 0.8 * act.stall])
    return np.array([0.1, 0.8]) * act.stall


def profile_steps(act: ProfileActuator, forces=None) -> StepRun:
    """Steps to ``forces`` (N) from rest, as lanes of one integration, long enough for the slowest to settle."""
    forces = step_forces(act) if forces is None else np.asarray(forces, dtype=float)
    # And the PI's slow pole–zero pair (its zero at K_i): a soft stage leaves it a residue worth waiting for.
    t_end = max(max(_settle_time(act, f) for f in (0.0, *forces)), 6.0 / act.K_i)
    t, F_l, _, travel = _run(act, t_end, lambda t: forces, lambda t: 0.0 * forces, 4000, len(forces),
                             geometric=True)
    rise, over, settle = [], [], []
    for k, F in enumerate(forces):
        y = F_l[k] / F
        t10 = t[np.argmax(y >= 0.1)]
        rise.append(t[np.argmax(y >= 0.9)] - t10 if np.any(y >= 0.9) else math.inf)
        over.append(max(0.0, float(y.max() - 1.0)))
        outside = np.nonzero(np.abs(y - 1.0) > 0.02)[0]
        settle.append(0.0 if not len(outside) else float(t[outside[-1] + 1]) if outside[-1] + 1 < len(y)
                      else math.inf)
    return StepRun(forces, np.array(rise), np.array(over), np.array(settle), F_l[:, -1].copy(), travel[:, -1].copy(),
                   np.array([act.profile.deflection(f) for f in forces]), t, F_l)


def _fit(t, y, omega):
    M = np.column_stack([np.cos(omega * t), -np.sin(omega * t), np.ones_like(t)])
    (a, b, _), *_ = np.linalg.lstsq(M, y, rcond=None)
    return complex(a, b)


@dataclass(frozen=True)
class SineRun:
    """Large-force sines ``F_d = b + a sin ωt`` at fixed load: per case the frequency (rad/s), the bias ``b``
    and amplitude ``a`` commanded (N), the output's fundamental amplitude, the linear model's ``a |T(jω)|``
    at the local stiffness of the force the sine swings about (``k(b)``; ``k(a)`` for a sine about zero,
    which crosses the transition twice a period), and the harmonics' RMS over the fundamental's."""

    frequency: np.ndarray
    bias: np.ndarray
    commanded: np.ndarray
    amplitude: np.ndarray
    linear: np.ndarray
    harmonics: np.ndarray


def sine_cases(act: ProfileActuator) -> list[tuple[float, float]]:
    """(bias, amplitude) pairs, N: 30 % and 90 % of stall about zero (through the soft stage), and 40 %
    of stall about 55 % (above the transition when it lies below 15 % of stall)."""
    return [(0.0, 0.3 * act.stall), (0.0, 0.9 * act.stall), (0.55 * act.stall, 0.4 * act.stall)]


def profile_sines(act: ProfileActuator, omegas=None, cases=None) -> SineRun:
    """Sines of :func:`sine_cases` at each frequency (rad/s; by default 0.1, 0.5 and 1 × ω_o at stall)."""
    w_hi = act.local(act.stall).omega_o
    omegas = np.array([0.1, 0.5, 1.0]) * w_hi if omegas is None else np.asarray(omegas, dtype=float)
    cases = sine_cases(act) if cases is None else cases
    bias = np.array([c[0] for c in cases])
    amps = np.array([c[1] for c in cases])
    W, B, C, out, lin, harm = [], [], [], [], [], []
    for w in omegas:
        # A biased lane starts at rest at its bias (the spring deflected to it, the spool closed, the
        # integrator empty: the steady state of F_d = b), so only the sine's own transient is waited for.
        x0 = np.array([act.profile.deflection(b) for b in bias])
        t_end = max(max(_settle_time(act, max(b, a)) for b, a in cases), 4 * 2 * math.pi / w) + 2 * 2 * math.pi / w
        t, F_l, _, _ = _run(act, t_end, lambda t: bias + amps * math.sin(w * t), lambda t: 0.0 * amps, 3000,
                            len(amps), x0)
        keep = t >= t_end - 2 * 2 * math.pi / w
        for k, a in enumerate(amps):
            y = F_l[k][keep]
            P = _fit(t[keep], y, w)
            fund = np.real(P * np.exp(1j * w * t[keep]))
            res = y - fund - np.mean(y - fund)
            about = bias[k] if bias[k] > 0 else a
            W.append(w)
            B.append(bias[k])
            C.append(a)
            out.append(abs(P))
            lin.append(a * abs(linear_T(act.local(about), np.array([w]))[0]))
            harm.append(float(np.sqrt(np.mean(res**2)) / max(abs(P) / math.sqrt(2), 1e-300)))
    return SineRun(np.array(W), np.array(B), np.array(C), np.array(out), np.array(lin), np.array(harm))


@dataclass(frozen=True)
class BackdriveRun:
    """Backdriven at zero command through the soft stage: |F_l/x_l| (N/m) against eq 6 at k(0)."""

    frequency: np.ndarray
    stiffness: np.ndarray
    linear: np.ndarray
    motion: float


def profile_backdrive(act: ProfileActuator, omegas=None) -> BackdriveRun:
    """Imposed motion of a quarter of the transition's deflection (the soft stage only), zero command."""
    p = act.profile
    w0 = act.local(0.0).omega_o
    omegas = np.array([0.5, 2.0, 10.0]) * w0 if omegas is None else np.asarray(omegas, dtype=float)
    F_small = 0.25 * (p.transition_force if p.type == "dual_rate" else 0.01 * act.stall)
    X = abs(p.deflection(F_small))
    out = []
    for w in omegas:
        t_end = max(_settle_time(act, 0.0), 4 * 2 * math.pi / w) + 3 * 2 * math.pi / w
        t, F_l, _, _ = _run(act, t_end, lambda t: np.zeros(1), lambda t: np.array([X * math.sin(w * t)]), 4000, 1)
        keep = t >= t_end - 3 * 2 * math.pi / w
        out.append(abs(_fit(t[keep], F_l[0][keep], w) / (-1j * X)))
    return BackdriveRun(omegas, np.array(out), np.abs(linear_Z(act.local(0.0), omegas)), X)


@dataclass(frozen=True)
class ProfileSimulation:
    """The experiments on one nonlinear-spring design."""

    values: dict
    step: StepRun
    sines: SineRun
    backdrive: BackdriveRun

    def to_json(self) -> dict:
        st, sn, bd = self.step, self.sines, self.backdrive
        return {
            "design": dict(self.values),
            "step": {"force": st.force.tolist(), "rise_time": st.rise_time.tolist(),
                     "overshoot": st.overshoot.tolist(), "settling_time": st.settling_time.tolist(),
                     "steady_force": st.steady_force.tolist(), "steady_travel": st.steady_travel.tolist(),
                     "profile_deflection": st.deflection.tolist()},
            "large_force_sines": {"frequency": sn.frequency.tolist(), "bias": sn.bias.tolist(),
                                  "commanded": sn.commanded.tolist(),
                                  "amplitude": sn.amplitude.tolist(), "linear_at_local_stiffness": sn.linear.tolist(),
                                  "harmonics": sn.harmonics.tolist()},
            "backdrive": {"frequency": bd.frequency.tolist(), "stiffness": bd.stiffness.tolist(),
                          "linear_at_zero_force": bd.linear.tolist(), "motion": bd.motion},
        }


def simulate_profile(problem, values) -> ProfileSimulation:
    """Steps across the transition, large-force sines and backdriving on the design ``values`` (SI)."""
    values = dict(values)
    if problem.spring["type"] == "table":
        values.update(forces=problem.spring["forces"], deflections=problem.spring["deflections"])
    act = ProfileActuator.of(values)
    values.pop("forces", None)
    values.pop("deflections", None)
    return ProfileSimulation(values, profile_steps(act), profile_sines(act), profile_backdrive(act))


def time_text(t: float) -> str:
    """A step's time in ms below one second, in s above (a slow small-force loop takes tens of seconds)."""
    from .units import format_quantity

    return format_quantity(t, "time", "s" if t >= 1.0 else None)


def summary_lines(sim: ProfileSimulation) -> list[str]:
    """The terminal's and the report's sentences."""
    st, sn, bd = sim.step, sim.sines, sim.backdrive
    lines = []
    for k, F in enumerate(st.force):
        lines.append(f"step to {F:.4g} N: rise {time_text(st.rise_time[k])}, overshoot {100 * st.overshoot[k]:.1f} %, "
                     f"settled (2 %) in {time_text(st.settling_time[k])}; holds {st.steady_force[k]:.4g} N at "
                     f"{1e3 * st.steady_travel[k]:.4g} mm of piston travel (the profile's deflection "
                     f"{1e3 * st.deflection[k]:.4g} mm)")
    for k in range(len(sn.frequency)):
        about = f" about {sn.bias[k]:.4g} N" if sn.bias[k] else " about 0 N"
        lines.append(f"sine of {sn.commanded[k]:.4g} N{about} at {sn.frequency[k] / (2 * math.pi):.4g} Hz: output "
                     f"{sn.amplitude[k]:.4g} N (linear at k(F) {sn.linear[k]:.4g} N), harmonics "
                     f"{100 * sn.harmonics[k]:.1f} %")
    about0, biased = sn.bias == 0, sn.bias > 0
    if np.any(about0) and np.any(biased):
        lines.append(f"about zero force a sine crosses the soft stage twice a period: its output reaches at most "
                     f"{100 * np.max(sn.amplitude[about0] / sn.linear[about0]):.3g} % of the linear model's at k(F); "
                     f"about a bias above the transition, {100 * np.min(sn.amplitude[biased] / sn.linear[biased]):.3g} "
                     f"% to {100 * np.max(sn.amplitude[biased] / sn.linear[biased]):.3g} %")
    err = float(np.max(np.abs(bd.stiffness / bd.linear - 1.0)))
    lines.append(f"backdriven by {1e3 * bd.motion:.3g} mm (the soft stage only): within {100 * err:.2f} % of eq 6 at "
                 "k(0)")
    return lines


def _figure(sim: ProfileSimulation):
    from .report.figures import plt

    st, sn = sim.step, sim.sines
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    for k, F in enumerate(st.force):
        ax[0].plot(st.t, st.F_l[k] / F, label=f"{F:.4g} N")
    ax[0].axhline(1.0, color="k", lw=0.6)
    ax[0].set(xscale="symlog", xlabel="time (s)", ylabel="F_l / commanded", title="force steps")
    ax[0].legend(fontsize=7)
    for b, a in sorted(set(zip(sn.bias.tolist(), sn.commanded.tolist()))):
        sel = (sn.commanded == a) & (sn.bias == b)
        ax[1].plot(sn.frequency[sel] / (2 * math.pi), sn.amplitude[sel] / a, "o-", label=f"{a:.4g} N about {b:.4g} N")
        ax[1].plot(sn.frequency[sel] / (2 * math.pi), sn.linear[sel] / a, "k:", lw=0.8)
    ax[1].set(xscale="log", xlabel="frequency (Hz)", ylabel="output / commanded",
              title="large-force sines (dotted: linear at k(F))")
    ax[1].legend(fontsize=7)
    fig.tight_layout()
    return fig


def report_parts(sim: ProfileSimulation):
    """``(json, figure, section)`` for :func:`codesign.report.spring_section.write_spring_report`."""

    def section(doc, number):
        blocks = doc.section(f"{number}. Nonlinear check with the profile")
        blocks.append(("p", "The recommendation in the time domain with the profile's spring (its force at its "
                            "deflection), the valve clipped at its rating, the square-root orifice of eq 7 and "
                            "the physical PI gains with anti-windup:"))
        blocks.append(("list", summary_lines(sim)))
        blocks.append(("figure", "simulation", "Force steps across the transition and large-force sines, "
                                               "against the linear model at the local stiffness."))

    return sim.to_json(), _figure(sim), section


def read_profile_design(path, problem, task_path):
    """The values of a profile solve's design.json (checked as :func:`codesign.design_file.read_design`)."""
    import json
    from pathlib import Path

    from .design_file import read_design
    from .errors import SpecError

    values = read_design(path, problem, task_path).to_dict()
    values = {k: v for k, v in values.items() if v is not None}
    spring = json.loads(Path(path).read_text(encoding="utf-8")).get("spring")
    if problem.spring["type"] == "dual_rate":
        errors = []
        for key in springs.SPRING_KEYS:
            v = spring.get(key) if isinstance(spring, dict) else None
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not v > 0:
                errors.append((f"spring.{key}", f"expected a positive number in SI units, got '{v}'"))
            else:
                values[key] = float(v)
        if errors:
            raise SpecError(str(path), errors)
    return values


def cli_simulate(args, problem, out) -> int:
    """``codesign simulate`` on a nonlinear-spring task (the baseline, or ``--design``): prints the
    experiments, writes simulation.json and simulation.png (kept beside other results)."""
    import json

    from .report.figures import render
    from .report.files import write_atomically, write_json
    from .springs_solve import baseline_values

    values = read_profile_design(args.design, problem, args.problem) if args.design else baseline_values(problem)
    sim = simulate_profile(problem, values)
    data, fig, _ = report_parts(sim)

    def fill(tmp):
        write_json(tmp / "simulation.json", data)
        (tmp / "simulation.png").write_bytes(render(fig, svg=False)[1])

    out = write_atomically(out, fill, merge=True)
    if args.json:
        print(json.dumps(data, indent=2, allow_nan=False))
        return 0
    which = "design in " + args.design if args.design else "baseline"
    print(f"{problem.name} — nonlinear check of the {which} ({problem.spring['type']} spring)")
    print("\n".join(summary_lines(sim)))
    print(f"\nwritten: {out / 'simulation.json'}, {out / 'simulation.png'}")
    return 0
