"""The completed plant in the nonlinear time-domain model (issue 13).

The terms of :mod:`codesign.plant`'s completed loop, kept nonlinear where the
hardware is:

* spool: the first-order stage ``τ_v ẋ_1 = u − x_1`` and, with
  ``valve_natural_frequency``, the second-order stage
  ``ẍ_v = ω_v² (x_1 − x_v) − 2ζ_v ω_v ẋ_v``;
* flow through the square-root orifice of eq 7 on the *hydraulic* force
  ``f_h = A p_L`` (not the spring's), the area the direction of the spool
  drives (cap side extending, annulus retracting);
* the oil column: ``ḟ_h = k_h (Q/A − ẋ_p)``; the piston
  ``m_p ẍ_p = f_h − F − c ẋ_p`` (without a mass, ``f_h = F``, the oil and the
  spring in series); incompressible oil gives back ``ẋ_p = Q/A``;
* the PI of eq 3 with back-calculation anti-windup, continuous, or sampled
  every ``T`` (``control_rate``) and applied ``T_d`` (``control_delay``)
  later, held in between (zero-order hold).

The digital loop is integrated sample interval by sample interval (RK4 within the stability reach of
the fastest mode, LSODA where the orifice turns stiff near stall), the held command
a constant within each; the continuous one in one go.
"""

from __future__ import annotations

import heapq
import math

import numpy as np
from scipy.integrate import solve_ivp

__all__ = ["run_full"]

#: Explicit steps keep ``h·λ_max`` below this (RK4 is stable to about 2.8 on both axes; 1 keeps the
#: fastest mode accurate too), and give way to LSODA beyond this many steps in one interval.
_RK4_REACH = 0.5
_RK4_MAX_STEPS = 40


def _rk4(f, t0, t1, y, n):
    """``n`` classical Runge–Kutta steps from ``t0`` to ``t1``: the times and the states (rows)."""
    h = (t1 - t0) / n
    ts, ys = [t0], [y]
    t = t0
    for _ in range(n):
        k1 = f(t, y)
        k2 = f(t + 0.5 * h, y + 0.5 * h * k1)
        k3 = f(t + 0.5 * h, y + 0.5 * h * k2)
        k4 = f(t + h, y + h * k3)
        y = y + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        t += h
        ts.append(t)
        ys.append(y)
    return np.array(ts), np.array(ys)


def _terms(act):
    terms = dict(act.terms)
    rod = terms.get("rod_diameter")
    A_r = act.A - math.pi * rod**2 / 4.0 if rod else act.A
    k_h = None
    if terms.get("bulk_modulus") is not None:
        k_h = terms["bulk_modulus"] * (act.A**2 + A_r**2) / terms["oil_volume"]
    m_p = terms.get("piston_mass") if k_h is not None else None
    c = 2.0 * terms.get("hydraulic_damping", 0.1) * math.sqrt((act.k_s + k_h) * m_p) if m_p else 0.0
    w_v = terms.get("valve_natural_frequency")
    z_v = terms.get("valve_damping", 0.7)
    rate = terms.get("control_rate")
    T = 2.0 * math.pi / rate if rate else None
    T_d = terms.get("control_delay")
    if T is None and T_d:
        T = T_d / 16.0  # a pure delay: a sampled command 16 times finer (its hold's lag, T_d/32, is noted)
    return A_r, k_h, m_p, c, w_v, z_v, T, T_d or 0.0


def run_full(act, t_end, command, motion, n_out, n_lanes):
    """Integrate ``n_lanes`` cases of the completed model; the interface of :func:`codesign.simulate._run`.

    Returns the sample times and, per lane, F_l, x_p and the integrated valve flow.
    """
    from .simulate import LAMINAR

    A_r, k_h, m_p, c, w_v, z_v, T, T_d = _terms(act)
    G, K_i, tau = act.G, act.K_i, act.tau_v
    n = n_lanes
    # state blocks: x_1, [x_v, v_v], piston ([x_p] | [f_h] | [x_p, v_p, f_h]), z, vol
    names = ["x1"] + (["xv", "vv"] if w_v else []) + (["xp"] if k_h is None else ["fh"] if not m_p
                                                      else ["xp", "vp", "fh"]) + ["z", "vol"]
    idx = {k: i for i, k in enumerate(names)}
    k_series = act.k_s * k_h / (act.k_s + k_h) if k_h is not None else None
    dt_motion = 1e-7 * t_end

    m = len(names)
    # Lane-major state (each lane's states together): the lanes are independent, so the Jacobian is
    # banded and LSODA estimates it with 2m − 1 evaluations instead of m·n.
    band = {"lband": m - 1, "uband": m - 1}

    def split(y):
        y = y.reshape(n, m)
        return {k: y[:, i] for k, i in idx.items()}

    def spring_force(st, t):
        x_l = motion(t)
        if "xp" in st:
            return act.k_s * (st["xp"] - x_l)
        return st["fh"]  # massless piston: the oil and the spring carry the same force

    def flow(x_v, f_h):
        area = np.where(x_v >= 0.0, act.A, A_r) if A_r != act.A else act.A
        drop = 1.0 - np.sign(x_v) * f_h / (act.P_s * area)
        # the square root, laminar (linear, continuous with it) below LAMINAR: drop/√max(|drop|, LAMINAR)
        root = drop / np.sqrt(np.maximum(np.abs(drop), LAMINAR))
        return act.Q_o * x_v * root, area

    def rhs(t, y, held):
        st = split(y)
        F = spring_force(st, t)
        e = command(t) - F
        raw = G * (e + K_i * st["z"])
        if held is None:
            u = np.clip(raw, -1.0, 1.0)
            back = u - raw
        else:
            u, back = held
        x_v = st["xv"] if w_v else st["x1"]
        f_h = st["fh"] if "fh" in st else F
        Q, area = flow(x_v, f_h)
        out = {"x1": (u - st["x1"]) / tau}
        if w_v:
            out["xv"] = st["vv"]
            out["vv"] = w_v**2 * (st["x1"] - st["xv"]) - 2.0 * z_v * w_v * st["vv"]
        if k_h is None:
            out["xp"] = Q / area
        elif not m_p:
            v_l = (motion(t + dt_motion) - motion(t - dt_motion)) / (2 * dt_motion)
            out["fh"] = k_series * (Q / area - v_l)
        else:
            out["xp"] = st["vp"]
            out["vp"] = (st["fh"] - F - c * st["vp"]) / m_p
            out["fh"] = k_h * (Q / area - st["vp"])
        # Back-calculation anti-windup, as the continuous model's.
        out["z"] = e + back / (G * K_i * tau)
        out["vol"] = Q
        dy = np.empty((n, m))
        for k, i in idx.items():
            dy[:, i] = out[k]
        return dy.ravel()

    def stiffness(st):
        """The fastest rate of the model at this state, 1/s (for the explicit steps)."""
        x_v = np.abs(st["xv"] if w_v else st["x1"])
        f_h = st["fh"] if "fh" in st else spring_force(st, 0.0)
        drop = np.maximum(np.abs(1.0 - np.sign(x_v) * f_h / act.stall), LAMINAR)
        k_stiff = act.k_s if k_h is None else (k_h if m_p else k_series)
        orifice = float(np.max(k_stiff * act.Q_o * (x_v + 1e-3) / (A_r**2 * act.P_s) / (2.0 * np.sqrt(drop))))
        fast = [1.0 / tau, orifice]
        if w_v:
            fast.append(w_v * (1.0 + z_v))
        if m_p:
            fast.append(math.sqrt((act.k_s + k_h) / m_p) + c / m_p)
        return max(fast)

    t_eval = np.linspace(0.0, t_end, n_out)
    scale = {"x1": 1e-8, "xv": 1e-8, "vv": 1e-8 * (w_v or 1.0), "xp": 1e-9 * act.stall / act.k_s,
             "vp": 1e-9 * act.stall / act.k_s * act.omega_o, "fh": 1e-9 * act.stall,
             "z": 1e-8 * act.stall * t_end, "vol": 1e-9 * act.stall / act.k_s * act.A}
    atol = np.tile([scale[k] for k in names], n)
    y = np.zeros(len(names) * n)
    if T is None:
        sol = solve_ivp(lambda t, y: rhs(t, y, None), (0.0, t_end), y, method="LSODA", t_eval=t_eval, rtol=1e-7, **band,
                        atol=atol, max_step=t_end / 200)
        if not sol.success:
            raise RuntimeError(f"the integrator failed: {sol.message}")
        Y = sol.y
    else:
        Y = np.empty((len(y), n_out))
        # Event times: samples k T; each command applied T_d later.
        pending = []  # (time applied, u, back)
        held = (np.zeros(n), np.zeros(n))
        t, k_next = 0.0, 0
        while t < t_end:
            t_sample = k_next * T
            if abs(t - t_sample) <= 1e-12 * max(1.0, t_end):
                st = split(y)
                F = spring_force(st, t)
                raw = G * (command(t) - F + K_i * st["z"])
                u = np.clip(raw, -1.0, 1.0)
                heapq.heappush(pending, (t + T_d, k_next, u, u - raw))
                k_next += 1
            while pending and pending[0][0] <= t + 1e-12 * max(1.0, t_end):
                _, _, u, back = heapq.heappop(pending)
                held = (u, back)
            t_next = min(k_next * T, pending[0][0] if pending else math.inf, t_end)
            last = t_next >= t_end
            sel = np.nonzero((t_eval >= t) & ((t_eval <= t_next) if last else (t_eval < t_next)))[0]
            f = lambda tt, yy: rhs(tt, yy, held)  # the held command of this interval
            n_sub = math.ceil((t_next - t) * stiffness(split(y)) / _RK4_REACH)
            ts = ys = None
            if n_sub <= _RK4_MAX_STEPS:
                ts, ys = _rk4(f, t, t_next, y, max(n_sub, 1))
                if not np.all(np.isfinite(ys[-1])):  # the state ran into a stiffer region: LSODA
                    ts = ys = None
            if ys is not None:
                # Classical RK4 within the stability reach of the fastest mode: a few evaluations per
                # interval where LSODA's restart at every sample would take dozens.
                if len(sel):
                    Y[:, sel] = np.array([np.interp(t_eval[sel], ts, ys[:, k]) for k in range(len(y))])
                y = ys[-1]
            else:  # near stall the orifice is stiff: LSODA
                sol = solve_ivp(f, (t, t_next), y, method="LSODA", rtol=1e-7, **band, atol=atol, dense_output=True)
                if not sol.success:
                    raise RuntimeError(f"the integrator failed: {sol.message}")
                if len(sel):
                    Y[:, sel] = sol.sol(t_eval[sel])
                y = sol.y[:, -1]
            t = t_next
    Y = Y.reshape(n, m, n_out)
    parts = {k: Y[:, i, :] for k, i in idx.items()}
    x_l = np.stack([np.broadcast_to(motion(ti), (n,)) for ti in t_eval], axis=1)
    if "xp" in parts:
        x_p = parts["xp"]
        F_l = act.k_s * (x_p - x_l)
    else:
        F_l = parts["fh"]
        x_p = x_l + F_l / act.k_s
    return t_eval, F_l, x_p, parts["vol"]

