"""The duty rows written as vectors (issue 17, round 8) against the rows written one sample at a time.

:func:`codesign.duty.nlp_rows` writes the flow-margin rows and the tracking error's rows with a few
vector operations instead of a Python loop over the samples.  The reference is the previous loop (kept
here): the expression graph must be the same, node for node (compared as CasADi prints it), so that
the values and every derivative IPOPT evaluates are the same to the bit — the hopping leg's IPOPT
paths follow the rounding of the Hessian (a formulation equal to it only to rounding, tried in this
round, took 776 iterations in the first stage instead of 603).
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


def _symbols(single: bool):
    xs = {k: ca.SX.sym(k) for k in NAMES}
    omega_o = ca.sqrt(xs["k_s"] * xs["Q_o"] / (xs["P_s"] * xs["A"] ** 2))
    sym = dict(xs, omega_o=omega_o, V=0.25 * omega_o + xs["I"])
    if single:
        sym["A_ret"] = 0.7 * xs["A"]
    return ca.vertcat(*xs.values()), sym


def _old_flow_rows(cycle, required, sym, level, smoothing):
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


def _old_tracking_rows(cycle, required, sym, level):
    """The tracking error's rows as before: each sample divided by the peak force, then ± the bound, in turn."""
    Fh, Xh, w, n, w1 = duty._harmonics(cycle)
    Sr, Si = duty._sensitivity(sym["kappa"], sym["I"], sym["V"], ca.DM(w1 * np.arange(Fh.size)) / sym["omega_o"])
    Yr = ca.DM(Fh.real) + sym["k_s"] * ca.DM(Xh.real)
    Yi = ca.DM(Fh.imag) + sym["k_s"] * ca.DM(Xh.imag)
    re, im = Sr * Yr - Si * Yi, Sr * Yi + Si * Yr
    if duty.fft_pays(n):
        e = duty.synthesis_rows((w / n) * re, (w / n) * im, n, cycle.time.size)
    else:
        C, S = duty._synthesis(cycle)
        e = ca.mtimes(ca.DM(C), re) + ca.mtimes(ca.DM(S), im)
        e = [e[k] for k in range(e.numel())]
    bound = required * ca.exp(-level)
    e = [v / float(np.max(np.abs(cycle.force))) for v in e]
    return [bound - v for v in e] + [bound + v for v in e]


def _same_graph(new_rows, old_rows, x, level):
    """The rows, and the Hessian of a weighted sum of them, printed alike; and equal values at a design."""
    new, old = ca.vertcat(*new_rows), ca.vertcat(*old_rows)
    assert new.numel() == old.numel()
    assert str(new) == str(old)
    lam = ca.SX.sym("lam", old.numel())
    z = ca.vertcat(x, level)
    assert str(ca.hessian(ca.dot(lam, new), z)[0]) == str(ca.hessian(ca.dot(lam, old), z)[0])
    f = lambda g: ca.Function("f", [z, lam], [g, ca.jacobian(g, z)])
    at = (np.array([315e3, 1.29e-4, 20e6, 1.6e-4, 2.0, 0.3, 0.05]), np.random.default_rng(0).random(old.numel()))
    for a, b in zip(f(new)(*at), f(old)(*at)):
        np.testing.assert_array_equal(np.array(a), np.array(b))


@pytest.mark.parametrize("single, smoothing", [(False, duty.SMOOTHING), (True, duty.SMOOTHING), (False, 0.0),
                                               (True, 0.0)])
def test_flow_rows_as_vectors_are_the_rows_one_at_a_time(single, smoothing):
    cycle = load_problem(HOP).duty_cycle
    x, sym = _symbols(single)
    level = ca.SX.sym("level")
    _same_graph(duty.nlp_rows(cycle, "duty_flow_margin", 1.2, sym, level, smoothing),
                _old_flow_rows(cycle, 1.2, sym, level, smoothing), x, level)


@pytest.mark.parametrize("fft", [True, False])
def test_tracking_rows_as_vectors_are_the_rows_one_at_a_time(fft, monkeypatch):
    cycle = load_problem(HOP).duty_cycle
    monkeypatch.setattr(duty, "fft_pays", lambda n: fft)
    x, sym = _symbols(False)
    level = ca.SX.sym("level")
    _same_graph(duty.nlp_rows(cycle, "duty_tracking_error", 0.15, sym, level),
                _old_tracking_rows(cycle, 0.15, sym, level), x, level)
