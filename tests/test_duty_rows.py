"""The duty rows' cheaper graphs (issue 17, round 8) against the forms they replace and a complex oracle.

:func:`codesign.duty.error_harmonics` writes the tracking error's series ``(1 − T)·(F + k_s X)`` from four
scalars made once; the references are numpy's complex arithmetic on eq 13's ``T`` itself (an oracle that
shares no code with it) and the previous rows, ``1 − T`` through :func:`codesign.duty._sensitivity`, as
:func:`codesign.duty.nlp_rows` wrote them before.  The flow-margin rows are now made as vectors; the
reference is the previous loop, one row per sample, which must give the same values to the bit.
"""

from __future__ import annotations

import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from codesign import duty
from codesign.spec import load_problem

HOP = Path(__file__).resolve().parents[1] / "problems" / "hopping_leg.yaml"
NAMES = ("k_s", "A", "P_s", "Q_o", "kappa", "I")
#: (k_s, A, kappa, I): the hopping leg's baseline, and designs at the corners of its box.
DESIGNS = ((315e3, 1.29e-4, 2.0, 0.3), (20e3, 1e-4, 2.0, 0.3), (2e6, 4.6e-4, 0.5, 3.0), (5e3, 5e-5, 50.0, 0.02),
           (6e5, 3e-4, 100.0, 10.0))


def _symbols():
    xs = {k: ca.SX.sym(k) for k in NAMES}
    omega_o = ca.sqrt(xs["k_s"] * xs["Q_o"] / (xs["P_s"] * xs["A"] ** 2))
    # V as the ideal model's (eq 12 up to a factor) plus I, so that V − I does not vanish by construction
    return xs, dict(xs, omega_o=omega_o, V=0.25 * omega_o / (omega_o + 1.0) + xs["I"])


def _values(k_s, A, kappa, I):
    return k_s, A, 20e6, 1.6e-4, kappa, I


def _old_error_harmonics(c, F, X, sym):
    """The previous rows' series: ``1 − T`` through :func:`codesign.duty._sensitivity`, then times ``Y``."""
    Sr, Si = duty._sensitivity(sym["kappa"], sym["I"], sym["V"], ca.DM(c) / sym["omega_o"])
    Yr = ca.DM(F.real) + sym["k_s"] * ca.DM(X.real)
    Yi = ca.DM(F.imag) + sym["k_s"] * ca.DM(X.imag)
    return Sr * Yr - Si * Yi, Sr * Yi + Si * Yr


def _oracle(c, F, X, k_s, kappa, I, V, omega_o):
    """``(1 − T(jW))·(F + k_s X)`` in numpy complex arithmetic, ``T = κV(s + I)/((s + V)s² + κVs + κIV)``."""
    s = 1j * np.asarray(c) / omega_o
    T = kappa * V * (s + I) / ((s + V) * s**2 + kappa * V * s + kappa * I * V)
    return (1.0 - T) * (F + k_s * X)


def test_error_harmonics_equal_the_complex_oracle_and_the_old_series():
    cycle = load_problem(HOP).duty_cycle
    Fh, Xh, _, _, w1 = duty._harmonics(cycle)
    c = w1 * np.arange(Fh.size)
    xs, sym = _symbols()
    args = list(xs.values())
    g_new, g_old = ca.vertcat(*duty.error_harmonics(c, Fh, Xh, sym)), ca.vertcat(*_old_error_harmonics(c, Fh, Xh, sym))
    new, old = ca.Function("new", args, [g_new]), ca.Function("old", args, [g_old])
    derived = ca.Function("derived", args, [sym["V"], sym["omega_o"]])
    lam, x = ca.SX.sym("lam", 2 * c.size), ca.vertcat(*args)
    hessian = lambda g: ca.Function("h", [x, lam], [ca.hessian(ca.dot(lam, g), x)[0]]).n_nodes()
    assert hessian(g_new) < 0.85 * hessian(g_old)  # the graph IPOPT evaluates each iteration
    for design in DESIGNS:
        values = _values(*design)
        V, omega_o = (float(v) for v in derived(*values))
        want = _oracle(c, Fh, Xh, values[0], values[4], values[5], V, omega_o)
        scale = np.max(np.abs(want))
        got = np.array(new(*values)).ravel()
        np.testing.assert_allclose(got[:c.size] + 1j * got[c.size:], want, rtol=0, atol=1e-13 * scale)
        before = np.array(old(*values)).ravel()
        np.testing.assert_allclose(got, before, rtol=0, atol=1e-12 * scale)


def _old_flow_rows(cycle, required, sym, level, smoothing=duty.SMOOTHING):
    """The flow-margin rows as :func:`codesign.duty.nlp_rows` wrote them before: one sample at a time."""
    k_s, A, P_s, Q_o = (sym[k] for k in ("k_s", "A", "P_s", "Q_o"))
    A_ret = sym.get("A_ret", A)
    single = sym.get("A_ret") is not None
    xdot, Fdot = cycle.rates()
    eps = smoothing * float(np.max(np.abs(xdot))) + 1e-300
    rows = []
    scale = (required * ca.exp(level)) ** 2
    for xd, Fd, f in zip(xdot, Fdot, cycle.force):
        v = xd + Fd / k_s
        if smoothing > 0:
            s = ca.tanh((v + 10.0 * eps * math.copysign(1.0, f)) / eps)
            area = A_ret + (A - A_ret) * 0.5 * (1.0 + ca.tanh((v - 10.0 * eps) / eps)) if single else A
        else:
            s = ca.if_else(v * f < 0, ca.sign(v), 1.0)
            area = ca.if_else(v >= 0, A, A_ret) if single else A
        rows.append(1.0 - s * f / (P_s * area) - scale * (area * v) ** 2 / Q_o**2)
    return rows


@pytest.mark.parametrize("single, smoothing", [(False, duty.SMOOTHING), (True, duty.SMOOTHING), (False, 0.0),
                                               (True, 0.0)])
def test_flow_rows_as_vectors_are_the_rows_one_at_a_time_to_the_bit(single, smoothing):
    cycle = load_problem(HOP).duty_cycle
    xs, sym = _symbols()
    if single:
        sym["A_ret"] = 0.7 * xs["A"]
    level = ca.SX.sym("level")
    args = [*xs.values(), level]
    x = ca.vertcat(*args)
    got = ca.vertcat(*duty.nlp_rows(cycle, "duty_flow_margin", 1.2, sym, level, smoothing))
    ref = ca.vertcat(*_old_flow_rows(cycle, 1.2, sym, level, smoothing))
    new = ca.Function("new", args, [got, ca.jacobian(got, x)])
    old = ca.Function("old", args, [ref, ca.jacobian(ref, x)])
    for design in DESIGNS:
        values = (*_values(*design), 0.05)
        for a, b in zip(new(*values), old(*values)):
            np.testing.assert_array_equal(np.array(a), np.array(b))


def test_tracking_rows_equal_the_old_rows_with_their_derivatives():
    """The tracking error's rows (FFT and weights folded into the series) against the previous rows
    (``1 − T`` through ``T``, the weights and the peak force applied to the expressions): values,
    Jacobian and the Hessian of a random combination, at the designs above."""
    cycle = load_problem(HOP).duty_cycle
    xs, sym = _symbols()
    level = ca.SX.sym("level")
    args = [*xs.values(), level]
    x = ca.vertcat(*args)
    got = ca.vertcat(*duty.nlp_rows(cycle, "duty_tracking_error", 0.15, sym, level))
    Fh, Xh, w, n, w1 = duty._harmonics(cycle)
    re, im = _old_error_harmonics(w1 * np.arange(Fh.size), Fh, Xh, sym)
    e = [v / float(np.max(np.abs(cycle.force))) for v in duty.synthesis_rows((w / n) * re, (w / n) * im, n,
                                                                             cycle.time.size)]
    bound = 0.15 * ca.exp(-level)
    ref = ca.vertcat(*([bound - v for v in e] + [bound + v for v in e]))
    lam = ca.SX.sym("lam", ref.numel())
    make = lambda g: ca.Function("f", [*args, lam], [g, ca.jacobian(g, x), ca.hessian(ca.dot(lam, g), x)[0]])
    new, old = make(got), make(ref)
    weights = np.random.default_rng(3).random(ref.numel())
    for design in DESIGNS:
        values = (*_values(*design), 0.05)
        for a, b in zip(new(*values, weights), old(*values, weights)):
            b = np.array(b)
            np.testing.assert_allclose(np.array(a), b, rtol=0, atol=1e-11 * max(1.0, np.max(np.abs(b))))
