"""The tracking error's rows as a radix-2 FFT (issue 17) against the synthesis matrices and numpy's irfft.

:func:`codesign.duty.synthesis_rows` regroups the sum ``C @ re + S @ im`` of :func:`codesign.duty._synthesis`;
the reference here is that matrix product in numpy, and ``numpy.fft.irfft`` of the same coefficients (what
:func:`codesign.duty.analyze_cycle` computes), on periodic and open cycles, even and odd lengths.  The NLP's
rows themselves are checked against the numpy analysis in tests/test_duty.py, and here against the
matrix rows they replace, as rows and through the hopping leg's whole solve.
"""

from __future__ import annotations

import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from codesign import duty, duty_fft, nlp_structure
from codesign.optimize import solve
from codesign.spec import load_problem


def _cycle(n_samples: int, periodic: bool, seed: int = 1):
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 0.4, n_samples + 1 if periodic else n_samples)
    F = 600.0 + 200.0 * np.sin(2 * np.pi * t / 0.4) + 50.0 * rng.standard_normal(t.size)
    x = 1e-2 * np.cos(2 * np.pi * t / 0.4) + 1e-3 * rng.standard_normal(t.size)
    if periodic:
        F[-1], x[-1] = F[0], x[0]
    return duty.make_cycle(t, F, x) if periodic else duty.make_cycle(t, F, x, periodic=False)


@pytest.mark.parametrize("n_samples, periodic", [(128, True), (60, True), (7, True), (33, False), (64, False)])
def test_fft_rows_equal_the_synthesis_matrices(n_samples, periodic):
    cycle = _cycle(n_samples, periodic)
    Fh, _, w, n, _ = duty._harmonics(cycle)
    m = cycle.time.size
    rng = np.random.default_rng(n_samples)
    c = rng.standard_normal(Fh.size) + 1j * rng.standard_normal(Fh.size)
    re, im = ca.SX.sym("re", Fh.size), ca.SX.sym("im", Fh.size)
    rows = ca.Function("rows", [re, im], [ca.vertcat(*duty.synthesis_rows((w / n) * re, (w / n) * im, n, m))])
    got = np.array(rows(c.real, c.imag)).ravel()
    C, S = duty._synthesis(cycle)
    scale = np.max(np.abs(C @ c.real + S @ c.imag))
    np.testing.assert_allclose(got, C @ c.real + S @ c.imag, rtol=0, atol=1e-13 * scale)
    np.testing.assert_allclose(got, np.fft.irfft(c, n)[:m], rtol=0, atol=1e-13 * scale)


def test_fft_is_used_where_it_pays():
    assert duty.fft_pays(128) and duty.fft_pays(60) and duty.fft_pays(64)
    assert not duty.fft_pays(298) and not duty.fft_pays(97)
    # the hopping leg's 128-sample cycle: the rows' graph is a fraction of the matrices'
    cycle = _cycle(128, True)
    Fh, _, w, n, _ = duty._harmonics(cycle)
    re, im = ca.SX.sym("re", Fh.size), ca.SX.sym("im", Fh.size)
    fft = ca.Function("fft", [re, im], [ca.vertcat(*duty.synthesis_rows((w / n) * re, (w / n) * im, n, n))])
    C, S = duty._synthesis(cycle)
    mat = ca.Function("mat", [re, im], [ca.mtimes(ca.DM(C), re) + ca.mtimes(ca.DM(S), im)])
    assert fft.n_nodes() < 0.2 * mat.n_nodes()


HOP = Path(__file__).resolve().parents[1] / "problems" / "hopping_leg.yaml"


def _tracking_rows(cycle, monkeypatch, fft: bool):
    monkeypatch.setattr(duty, "fft_pays", lambda n: fft)
    names = ("k_s", "A", "P_s", "Q_o", "kappa", "I")
    xs = {k: ca.SX.sym(k) for k in names}
    omega_o = xs["k_s"] * xs["Q_o"] / (xs["P_s"] * xs["A"] ** 2)
    sym = dict(xs, omega_o=omega_o, V=omega_o / 4.0)
    lvl = ca.SX.sym("level")
    rows = duty.nlp_rows(cycle, "duty_tracking_error", 0.15, sym, lvl)
    return ca.Function("rows", [*xs.values(), lvl], [ca.vertcat(*rows)])


def test_the_nlp_tracking_rows_equal_the_matrix_rows(monkeypatch):
    """The hopping leg's tracking rows through the FFT against the same rows through the matrices (the
    form before issue 17's round 6), at several designs."""
    cycle = load_problem(HOP).duty_cycle
    assert duty.fft_pays(duty._harmonics(cycle)[3])
    fft, mat = _tracking_rows(cycle, monkeypatch, True), _tracking_rows(cycle, monkeypatch, False)
    assert fft.n_nodes() < 0.3 * mat.n_nodes()
    for k_s, A, kappa, I in ((20e3, 1e-4, 2.0, 0.3), (2e6, 4.6e-4, 0.5, 3.0), (5e3, 5e-5, 50.0, 0.02)):
        args = (k_s, A, 20e6, 1.6e-4, kappa, I, 0.1)
        got, ref = np.array(fft(*args)).ravel(), np.array(mat(*args)).ravel()
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12 * max(1.0, np.max(np.abs(ref))))


def test_the_hopping_solve_with_the_fft_rows_is_the_matrix_rows_solve(monkeypatch):
    """The whole solve, each NLP built afresh: the FFT rows give the matrix rows' leximin and design."""
    problem = load_problem(HOP)
    nlp_structure.BUILT.clear()
    with_fft = solve(problem)
    monkeypatch.setattr(duty, "fft_pays", lambda n: False)
    nlp_structure.BUILT.clear()
    with_matrices = solve(problem)
    nlp_structure.BUILT.clear()
    assert with_fft.status == with_matrices.status == "optimal"
    for name, level in with_matrices.levels.items():
        assert math.isclose(with_fft.levels[name], level, rel_tol=1e-7, abs_tol=1e-9), name
    for key, value in with_matrices.analysis.design.to_dict().items():
        assert math.isclose(with_fft.analysis.design.to_dict()[key], value, rel_tol=1e-7), key


# The FFT as round 6 wrote it, one element at a time (the recursion codesign.duty_fft unrolls stage by stage):
# the reference for the graph the vectorised stages write.

def _cadd(a, b, sign=1.0):
    if b is None:
        return a
    if a is None:
        return b if sign > 0 else (-b[0], -b[1])
    return (a[0] + b[0], a[1] + b[1]) if sign > 0 else (a[0] - b[0], a[1] - b[1])


def _times_constant(a, c):
    if a is None:
        return None
    if c == (1.0, 0.0):
        return a
    if c == (-1.0, 0.0):
        return -a[0], -a[1]
    if c == (0.0, 1.0):
        return -a[1], a[0]
    if c == (0.0, -1.0):
        return a[1], -a[0]
    return a[0] * c[0] - a[1] * c[1], a[0] * c[1] + a[1] * c[0]


def _idft(y: list) -> list:
    N = len(y)
    if N == 1:
        return list(y)
    if N % 2:
        out = []
        for k in range(N):
            acc = None
            for j, v in enumerate(y):
                acc = _cadd(acc, _times_constant(v, duty_fft._twiddle(j * k % N, N)))
            out.append(acc)
        return out
    even, odd = _idft(y[0::2]), _idft(y[1::2])
    out = [None] * N
    for k in range(N // 2):
        t = _times_constant(odd[k], duty_fft._twiddle(k, N))
        out[k], out[k + N // 2] = _cadd(even[k], t), _cadd(even[k], t, -1.0)
    return out


@pytest.mark.parametrize("n, m", [(128, 128), (60, 60), (64, 33), (120, 61), (14, 14), (16, 9), (4, 4)])
def test_the_stages_on_vectors_write_the_recursion_s_graph(n, m):
    """The FFT written a stage at a time on SX matrices is the element-at-a-time recursion's expression,
    node for node (so the same values to the bit), periodic lengths with and without an odd base."""
    H = n // 2 + 1
    re, im = ca.SX.sym("re", H), ca.SX.sym("im", H)
    out = _idft([(re[h], im[h]) for h in range(H)] + [None] * (n - H))[:m]
    old = ca.Function("old", [re, im], [ca.vertcat(*[v[0] if v is not None else 0.0 for v in out])])
    new = duty_fft._synthesis_function(H, n, m)
    assert new.n_nodes() == old.n_nodes()
    assert str(new(re, im)) == str(old(re, im))
    c = np.random.default_rng(n).standard_normal((2, H))
    np.testing.assert_array_equal(np.array(new(*c)), np.array(old(*c)))
