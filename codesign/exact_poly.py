"""Exact frequencies of the paper's loop: roots of polynomials in ``x = Ω²`` (:mod:`codesign.metrics`).

On ``S = jΩ`` the squared magnitudes of eqs 13 and 14 are ratios of
polynomials in ``x`` (:func:`codesign.plant.magnitude_polynomials`): the −3 dB
point, the resonance peak and the impedance peak are their roots, polished by
Newton steps.  The polynomials are handled on bare coefficients (:class:`Coef`).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["Coef", "closed_loop_bandwidth", "magnitude_coefs", "peak", "polish", "positive_roots"]


class Coef:
    """The part of :class:`numpy.polynomial.Polynomial` an analysis uses, on its coefficients.

    The same arithmetic as numpy's (``convolve`` products, trailing zeros
    trimmed, Horner's rule in the same order, numpy's own root finder), so every number is the class's to the bit, without the
    class's bookkeeping per call (domain maps, series checks): two thirds of
    an analysis' time when it went through the class.
    """

    __slots__ = ("coef",)

    def __init__(self, coef):
        self.coef = np.asarray(coef, dtype=float)

    @staticmethod
    def _trim(c: np.ndarray) -> np.ndarray:
        n = len(c)
        while n > 1 and c[n - 1] == 0:
            n -= 1
        return c[:n]

    def degree(self) -> int:
        return len(self.coef) - 1

    def deriv(self) -> Coef:
        c = self.coef
        if len(c) <= 1:
            return Coef(c[:1] * 0)
        return Coef(np.arange(1, len(c)) * c[1:])

    def __call__(self, x):
        if isinstance(x, np.ndarray):
            return np.polynomial.polynomial.polyval(x, self.coef)
        c = self.coef.tolist()
        c0 = c[-1] + x * 0
        for a in reversed(c[:-1]):
            c0 = a + c0 * x
        return c0

    def __mul__(self, other: Coef) -> Coef:
        return Coef(self._trim(np.convolve(self._trim(self.coef), self._trim(other.coef))))

    def __rmul__(self, scalar: float) -> Coef:
        return Coef(self._trim(np.convolve(np.array([float(scalar)]), self._trim(self.coef))))

    def __pow__(self, power: int) -> Coef:
        c = self._trim(self.coef)
        out = c
        for _ in range(2, int(power) + 1):
            out = np.convolve(out, c)
        return Coef(out)

    def __add__(self, other: Coef) -> Coef:
        c1, c2 = self._trim(self.coef).copy(), self._trim(other.coef).copy()
        if len(c1) > len(c2):
            c1[:len(c2)] += c2
            return Coef(self._trim(c1))
        c2[:len(c1)] += c1
        return Coef(self._trim(c2))

    def __sub__(self, other: Coef) -> Coef:
        c1, c2 = self._trim(self.coef).copy(), self._trim(other.coef).copy()
        if len(c1) > len(c2):
            c1[:len(c2)] -= c2
            return Coef(self._trim(c1))
        c2 = -c2
        c2[:len(c1)] += c1
        return Coef(self._trim(c2))

    def roots(self) -> np.ndarray:
        # numpy's own root finder (its companion matrix differs between numpy versions).
        return np.polynomial.polynomial.polyroots(self.coef)


def magnitude_coefs(kappa: float, I: float, V: float) -> tuple[Coef, Coef, Coef]:
    """:func:`codesign.plant.magnitude_polynomials` on :class:`Coef`, by the same arithmetic."""
    D = V**2 * Coef([kappa * I, -1.0]) ** 2 + Coef([0.0, 1.0]) * Coef([kappa * V, -1.0]) ** 2
    N_T = (kappa * V) ** 2 * Coef([I**2, 1.0])
    N_Z = Coef([0.0, 0.0, 1.0]) * Coef([V**2, 1.0])
    return N_T, N_Z, D


def polish(poly: Coef, x: float) -> float:
    """A root ``x`` of ``poly`` improved by up to three Newton steps (none that jumps more than 10 %)."""
    d = poly.deriv()
    for _ in range(3):
        slope = d(x)
        if slope == 0.0:
            break
        step = poly(x) / slope
        if not math.isfinite(step) or abs(step) > 0.1 * abs(x):
            break
        x -= step
    return x


def positive_roots(poly: Coef, upper: float = math.inf) -> list[float]:
    """The real roots of ``poly`` in ``(0, upper)``, polished, in ascending order."""
    if poly.degree() < 1:
        return []
    out = []
    for r in poly.roots():
        if abs(r.imag) <= 1e-7 * max(1.0, abs(r.real)) and r.real > 0.0:
            x = polish(poly, float(r.real))
            if 0.0 < x < upper:
                out.append(x)
    return sorted(out)


def closed_loop_bandwidth(N_T, D) -> float:
    """Lowest Ω where |T|² falls below 1/2: the first sign change of 2N_T − D."""
    h = 2.0 * N_T - D
    for x in positive_roots(h):
        if h(x * (1.0 + 1e-7)) < 0.0:
            return math.sqrt(x)
    return math.inf


def peak(N, D, upper: float = math.inf) -> float:
    """max N/D over 0 ≤ x ≤ upper, from the end points and the stationary points."""
    candidates = [0.0] + positive_roots(N.deriv() * D - N * D.deriv(), upper)
    if math.isfinite(upper):
        candidates.append(upper)
    best = 0.0
    for x in candidates:
        den = D(x)
        value = N(x) / den if den > 0.0 else math.inf
        best = max(best, value)
    return best
