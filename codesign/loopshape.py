"""Frequency-domain analysis of the completed loop (one plant instance).

The completed plant has no polynomial form once the digital PI's hold and
delay are in (they are exact in frequency), and it can have several unit-gain
crossovers (a lightly damped oil or valve resonance lifts ``|L|`` again), so
every figure here is found on a dense logarithmic grid, bracketed, and
polished: crossings by bisection, extrema by a shrinking search, every bracket
of one loop at once.
Stability is decided from the poles of the rational model (each delay a Padé
approximant, :func:`codesign.plant.rational_loop`) and cross-checked by the
Nyquist criterion on the exact loop (:func:`nyquist_unstable`).

Frequencies are over ``ω_o`` (``W``); the caller turns them into rad/s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from . import plant

__all__ = ["LoopShape", "frequency_span", "gain_margin_db", "loop_shape", "nyquist_unstable", "poles", "response"]

_PER_DECADE = 400


@dataclass(frozen=True)
class LoopShape:
    """The figures of one instance's loop (frequencies over ω_o).

    ``crossovers`` every unit-gain crossover; ``phase_margin_deg`` the
    smallest over them; ``phase_crossovers`` where ``∠L = −180°``;
    ``gain_margin_db`` the smallest ``−20 log10 |L|`` there (∞ without one);
    ``impedance_peak`` is ``max |Z/k_s|`` over the impedance band;
    ``passivity_index`` ``min Re{Z_m}/|Z_m|`` over the passive band (None
    without a band); ``unstable_poles`` from the rational model and
    ``nyquist_unstable`` from the exact loop (counted when first asked: the
    metrics decide stability from the poles, and the count's 40 000-point
    sweep was two fifths of an analysis).
    """

    stable: bool
    unstable_poles: int
    bandwidth: float
    resonance_peak_db: float
    impedance_peak: float
    crossovers: tuple[float, ...]
    phase_margin_deg: float
    phase_crossovers: tuple[float, ...]
    gain_margin_db: float
    passivity_index: float | None
    loop: tuple = field(default=(), repr=False, compare=False)  # (kappa, I, V, groups) of the instance

    @cached_property
    def nyquist_unstable(self) -> int:
        """Closed-loop poles in the right half plane by the Nyquist criterion (:func:`nyquist_unstable`)."""
        return nyquist_unstable(*self.loop)


def response(kappa, I, V, groups, W):
    """Complex ``T``, ``Z/k_s`` and ``L`` at ``S = jW`` (numpy arrays)."""
    return plant.full_response_complex(kappa, I, V, groups, np.asarray(W, dtype=float))


def frequency_span(kappa, I, V, groups) -> tuple[float, float]:
    """A band ``(lo, hi)`` over ω_o that holds every feature of the loop with decades to spare."""
    marks = [kappa, I, V, math.sqrt(kappa * V), 1.0]
    for key in ("Wv", "Wh"):
        if key in groups:
            marks.append(groups[key])
    for key in ("th", "td"):
        if key in groups:
            marks.append(2.0 * math.pi / groups[key])
    marks = [m for m in marks if m > 0 and math.isfinite(m)]
    return 1e-3 * min(marks), 1e3 * max(marks)


def _grid(lo, hi):
    n = max(int(_PER_DECADE * math.log10(hi / lo)), 50)
    return np.geomspace(lo, hi, n)


# Every bracket's root or extremum is polished at once: one call of the response per step
# evaluates all of them (the response costs its call, not its length), so a loop whose hold
# and delay wrap the phase a hundred times costs what one with a single crossover does.
_T2, _LNL2, _IML, _Z2, _PASS = range(5)  # the kinds of polished function


def _phase_flips(L):
    """Grid cells where ``Im L`` changes sign while ``Re L < 0`` on both sides (phase crossovers)."""
    im = L.imag / np.abs(L)
    neg = (L.real[:-1] < 0) & (L.real[1:] < 0)
    return np.nonzero((np.sign(im[:-1]) * np.sign(im[1:]) < 0) & neg)[0]


def _gain_margins(Lx) -> list[float]:
    """``−20 log10 |L|`` at each phase crossover's ``L``."""
    return [-10.0 * math.log10(float(abs(L1) ** 2)) for L1 in Lx]


def gain_margin_db(kappa, I, V) -> float:
    """:class:`LoopShape`'s ``gain_margin_db`` of the paper's loop (no completed-plant term) alone.

    The same grid, brackets and bisection as :func:`loop_shape`, without the bandwidth, crossovers,
    peaks and poles, for a caller that takes those from the exact polynomial analysis (the paper's
    loop on tolerance scenarios, :func:`codesign.metrics._instance_metrics`).  It is the same number
    to the last bit because each bracket's iterates depend on that bracket alone and, for the
    paper's loop, numpy's arithmetic here does not depend on how many brackets share an array.
    Not so for the completed plant: numpy's in-place complex product of a one-element array rounds
    otherwise than of a longer one (``plant._extra_complex``'s hold and delay factors), so which
    brackets are polished together can move the last bit; that plant keeps :func:`loop_shape`.
    ``tests/test_loopshape_gain.py`` compares the two.
    """
    groups: dict = {}
    lo, hi = frequency_span(kappa, I, V, groups)
    W = _grid(lo, hi)
    L = plant.full_loop_complex(kappa, I, V, groups, W)
    flips = _phase_flips(L)
    if len(flips) == 0:  # the usual case: the paper's loop reaches −180° only in its limits
        return math.inf
    lnW = np.log(W)

    def f(kinds, w):
        L = plant.full_loop_complex(kappa, I, V, groups, w)
        return L.imag / np.abs(L)  # _values' _IML

    roots = _roots(f, np.full(len(flips), _IML), lnW[flips], lnW[flips + 1])
    return min(_gain_margins(plant.full_loop_complex(kappa, I, V, groups, roots)))


def _values(kappa, I, V, groups, kinds, W):
    """Each kind's function at its frequency (``kinds``, ``W`` arrays of one length, ``kinds`` integers).

    Only what the kinds present need is computed: the roots' steps need ``T`` and ``L`` but not the
    impedance, so they take ``L`` alone and ``T = L/(1 + L)`` as :func:`codesign.plant.full_response_complex`
    forms it (the same operations on the same arrays: the same numbers; a tenth of an analysis).
    """
    present = np.bincount(kinds, minlength=5)
    if present[_Z2] or present[_PASS]:
        T, Z, L = response(kappa, I, V, groups, W)
    else:
        L = plant.full_loop_complex(kappa, I, V, groups, W)
        T, Z = (L / (1.0 + L) if present[_T2] else None), None
    out = np.empty(len(W))
    for kind, fn in ((_T2, lambda m: np.abs(T[m]) ** 2 - 0.5), (_LNL2, lambda m: np.log(np.abs(L[m]) ** 2)),
                     (_IML, lambda m: L[m].imag / np.abs(L[m])), (_Z2, lambda m: np.abs(Z[m]) ** 2),
                     (_PASS, lambda m: _index(Z[m], W[m]))):
        if present[kind]:
            m = kinds == kind
            out[m] = fn(m)
    return out


def _index(Z, W):
    """``Re Z_m/|Z_m|`` of the motion impedance ``Z_m = −Z/(jW)``."""
    Zm = -Z / (1j * W)
    return np.real(Zm) / np.abs(Zm)


def _roots(f, kinds, a, b):
    """Roots in log-frequency of each bracket ``[a_k, b_k]`` (the grid's), as frequencies, all at once.

    Bisection on arrays to the tolerance ``brentq`` was given (``1e-13``
    absolute plus relative in ``ln W``); a bracket without a sign change (at
    rounding level) gives its middle, an end at zero that end, as before.
    """
    a, b = np.asarray(a, float).copy(), np.asarray(b, float).copy()
    if len(a) == 0:
        return np.array([])
    fa = f(np.concatenate([kinds, kinds]), np.exp(np.concatenate([a, b])))
    fa, fb = fa[:len(a)], fa[len(a):]
    out = np.exp(0.5 * (a + b))
    out[fb == 0.0] = np.exp(b[fb == 0.0])
    out[fa == 0.0] = np.exp(a[fa == 0.0])
    live = (fa != 0.0) & (fb != 0.0) & (fa * fb < 0.0)
    a, b, fa, kinds_l, idx = a[live], b[live], fa[live], kinds[live], np.nonzero(live)[0]
    # ~40 halvings of a grid cell (ln 10/400) reach 1e-13 · (1 + |ln W|).
    for _ in range(200):
        if len(a) == 0:
            break
        m = 0.5 * (a + b)
        fm = f(kinds_l, np.exp(m))
        left = np.sign(fm) == np.sign(fa)  # the root is in [m, b]
        a, fa = np.where(left, m, a), np.where(left, fm, fa)
        b = np.where(left, b, m)
        hit = fm == 0.0
        done = hit | (b - a <= 2e-13 * (1.0 + np.abs(m)))
        if not done.any():  # most steps: no bracket is finished (they finish together, ~40 halvings in)
            continue
        out[idx[done]] = np.exp(np.where(hit, m, 0.5 * (a + b))[done])
        keep = ~done
        a, b, fa, kinds_l, idx = a[keep], b[keep], fa[keep], kinds_l[keep], idx[keep]
    return out


def _extrema(f, kinds, W, values, largest):
    """Largest (``largest`` True) or smallest value of each kind's function near its grid's best point.

    ``W``, ``values`` and ``largest`` are lists, one entry per kind.  Each best
    grid point's neighbours bracket the extremum; the bracket is searched on 17
    points and shrunk to the best point's neighbours (÷8 a step) until it is
    ``1e-12`` wide in ``ln W`` (the ``xatol`` of the bounded search before).
    """
    best = np.array([float(np.max(v) if big else np.min(v)) for v, big in zip(values, largest)])
    ks = [int(np.argmax(v) if big else np.argmin(v)) for v, big in zip(values, largest)]
    inner = [j for j, k in enumerate(ks) if 0 < k < len(W[j]) - 1]
    if not inner:
        return best
    sign = np.array([1.0 if largest[j] else -1.0 for j in inner])  # maximise sign·f
    lo = np.array([math.log(W[j][ks[j] - 1]) for j in inner])
    hi = np.array([math.log(W[j][ks[j] + 1]) for j in inner])
    kind = np.asarray(kinds)[inner]
    t = np.linspace(0.0, 1.0, 17)
    top = np.full(len(inner), -np.inf)
    for _ in range(30):  # ÷8 a step: 30 steps take a grid cell far below 1e-12
        y = lo[:, None] + (hi - lo)[:, None] * t[None, :]
        v = sign[:, None] * f(np.repeat(kind, len(t)), np.exp(y.ravel())).reshape(y.shape)
        v = np.where(np.isnan(v), -np.inf, v)
        k = np.argmax(v, axis=1)
        top = np.maximum(top, v[np.arange(len(k)), k])
        if np.all(hi - lo <= 1e-12):
            break
        k = np.clip(k, 1, len(t) - 2)
        lo, hi = y[np.arange(len(k)), k - 1], y[np.arange(len(k)), k + 1]
    for n, j in enumerate(inner):
        best[j] = max(best[j], top[n]) if largest[j] else min(best[j], -top[n])
    return best


def poles(kappa, I, V, groups) -> np.ndarray:
    """Closed-loop poles of the rational model, over ω_o."""
    num, den = plant.rational_loop(kappa, I, V, groups)
    char = (num + den).coef
    char = char / char[-1]
    return np.roots(char[::-1])


def nyquist_unstable(kappa, I, V, groups, n: int = 40000) -> int:
    """Closed-loop poles in the right half plane by the Nyquist criterion on the exact loop.

    ``L`` has two poles at the origin (the PI's and the piston's integrators)
    and none elsewhere in the closed right half plane.  Indenting the contour
    to the right of the origin, ``1 + L`` turns by ``−2π`` there, so the count
    is ``Z = 1 − Δ/π``, ``Δ`` the continuous change of ``arg(1 + L(jW))`` from
    ``W → 0⁺`` to ``W → ∞``.
    """
    lo, hi = frequency_span(kappa, I, V, groups)
    W = np.geomspace(lo * 1e-3, hi * 1e2, n)
    L = plant.full_loop_complex(kappa, I, V, groups, W)
    arg = np.unwrap(np.angle(1.0 + L))
    return int(round(1.0 - (arg[-1] - arg[0]) / math.pi))


def loop_shape(kappa, I, V, groups, impedance_band: float, passive_band: float | None = None) -> LoopShape:
    """Every figure of one instance's loop (see :class:`LoopShape`).

    Parameters
    ----------
    kappa, I, V : eq 12's groups of the instance
    groups : dict
        :data:`codesign.plant.EXTENDED_GROUPS` of the instance.
    impedance_band, passive_band : float
        Upper ends of the impedance and passivity bands over ω_o.
    """
    lo, hi = frequency_span(kappa, I, V, groups)
    W = _grid(lo, hi)
    L = plant.full_loop_complex(kappa, I, V, groups, W)
    T = L / (1.0 + L)  # as plant.full_response_complex forms it (no impedance wanted on this grid)

    def f(kinds, w):
        return _values(kappa, I, V, groups, kinds, w)

    p = poles(kappa, I, V, groups)
    unstable = int(np.count_nonzero(p.real >= 0.0))
    lnW = np.log(W)

    # Every bracketed root at once: the bandwidth (|T|² = 1/2 below the first grid point under it),
    # the unit-gain crossovers, and the phase crossovers: Im L changes sign while Re L < 0 on both
    # sides (a notch of the hold, where L passes through 0, is not one).  All of them are kept, also
    # those far above the crossover: polished together they cost one response call a step.  Where
    # the hold and delay turn the phase by more than π in one grid cell (decades above the
    # crossover, |L| ≪ 1), a cell can hold several sign changes; bisection may then settle on
    # another of them than Brent's method did.  The count is the same (one per cell), and the gain
    # margin, the smallest −20 log|L| over them, is set far below such cells, so no figure moves.
    T2 = np.abs(T) ** 2
    first = np.nonzero(T2 - 0.5 < 0.0)[0]
    bw_k = [first[0]] if len(first) and first[0] > 0 else []
    mag = np.log(np.abs(L) ** 2)
    cross_k = np.nonzero(np.sign(mag[:-1]) * np.sign(mag[1:]) < 0)[0]
    flips = _phase_flips(L)
    kinds = np.concatenate([np.full(len(bw_k), _T2), np.full(len(cross_k), _LNL2), np.full(len(flips), _IML)])
    a = np.concatenate([lnW[np.asarray(bw_k, int) - 1], lnW[cross_k], lnW[flips]])
    b = np.concatenate([lnW[np.asarray(bw_k, int)], lnW[cross_k + 1], lnW[flips + 1]])
    roots = _roots(f, kinds.astype(int), a, b)
    n_bw, n_c = len(bw_k), len(cross_k)
    if len(first) == 0:
        bandwidth = math.inf
    elif first[0] == 0:
        bandwidth = W[0]
    else:
        bandwidth = float(roots[0])
    crossovers = tuple(float(w) for w in roots[n_bw:n_bw + n_c])
    phase_x = tuple(float(w) for w in roots[n_bw + n_c:])

    # The extrema, polished together: the resonance peak, the impedance peak, the passivity index.
    Wz = _grid(lo, impedance_band) if impedance_band > lo else np.array([impedance_band])
    Wp = _grid(lo, passive_band) if passive_band is not None else None
    ends = [impedance_band] + ([passive_band] if passive_band is not None else [])
    _, Zz, _ = response(kappa, I, V, groups, np.concatenate([Wz, ends] + ([Wp] if Wp is not None else [])))
    Zz2 = np.abs(Zz[:len(Wz)]) ** 2
    ext_W, ext_v, ext_k, ext_big = [W, Wz], [T2, Zz2], [_T2, _Z2], [True, True]
    if Wp is not None:
        ext_W.append(Wp)
        ext_v.append(_index(Zz[len(Wz) + 2:], Wp))
        ext_k.append(_PASS)
        ext_big.append(False)
    # _T2's function is |T|² − 1/2 (for its root): its extremum is shifted back below.
    ext_v[0] = T2 - 0.5
    best = _extrema(f, ext_k, ext_W, ext_v, ext_big)
    peak = max(1.0, float(best[0]) + 0.5)
    imp = math.sqrt(max(float(best[1]), float(np.abs(Zz[len(Wz)]) ** 2)))

    pms, gms = [], []
    if crossovers or phase_x:
        Lx = plant.full_loop_complex(kappa, I, V, groups, np.array(crossovers + phase_x))
        for L1 in Lx[:len(crossovers)]:
            phase = 180.0 + math.degrees(math.atan2(L1.imag, L1.real))
            pms.append((phase + 180.0) % 360.0 - 180.0)
        gms = _gain_margins(Lx[len(crossovers):])
    pm = min(pms) if pms else math.inf
    gm = min(gms) if gms else math.inf

    passivity = None
    if passive_band is not None:
        # The index tends to 0 as W → 0 (the loop's integrators make Z_m mass-like there), so the
        # infimum over the band is at most 0: 0 for a passive actuator, negative otherwise.
        at_band = float(_index(Zz[len(Wz) + 1:len(Wz) + 2], np.array([passive_band]))[0])
        passivity = min(0.0, float(best[2]), at_band)
    return LoopShape(unstable == 0, unstable, bandwidth, 10.0 * math.log10(peak), imp,
                     crossovers, pm, phase_x, gm, passivity, (kappa, I, V, dict(groups)))
