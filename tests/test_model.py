"""The model against the paper: Table I, eqs 1–6 and 11–14, Routh–Hurwitz, python-control."""

import math

import numpy as np
import pytest

import independent as ind
from codesign import analyze, load_problem
from codesign.metrics import Design, evaluate
from codesign.plant import response_function, static_function

PROTOTYPE = "problems/mit_leglab_prototype.yaml"

# Table I, side A1, and the paper's text (section V-C).
A = 1.29e-4  # m²
P_S = 20e6  # Pa
K_S = 315e3  # N/m
V_NL = 1.25  # m/s, "Max Speed"
Q_O = V_NL * A  # m³/s


def test_table_one_gives_omega_o_of_152_rad_s():
    """Section IV-C: 'in the real actuator ω_o = 152 rad/sec (25 Hz)'."""
    out = static_function()(K_S, A, P_S, Q_O, 1e-3, 2.0, 0.3, 0.0, 1e-6)
    assert math.isclose(float(out[0]), 152.0, rel_tol=5e-3)
    assert math.isclose(float(out[0]), ind.omega_o(K_S, A, P_S, Q_O), rel_tol=1e-12)


def test_shipped_prototype_reproduces_the_groups():
    problem = load_problem(PROTOTYPE)
    result = analyze(problem)
    m = result.metrics
    # The file's 9.7 L/min and 107 Hz are Table I rounded; the groups come back as
    # the paper's κ = 2, I = 0.3, V = 4.4 and ω_o ≈ 152 rad/s, to the rounding.
    assert math.isclose(m["omega_o"], 152.0, rel_tol=0.01)
    assert m["kappa"] == 2.0 and m["I"] == 0.3
    assert math.isclose(m["V"], 4.4, rel_tol=0.01)
    assert m["stable"] is True
    assert math.isclose(m["max_force"], P_S * A, rel_tol=1e-12)
    # eq 7's maximum F·v: at F = 2/3 P_s A the speed is v_nl/√3.
    F = 2 / 3 * m["max_force"]
    v = m["no_load_speed"] * math.sqrt(1 - F / m["max_force"])
    assert math.isclose(m["max_power"], F * v, rel_tol=1e-12)


@pytest.mark.parametrize("W", [1e-3, 0.1, 0.5, 1.0, 1.9, 3.0, 10.0, 300.0])
@pytest.mark.parametrize("kappa,I,V", [(2.0, 0.3, 4.4), (0.7, 2.0, 15.0), (40.0, 0.05, 3.0), (2.0, 6.0, 4.4)])
def test_casadi_response_matches_eqs_13_and_14(W, kappa, I, V):
    out = [float(x) for x in response_function()(kappa, I, V, W)]
    S = 1j * W
    T, Z, L = ind.T(S, kappa, I, V), ind.Z_over_ks(S, kappa, I, V), ind.L(S, kappa, I, V)
    for (re, im), ref in zip([(out[0], out[1]), (out[2], out[3]), (out[4], out[5])], [T, Z, L]):
        assert abs(complex(re, im) - ref) <= 1e-12 * max(1.0, abs(ref))


@pytest.mark.parametrize("omega", [1.0, 30.0, 152.0, 500.0, 3000.0])
def test_dimensionless_forms_match_the_physical_loop(omega):
    """Eqs 1–3 solved at s = jω, and eqs 5–6, against eqs 13–14 at S = s/ω_o."""
    K_v = Q_O / 0.1  # rated flow per 100 mA
    tau_v = 1 / (2 * math.pi * 107)
    w_o = ind.omega_o(K_S, A, P_S, Q_O)
    kappa, I = 2.0, 0.3
    K = kappa * w_o * A / (K_S * K_v)  # eq 12 solved for K
    K_i = I * w_o
    V = 1 / (tau_v * w_o)
    s = 1j * omega

    def loop(F_d, x_l):
        # Unknowns F_l, i, Q; eqs 1, 2, 3 as a linear system.
        M = np.array([[0, -K_v / (tau_v * s + 1), 1],
                      [s, 0, -K_S / A],
                      [K * (1 + K_i / s), 1, 0]], dtype=complex)
        b = np.array([0, -K_S * x_l * s, K * (1 + K_i / s) * F_d], dtype=complex)
        return np.linalg.solve(M, b)[0]

    den = A * s**2 * (tau_v * s + 1) + K_S * K * K_v * s + K_S * K * K_i * K_v
    eq5 = K_S * K * K_i * K_v * (s / K_i + 1) / den
    eq6 = -K_S * A * s**2 * (tau_v * s + 1) / den
    S = s / w_o
    assert abs(loop(1.0, 0.0) - eq5) < 1e-9 * abs(eq5)
    assert abs(loop(0.0, 1.0) - eq6) < 1e-9 * abs(eq6)
    out = [float(x) for x in response_function()(kappa, I, V, omega / w_o)]
    assert abs(complex(out[0], out[1]) - eq5) < 1e-9 * abs(eq5)
    assert abs(K_S * complex(out[2], out[3]) - eq6) < 1e-9 * abs(eq6)


def _design(kappa, I, V, k_s=K_S):
    w_o = ind.omega_o(k_s, A, P_S, Q_O)
    return Design(k_s, A, P_S, Q_O, 1 / (V * w_o), kappa, I, 1.6e-6)


@pytest.mark.parametrize("kappa", [0.3, 2.0, 25.0])
@pytest.mark.parametrize("I", [0.05, 0.3, 2.0])
def test_stability_flips_where_routh_hurwitz_says(kappa, I):
    problem = load_problem(PROTOTYPE)
    for V in (I * (1 - 1e-4), I * (1 + 1e-4), I * 0.5, I * 3):
        m = evaluate(problem, _design(kappa, I, V)).metrics
        assert m["stable"] == ind.routh_stable(kappa, I, V) == (V > I)
        assert (m["phase_margin_deg"] > 0) == (V > I)


def _designs(n=40, seed=7):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        kappa = 10 ** rng.uniform(-1, 2)
        I = 10 ** rng.uniform(-2, 1)
        V = 10 ** rng.uniform(-1, 2)
        out.append((kappa, I, V))
    return out


@pytest.mark.parametrize("kappa,I,V", _designs())
def test_metrics_agree_with_independent_implementation(kappa, I, V):
    problem = load_problem(PROTOTYPE)
    m = evaluate(problem, _design(kappa, I, V)).metrics
    w_o = m["omega_o"]
    assert math.isclose(m["closed_loop_bandwidth"] / w_o, ind.bandwidth(kappa, I, V), rel_tol=1e-3)
    assert abs(m["resonance_peak_db"] - ind.peak_db(kappa, I, V)) < 0.05
    assert abs(m["phase_margin_deg"] - ind.phase_margin_deg(kappa, I, V)) < 0.2
    band = 2 * math.pi * 3 / w_o
    ref = K_S * ind.impedance_peak_over_ks(kappa, I, V, band)
    assert math.isclose(m["impedance_peak"], ref, rel_tol=1e-3)


@pytest.mark.parametrize("kappa,I,V", _designs(25, seed=11) + [(2.0, 0.3, 4.4), (2.0, 5.0, 4.4)])
def test_phase_margin_and_bandwidth_against_python_control(kappa, I, V):
    ct = pytest.importorskip("control")
    problem = load_problem(PROTOTYPE)
    m = evaluate(problem, _design(kappa, I, V)).metrics
    loop = ct.tf([kappa * V, kappa * V * I], [1, V, 0, 0])
    _, pm, _, _ = ct.margin(loop)
    assert abs(m["phase_margin_deg"] - pm) < 0.2
    bw = ct.bandwidth(ct.feedback(loop, 1))
    assert math.isclose(m["closed_loop_bandwidth"] / m["omega_o"], bw, rel_tol=0.01)
    poles = ct.feedback(loop, 1).poles()
    assert m["stable"] == bool(np.all(poles.real < 0))
