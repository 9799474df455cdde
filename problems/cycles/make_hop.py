"""Write hop.csv: one hop of a spring–mass hopper, the cycle of problems/hopping_leg.yaml.

The hopper: a body of mass ``m`` on one leg of stiffness ``k_l``, hopping in
place to an apex ``h`` above touchdown.  A spring–mass stance lasts half the
leg's period, ``t_st = π √(m/k_l)``, and its force is a half sine; here the
foot is compliant, so the force rises and falls smoothly as
``F = F_pk sin²(π τ/t_st)`` over the same stance (a half sine's kinks at
touchdown and liftoff would ring in the spectral derivatives).  The body obeys
``m ÿ = F − m g``: it touches down at ``v = √(2 g h)``, and lifts off at the
same speed when ``F_pk = 2 m (2 v + g t_st)/t_st`` (the stance impulse); it then
flies for ``2 v/g``.  In flight the foot rises ``c sin⁴(π τ/t_fl)`` above the
ground (``c``: foot clearance) and comes down to touch at the body's speed.

Columns: time (ms), leg force on the body (N), leg length from its length at
touchdown (mm; negative is compressed).  With ``x`` the leg length the cycle
reads ``F ≈ F_0 − k_l x`` in stance: a series spring near ``k_l`` holds the
piston nearly still while the body bounces, and the flight's leg motion is what
the piston must still make.

Run ``python make_hop.py`` (options ``--mass --stiffness --height --clearance
--samples``) next to the file; it overwrites hop.csv.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

G = 9.81  # m/s²


def hop(m: float, k_l: float, h: float, clearance: float, samples: int):
    """Time (s), force (N) and leg length (m) of one hop, ``samples + 1`` rows (the last closes it)."""
    v = math.sqrt(2.0 * G * h)
    t_st = math.pi * math.sqrt(m / k_l)
    t_fl = 2.0 * v / G
    F_pk = 2.0 * m * (2.0 * v + G * t_st) / t_st
    period = t_st + t_fl
    t = np.linspace(0.0, period, samples + 1)
    F, x = np.zeros_like(t), np.zeros_like(t)
    st = t <= t_st
    tau = t[st]
    F[st] = F_pk * np.sin(math.pi * tau / t_st) ** 2
    # y = ∫∫ (F/m − g), from y = 0, ẏ = −v at touchdown.
    x[st] = (-v * tau - 0.5 * G * tau**2
             + F_pk / m * (tau**2 / 4.0 + t_st**2 * (np.cos(2.0 * math.pi * tau / t_st) - 1.0) / (8.0 * math.pi**2)))
    tau = t[~st] - t_st
    body = v * tau - 0.5 * G * tau**2
    x[~st] = body - clearance * np.sin(math.pi * tau / t_fl) ** 4
    x[-1], F[-1] = x[0], F[0]  # the closing row is the next touchdown
    return t, F, x, dict(v=v, t_st=t_st, t_fl=t_fl, F_pk=F_pk, period=period)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mass", type=float, default=20.0, help="body mass, kg (default 20)")
    ap.add_argument("--stiffness", type=float, default=20e3, help="leg stiffness k_l, N/m (default 20e3)")
    ap.add_argument("--height", type=float, default=0.05, help="hop height, apex above touchdown, m (default 0.05)")
    ap.add_argument("--clearance", type=float, default=0.02, help="foot clearance in flight, m (default 0.02)")
    ap.add_argument("--samples", type=int, default=128, help="samples per hop (default 128)")
    ap.add_argument("-o", "--output", default=str(Path(__file__).with_name("hop.csv")))
    args = ap.parse_args()
    t, F, x, info = hop(args.mass, args.stiffness, args.height, args.clearance, args.samples)
    with open(args.output, "w", encoding="utf-8") as fh:
        fh.write(f"# one hop of a spring-mass hopper, written by make_hop.py:\n"
                 f"# body mass {args.mass:g} kg, leg stiffness {args.stiffness:g} N/m, hop height {args.height:g} m,"
                 f" foot clearance {args.clearance:g} m;\n"
                 f"# touchdown speed {info['v']:.4g} m/s, stance {info['t_st'] * 1e3:.4g} ms, flight "
                 f"{info['t_fl'] * 1e3:.4g} ms, peak force {info['F_pk']:.5g} N\n"
                 f"# periodic: true\n"
                 f"time [ms], force [N], position [mm]\n")
        for tk, Fk, xk in zip(t, F, x):
            fh.write(f"{tk * 1e3:.10g}, {Fk:.10g}, {xk * 1e3:.10g}\n")
    print(f"wrote {args.output}: {args.samples} samples, period {info['period'] * 1e3:.4g} ms, "
          f"peak force {info['F_pk']:.5g} N")


if __name__ == "__main__":
    main()
