"""The tracking error's synthesis as an FFT in CasADi, written stage by stage on vectors (issue 17).

:func:`codesign.duty.nlp_rows` synthesises the tracking error at the cycle's samples from its harmonics,
``e_k = Re Σ_h c_h e^{2πikh/n}``.  As matrices that is ``m·n`` products; :func:`synthesis_rows` groups
the same sum as a radix-2 FFT (``n log n``), with the plain sum at its odd base.  The FFT is a CasADi
Function of the coefficients, made once per (coefficients, length) and called on each build's
expressions (:func:`_synthesis_function`).

It is written breadth-first: every sub-transform of one stage at once, as SX matrices, a column per
sub-transform, so that writing it is a few dozen CasADi calls instead of some five thousand (0.09 s
of the first build of a process, issue 17, round 8).  The graph is the one the recursion one element
at a time wrote (tests/test_duty_fft.py): the same operations on the same operands in the same order;
where a twiddle is a quarter turn, or an operand a structural zero (the coefficients past the
Nyquist one), CasADi's simplification of ``0·x``, ``1·x``, ``−1·x``, ``x ± 0`` and ``0 − x`` leaves no
expression, as the recursion made none.
"""

from __future__ import annotations

import math

__all__ = ["fft_pays", "synthesis_rows"]


def fft_pays(n: int) -> bool:
    """Whether :func:`synthesis_rows` beats the matrices for ``n`` points: its odd factor, summed
    plainly at the FFT's base, is small (every power of two; 60 = 4·15 still pays, 2·149 does not)."""
    odd = n
    while odd % 2 == 0 and odd > 1:
        odd //= 2
    return n >= 4 and odd <= 16


def _twiddle(k: int, n: int) -> tuple[float, float]:
    """``e^{2πik/n}``, exact at the quarter turns (a constant 1 or 0 makes no expression)."""
    q, r = divmod(4 * k, n)
    if r == 0:
        return ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))[q % 4]
    return math.cos(2.0 * math.pi * k / n), math.sin(2.0 * math.pi * k / n)


def _times(a_re, a_im, c_re, c_im):
    """``a·c`` elementwise, ``c`` constant (floats or DM): ``(a_re c_re − a_im c_im, a_re c_im + a_im c_re)``."""
    return a_re * c_re - a_im * c_im, a_re * c_im + a_im * c_re


def _bit_reversed(k: int, bits: int) -> int:
    return int(format(k, f"0{bits}b")[::-1], 2) if bits else 0


def _idft_columns(re, im, n: int):
    """``Y_k = Σ_j y_j e^{2πijk/n}`` of the SX column vectors ``re + i·im`` (length ``n``), as two SX
    column vectors: radix 2 while the length is even, the plain sum at the odd base.

    The recursion ``Y = E + w^k O, E − w^k O`` (``E``, ``O`` the transforms of the even and odd samples)
    unrolled from its leaves up: at each stage a matrix holds one sub-transform per column, its columns
    ``2j`` and ``2j + 1`` the even and odd halves of the next stage's column ``j``.
    """
    import casadi as ca

    q, p = n, 0
    while q % 2 == 0 and q > 1:
        q, p = q // 2, p + 1
    leaves = 1 << p
    # Leaf column c holds the samples y[rev(c) + 2^p r], r < q: those its path of even/odd splits keeps.
    order = [_bit_reversed(c, p) + leaves * r for c in range(leaves) for r in range(q)]
    M_re, M_im = ca.reshape(re[order], q, leaves), ca.reshape(im[order], q, leaves)
    if q > 1:  # the plain q-point sum of each leaf, term by term in j as the recursion summed it
        rows_re, rows_im = [], []
        for k in range(q):
            acc = None
            for j in range(q):
                term = _times(M_re[j, :], M_im[j, :], *_twiddle(j * k % q, q))
                acc = term if acc is None else (acc[0] + term[0], acc[1] + term[1])
            rows_re.append(acc[0])
            rows_im.append(acc[1])
        M_re, M_im = ca.vertcat(*rows_re), ca.vertcat(*rows_im)
    size = q
    while size < n:
        count = M_re.size2() // 2
        w = [_twiddle(k, 2 * size) for k in range(size)]
        W_re = ca.repmat(ca.DM([c[0] for c in w]), 1, count)
        W_im = ca.repmat(ca.DM([c[1] for c in w]), 1, count)
        E_re, E_im = M_re[:, 0::2], M_im[:, 0::2]
        T_re, T_im = _times(M_re[:, 1::2], M_im[:, 1::2], W_re, W_im)
        M_re, M_im = ca.vertcat(E_re + T_re, E_re - T_re), ca.vertcat(E_im + T_im, E_im - T_im)
        size *= 2
    return M_re, M_im


def synthesis_rows(re, im, n: int, m: int) -> list:
    """``e_k = Re Σ_h (re_h + i im_h) e^{2πikh/n}`` for ``k < m``: the real inverse transform of
    weighted rfft coefficients (:func:`codesign.duty._synthesis`'s ``C @ re + S @ im``) as a radix-2 FFT.

    The same sum, grouped otherwise (rounding apart): ``n log n`` operations instead of the
    matrices' ``m·n`` (the hopping leg's 128 samples: a fifth of the expression graph).
    ``re, im``: CasADi column vectors or sequences, the ``n//2 + 1`` coefficients already
    weighted (``w_h/n``).
    """
    import casadi as ca

    re = ca.vertcat(*re) if isinstance(re, (list, tuple)) else re
    im = ca.vertcat(*im) if isinstance(im, (list, tuple)) else im
    e = _synthesis_function(int(re.numel()), n, m)(re, im)
    return [e[k] for k in range(m)]


#: (coefficients, n, m, thread) -> the FFT of :func:`synthesis_rows` as a CasADi Function, built once.
#: The thread is in the key, as in :func:`codesign.nlp_structure.structure_key`: a CasADi Function is
#: not to be called from two threads at once.
_SYNTHESIS: dict = {}


def _synthesis_function(H: int, n: int, m: int):
    import threading

    key = (H, n, m, threading.get_ident())
    fn = _SYNTHESIS.get(key)
    if fn is None:
        import casadi as ca

        re, im = ca.SX.sym("re", H), ca.SX.sym("im", H)
        pad = ca.SX.zeros(n - H, 1)  # the coefficients past the Nyquist one: constant zeros, no expressions
        Y_re, _ = _idft_columns(ca.vertcat(re, pad), ca.vertcat(im, pad), n)
        fn = _SYNTHESIS[key] = ca.Function("synthesis", [re, im], [Y_re[:m]])
    return fn

