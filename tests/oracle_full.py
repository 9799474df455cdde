"""An independent oracle of the completed actuator, for tests: physical equations, no ``codesign``.

At each ``s`` the actuator is five linear equations in SI units, solved as they
stand (no loop factorisation, no dimensionless groups):

* valve:      ``Q = G_v(s) i``,  ``G_v = K_v/((τ_v s + 1)(s²/ω_v² + 2ζ_v s/ω_v + 1))``;
* flow:       ``Q = A s x_p + C_h s P_L`` (oil compressibility, ``C_h = A²/k_h``,
  ``k_h = β(A_1² + A_2²)/V`` for both chambers at mid-stroke);
* piston:     ``m_p s² x_p = A P_L − F − c s x_p``, ``c = 2ζ_h √((k_s + k_h) m_p)``;
* spring:     ``F = k_s (x_p − x_l)``;
* controller: ``i = K (1 + K_i/s) D(s) (F_d − F)``, ``D = e^{−sT_d}(1 − e^{−sT})/(sT)``.

``A`` is the area the direction drives (cap side extending, annulus
retracting); the physical gains ``K``, ``K_i`` are the same in both.  The
margins and peaks come from the exact response on a dense grid (numpy, scipy),
stability from python-control's poles of the rational loop (Padé delays).
"""

from __future__ import annotations

import math

import control
import numpy as np
from scipy.optimize import brentq, minimize_scalar

I_RATED = 0.01  # A; any value: it cancels between K_v and K


def gains(d):
    """Physical PI gains of a design dict (cap side): K (A/N), K_i (rad/s)."""
    A, k_s, P_s, Q_o = d["A"], d["k_s"], d["P_s"], d["Q_o"]
    omega_o = k_s * Q_o / (P_s * A**2)
    K_v = Q_o / I_RATED
    return d["kappa"] * omega_o * A / (k_s * K_v), d["I"] * omega_o


def k_h(d):
    if d.get("beta") is None:
        return math.inf
    A2 = d["A"] - math.pi * d["rod"] ** 2 / 4 if d.get("rod") else d["A"]
    return d["beta"] * (d["A"] ** 2 + A2**2) / d["V_oil"]


def area(d, direction):
    return d["A"] - math.pi * d["rod"] ** 2 / 4 if direction == "retract" else d["A"]


def _valve(d, s):
    G = (d["Q_o"] / I_RATED) / (d["tau_v"] * s + 1)
    if d.get("w_v"):
        G = G / (s**2 / d["w_v"] ** 2 + 2 * d["z_v"] * s / d["w_v"] + 1)
    return G


def _digital(d, s):
    D = np.ones_like(s)
    if d.get("T"):
        D = D * (1 - np.exp(-s * d["T"])) / (s * d["T"])
    if d.get("T_d"):
        D = D * np.exp(-s * d["T_d"])
    return D


def _solve(d, direction, s, i_in=None, F_d=0.0, x_l=0.0):
    """F at each s: with ``i_in`` the valve current is imposed (loop broken), else the PI closes the loop."""
    s = np.atleast_1d(np.asarray(s, dtype=complex))
    A = area(d, direction)
    kh = k_h(d)
    C_h = 0.0 if math.isinf(kh) else A**2 / kh
    m = d.get("m_p") or 0.0
    c = 2 * d.get("z_h", 0.1) * math.sqrt((d["k_s"] + kh) * m) if m and not math.isinf(kh) else 0.0
    K, K_i = gains(d)
    n = len(s)
    # unknowns: i, Q, x_p, P_L, F
    M = np.zeros((n, 5, 5), dtype=complex)
    rhs = np.zeros((n, 5), dtype=complex)
    M[:, 0, 0], M[:, 0, 1] = -_valve(d, s), 1.0                       # Q − G_v i = 0
    M[:, 1, 1], M[:, 1, 2], M[:, 1, 3] = 1.0, -A * s, -C_h * s        # Q − A s x_p − C_h s P_L = 0
    M[:, 2, 2], M[:, 2, 3], M[:, 2, 4] = m * s**2 + c * s, -A, 1.0    # m s² x_p + c s x_p − A P_L + F = 0
    M[:, 3, 2], M[:, 3, 4] = -d["k_s"], 1.0                           # F − k_s x_p = −k_s x_l
    rhs[:, 3] = -d["k_s"] * x_l
    if i_in is None:
        C = K * (1 + K_i / s) * _digital(d, s)
        M[:, 4, 0], M[:, 4, 4] = 1.0, C                                # i + C F = C F_d
        rhs[:, 4] = C * F_d
    else:
        M[:, 4, 0] = 1.0
        rhs[:, 4] = i_in
    return np.linalg.solve(M, rhs[..., None])[..., 0][:, 4]


def T(d, direction, w):
    return _solve(d, direction, 1j * np.asarray(w, dtype=float), F_d=1.0)


def Z(d, direction, w):
    """F/x_l at zero command, N/m."""
    return _solve(d, direction, 1j * np.asarray(w, dtype=float), x_l=1.0)


def L(d, direction, w):
    """Loop gain: the PI times the plant from current to spring force."""
    s = 1j * np.asarray(w, dtype=float)
    K, K_i = gains(d)
    return K * (1 + K_i / s) * _digital(d, s) * _solve(d, direction, s, i_in=1.0)


# ---------------------------------------------------------------------------
# Figures from the exact response.
# ---------------------------------------------------------------------------

GRID = np.geomspace(1e-1, 1e6, 28001)  # rad/s


def _max(f, grid):
    v = f(grid)
    k = int(np.argmax(v))
    if 0 < k < len(grid) - 1:
        res = minimize_scalar(lambda y: -f(np.array([math.exp(y)]))[0],
                              bounds=(math.log(grid[k - 1]), math.log(grid[k + 1])), method="bounded",
                              options={"xatol": 1e-12})
        return max(v[k], -res.fun)
    return v[k]


def _roots(f, grid):
    v = f(grid)
    idx = np.nonzero(np.sign(v[:-1]) * np.sign(v[1:]) < 0)[0]
    return [brentq(lambda w: f(np.array([w]))[0], grid[k], grid[k + 1], xtol=1e-13, rtol=1e-14) for k in idx]


def figures(d, direction, impedance_band, passive_band):
    """bandwidth (rad/s), peak (dB), impedance peak (N/m), PM (deg, smallest), GM (dB, smallest), passivity."""
    Tg = np.abs(T(d, direction, GRID))
    k = int(np.nonzero(Tg < 1 / math.sqrt(2))[0][0])
    bw = brentq(lambda w: abs(T(d, direction, w)[0]) - 1 / math.sqrt(2), GRID[k - 1], GRID[k], xtol=1e-13)
    peak = 20 * math.log10(max(1.0, _max(lambda w: np.abs(T(d, direction, w)), GRID)))
    zg = np.geomspace(1e-3, impedance_band, 6001)
    imp = max(_max(lambda w: np.abs(Z(d, direction, w)), zg), abs(Z(d, direction, impedance_band)[0]))
    cross = _roots(lambda w: np.abs(L(d, direction, w)) - 1.0, GRID)
    pm = min(((180 + math.degrees(np.angle(L(d, direction, w)[0])) + 180) % 360 - 180) for w in cross)

    def im(w):
        Lw = L(d, direction, w)
        return Lw.imag / np.abs(Lw)

    # ∠L = −180° (mod 360°): the unwrapped phase passes an odd multiple of 180°
    Lg = L(d, direction, GRID)
    turns = np.floor((np.degrees(np.unwrap(np.angle(Lg))) + 180.0) / 360.0)
    idx = np.nonzero((turns[:-1] != turns[1:]) & (Lg.real[:-1] < 0) & (Lg.real[1:] < 0))[0]
    phase = [brentq(lambda w: im(np.array([w]))[0], GRID[k], GRID[k + 1], xtol=1e-13) for k in idx]
    gm = min((-20 * math.log10(abs(L(d, direction, w)[0])) for w in phase), default=math.inf)
    pg = np.geomspace(1e-3, passive_band, 6001)

    def index(w):
        Zm = -Z(d, direction, w) / (1j * w)
        return Zm.real / np.abs(Zm)

    # the infimum over (0, band]: the index tends to 0 as ω → 0 (Z_m is mass-like there)
    passivity = min(0.0, -_max(lambda w: -index(w), pg), float(index(np.array([passive_band]))[0]))
    return {"bandwidth": bw, "peak_db": peak, "impedance": imp, "pm": pm, "gm": gm, "passivity": passivity}


def stable(d, direction, pade_order=10):
    """Closed-loop stability from python-control's poles (time scaled to ms for conditioning)."""
    ws = 1e3  # s = ws·s'
    A = area(d, direction)
    kh = k_h(d)
    K, K_i = gains(d)
    valve = control.tf([d["Q_o"] / I_RATED], [d["tau_v"] * ws, 1])
    if d.get("w_v"):
        valve = valve * control.tf([1], [ws**2 / d["w_v"] ** 2, 2 * d["z_v"] * ws / d["w_v"], 1])
    pi = control.tf([K * ws, K * K_i], [ws, 0])
    # current → spring force at a fixed load: F = k_s k_h x_q / M, x_q = Q/(A s)
    integrator = control.tf([1], [A * ws, 0])
    if math.isinf(kh):
        mech = control.tf([d["k_s"]], [1])
    else:
        m = d.get("m_p") or 0.0
        c = 2 * d.get("z_h", 0.1) * math.sqrt((d["k_s"] + kh) * m) if m else 0.0
        mech = control.tf([d["k_s"] * kh], [m * ws**2, c * ws, d["k_s"] + kh])
    loop = pi * valve * integrator * mech
    if d.get("T_d"):
        num, den = control.pade(d["T_d"] * ws, pade_order)
        loop = loop * control.tf(num, den)
    if d.get("T"):
        num, den = control.pade(d["T"] * ws, pade_order)
        # (1 − e^{−sT})/(sT): den − num has no constant term, so it divides by s' exactly.
        diff = np.polysub(den, num)
        loop = loop * control.tf(diff[:-1], np.asarray(den) * d["T"] * ws)
    closed = control.feedback(loop, 1)
    return bool(np.all(np.real(closed.poles()) < 0))
