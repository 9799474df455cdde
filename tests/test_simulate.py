"""Nonlinear time-domain check: small signal against eq 5, saturation against the stall force
and the slew limit, backdriving against eq 6, flow bookkeeping, the command line."""

import json
import math
import subprocess
import sys
from functools import lru_cache

import numpy as np
import pytest

import independent as ind
from codesign import analyze, load_problem
from codesign.metrics import Design
from codesign.simulate import Actuator, _run, backdrive, large_force, simulate, small_signal, step

PROTOTYPE = "problems/mit_leglab_prototype.yaml"


def designs():
    base = analyze(load_problem(PROTOTYPE)).design
    out = [base]
    rng = np.random.default_rng(4)
    for _ in range(2):
        kappa, I = 10 ** rng.uniform(-0.3, 0.7), 10 ** rng.uniform(-1.3, -0.3)
        out.append(Design(base.spring_rate * 10 ** rng.uniform(-0.3, 0.3), base.piston_area, base.supply_pressure,
                          base.valve_rated_flow, base.valve_time_constant, kappa, I))
    return out


@pytest.mark.parametrize("design", designs(), ids=["prototype", "random-1", "random-2"])
def test_small_signal_matches_eq5_below_the_bandwidth(design):
    act = Actuator.of(design)
    w_o = ind.omega_o(design.spring_rate, design.piston_area, design.supply_pressure, design.valve_rated_flow)
    V = 1 / (design.valve_time_constant * w_o)
    bw = ind.bandwidth(design.kappa, design.I, V) * w_o
    omegas = np.geomspace(0.02 * w_o, 0.95 * bw, 6)
    ss = small_signal(act, omegas)
    ref = ind.T(1j * omegas / w_o, design.kappa, design.I, V)
    assert np.all(np.abs(ss.gain / np.abs(ref) - 1) < 0.03)
    dphase = (ss.phase_deg - np.degrees(np.angle(ref)) + 180) % 360 - 180
    assert np.all(np.abs(dphase) < 5.0)


@lru_cache(maxsize=1)
def prototype_large_force():
    design = analyze(load_problem(PROTOTYPE)).design
    act = Actuator.of(design)
    # 2 % is fine enough for bounds from physics (the 0.5 % default is tested against an independent run)
    return act, large_force(act, np.array([0.05, 2.0, 4.0, 8.0]) * act.omega_o, resolution=0.02)


def _clipped_fundamental_bound(distortion=0.10):
    """A sine of amplitude a clipped at ±c·a has the fundamental a·(2/π)(asin c + c√(1−c²)). At the
    tracking limit (fundamental (1 − distortion)·a) its fundamental over its peak c·a is the largest
    output a valve that cannot push past stall gives, as a share of the stall force."""
    from scipy.optimize import brentq

    share = lambda c: 2 / math.pi * (math.asin(c) + c * math.sqrt(1 - c * c))
    c = brentq(lambda c: share(c) - (1 - distortion), 0.1, 1.0)
    return (1 - distortion) / c


@pytest.mark.xdist_group("test_simulate:prototype_large_force")  # one worker computes the shared result once
def test_large_force_tends_to_stall_at_low_frequency():
    act, lf = prototype_large_force()
    stall = 20e6 * 1.29e-4  # P_s A of Table I
    # The fundamental of a sine flattened at the stall force exceeds the stall force (a square
    # wave's is 4/π of its peak); at 10 % distortion, by the clipped sine's closed form (≈ 1.12).
    assert 0.95 * stall <= lf.amplitude[0] <= stall * _clipped_fundamental_bound() * 1.01


def _independent_tracking(design, omega, amp):
    """The same equations as codesign.simulate, written again: spool lag, command clipped at the rated
    current, square-root orifice (laminar below 0.1 % of supply), incompressible piston, spring, PI of
    eq 3 with back-calculation anti-windup; Radau at tight tolerances. Returns (tracked, output amplitude,
    largest |F_l|) by the criterion of the docstring: the fundamental within 10 % of amp·T(jω) and the
    harmonics at most 10 % RMS of it."""
    from scipy.integrate import solve_ivp

    k, A, P, Q = design.spring_rate, design.piston_area, design.supply_pressure, design.valve_rated_flow
    tau = design.valve_time_constant
    w_o = ind.omega_o(k, A, P, Q)
    V = 1 / (tau * w_o)
    G = design.kappa * w_o * A / (k * Q)  # eq 3's K over the rated current
    Ki = design.I * w_o
    stall = P * A

    def rhs(t, y):
        xv, xp, z = y
        F = k * xp
        e = amp * math.sin(omega * t) - F
        raw = G * (e + Ki * z)
        u = min(1.0, max(-1.0, raw))
        drop = 1 - math.copysign(1.0, xv) * F / stall
        root = math.copysign(math.sqrt(abs(drop)), drop) if abs(drop) >= 1e-3 else drop / math.sqrt(1e-3)
        return [(u - xv) / tau, Q * xv * root / A, e + (u - raw) / (G * Ki * tau)]

    poles = np.roots([1 / V, 1, design.kappa, design.kappa * design.I]) * w_o  # eq 12's denominator × V
    slow = 1 / np.min(np.abs(poles.real))
    period = 2 * math.pi / omega
    t_end = max(4 * period, 8 * slow + 2 * period)
    t = np.linspace(t_end - 2 * period, t_end, 2000)
    sol = solve_ivp(rhs, (0, t_end), [0.0, 0.0, 0.0], method="Radau", rtol=1e-9, atol=[1e-10, 1e-13, 1e-12],
                    t_eval=t, max_step=period / 50)
    assert sol.success
    F = k * sol.y[1]
    M = np.column_stack([np.cos(omega * t), -np.sin(omega * t), np.ones_like(t)])
    (a, b, c0), *_ = np.linalg.lstsq(M, F, rcond=None)
    P_out = complex(a, b)
    expected = -1j * amp * ind.T(1j * omega / w_o, design.kappa, design.I, V)
    residual = F - (a * np.cos(omega * t) - b * np.sin(omega * t)) - c0
    dist = max(abs(P_out - expected) / abs(expected), np.sqrt(np.mean(residual**2)) / (abs(P_out) / math.sqrt(2)))
    return dist <= 0.10, abs(P_out), float(np.max(np.abs(F)))


def test_large_force_search_finds_the_edge_an_independent_simulation_sees():
    """The largest tracked command is tracked by an independent integration, and 1 % more is not;
    the old search (capped at stall/|T|, ×1.43 steps) stopped short of the edge."""
    design = analyze(load_problem(PROTOTYPE)).design
    act = Actuator.of(design)
    omegas = np.array([0.5, 2.0]) * act.omega_o
    lf = large_force(act, omegas)
    for w, amp, out in zip(omegas, lf.commanded, lf.amplitude):
        tracked, out_ind, peak = _independent_tracking(design, w, amp)
        assert tracked
        assert math.isclose(out, out_ind, rel_tol=2e-3)
        assert peak <= 1.01 * design.supply_pressure * design.piston_area  # never past stall
        assert not _independent_tracking(design, w, 1.01 * amp)[0]


@pytest.mark.xdist_group("test_simulate:prototype_large_force")  # one worker computes the shared result once
def test_large_force_falls_at_least_as_fast_as_the_slew_limit():
    act, lf = prototype_large_force()
    stall = 20e6 * 1.29e-4
    w_o = ind.omega_o(315e3, 1.29e-4, 20e6, 9.7e-3 / 60)
    slew = w_o * stall / lf.frequency
    high = lf.frequency >= 2 * w_o
    assert np.all(lf.amplitude[high] <= slew[high] * 1.02)
    # amplitude × ω does not grow above 2 ω_o: a log–log slope of −1 or steeper
    prod = lf.amplitude[high] * lf.frequency[high]
    assert np.all(np.diff(prod) <= 1e-6 * prod[:-1])


def test_backdriving_matches_eq6():
    design = analyze(load_problem(PROTOTYPE)).design
    act = Actuator.of(design)
    w_o = act.omega_o
    omegas = np.array([0.02, 0.1, 0.5, 1.0]) * w_o
    bd = backdrive(act, omegas)
    V = 1 / (design.valve_time_constant * w_o)
    ref = design.spring_rate * np.abs(ind.Z_over_ks(1j * omegas / w_o, design.kappa, design.I, V))
    assert np.all(np.abs(bd.stiffness / ref - 1) < 0.03)


def test_integrated_valve_flow_equals_piston_displacement_times_area():
    design = analyze(load_problem(PROTOTYPE)).design
    act = Actuator.of(design)
    forces = np.array([0.1, 0.8, 0.99]) * act.stall  # the last deep in saturation
    t, F_l, x_p, vol = _run(act, 0.2, lambda t: forces, lambda t: 0.0 * forces, 2000, 3)
    assert np.max(np.abs(vol - design.piston_area * x_p)) <= 1e-6 * np.max(np.abs(design.piston_area * x_p))
    # and at the end each spring carries its commanded force: F = k_s x_p
    assert np.allclose(F_l[:, -1], forces, rtol=2e-3)


def test_saturation_slows_a_large_step():
    """A linear system's step response scales with its size; the valve's limit does not."""
    design = analyze(load_problem(PROTOTYPE)).design
    st = step(Actuator.of(design), levels=(0.01, 0.8))
    assert st.rise_time[1] > 1.5 * st.rise_time[0]
    # with anti-windup the large step does not overshoot more than the small one
    assert st.overshoot[1] <= st.overshoot[0]


def test_simulate_command_json(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "codesign", "simulate", PROTOTYPE, "--json", "-o", str(tmp_path)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert set(out["small_signal"]) >= {"frequency", "gain", "phase_deg"}
    assert set(out["large_force"]) >= {"frequency", "amplitude"}
    assert set(out["step"]) >= {"rise_time", "overshoot", "settling_time"}
    w_o = ind.omega_o(315e3, 1.29e-4, 20e6, 9.7e-3 / 60)
    # frequencies in rad/s: the experiments are placed at multiples of ω_o
    assert math.isclose(out["small_signal"]["frequency"][4], w_o, rel_tol=1e-9)
    assert (tmp_path / "simulation.json").exists() and (tmp_path / "simulation.png").exists()


def test_simulate_refuses_a_bad_design_file(tmp_path):
    bad = tmp_path / "design.json"
    bad.write_text(json.dumps({"design": {"spring_rate": -1}}))
    proc = subprocess.run([sys.executable, "-m", "codesign", "simulate", PROTOTYPE, "--design", str(bad)],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.splitlines()[0] == f"{bad}: design.spring_rate: expected a positive number in SI units, got '-1'"
