"""Time a robust (worst-case) solve of the completed-plant task (issue 14).

``problems/mit_leglab_full.yaml`` with tolerances on the terms of the completed plant: the oil's
bulk modulus and volume, the valve's second-order frequency and the loop's delay.  Prints the wall
time of the nominal solve and of the robust one, the scenarios imposed, the cutting-plane rounds'
outcome and the worst-case margins; checks the result on the box (every vertex and
``--samples`` interior points).

    PYTHONPATH=. python benchmarks/robust_full.py [--samples 2000]

Measured on 2026-12-14 (2 cores shared, load 6–7), ``--samples 16``: nominal solve 57 s, robust solve
731 s, 5 scenarios, converged; worst-case yield 100 % against 7 % for the nominal-optimal design (100
fresh samples).  Each completed-plant analysis costs about a second per cylinder direction (the loop
shape's root finding in ``codesign.loopshape``), so the dense check's default 2000 samples would take
over an hour per cutting-plane round: not a test.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import yaml

from codesign import robust
from codesign.optimize import solve
from codesign.spec import parse_problem

ROOT = Path(__file__).resolve().parents[1]
TASK = ROOT / "problems" / "mit_leglab_full.yaml"
TOLERANCES = {
    # effective modulus: entrained air and hose compliance lower it, new oil at pressure raises it a little
    "bulk_modulus": {"minus": "30 %", "plus": "10 %"},
    # the manifold's passages and the piston's position change the trapped volume
    "oil_volume": "15 %",
    # servo-valve data sheets give the pole pair as "typical"; it moves with supply pressure and amplitude
    "valve_natural_frequency": {"minus": "20 %", "plus": "10 %"},
    # computation and I/O jitter: never faster than measured, up to half again slower
    "control_delay": {"minus": "0 %", "plus": "50 %"},
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=robust.CHECK_SAMPLES)
    args = ap.parse_args()
    data = yaml.safe_load(TASK.read_text())
    data["tolerances"] = TOLERANCES
    data["robust"] = {"method": "worst_case", "samples": max(args.samples, 100)}  # the final report's fresh samples
    problem = parse_problem(data, str(TASK))
    t0 = time.perf_counter()
    nominal = solve(problem)
    t1 = time.perf_counter()
    print(f"nominal solve: {t1 - t0:.1f} s, {nominal.status}")
    robust.CHECK_SAMPLES = args.samples
    sol = robust.solve(problem)
    t2 = time.perf_counter()
    print(f"robust solve: {t2 - t1:.1f} s, {sol.status}")
    if sol.robust is not None:
        print(f"scenarios imposed: {sol.robust.scenarios}, converged: {sol.robust.converged}")
        print("\n".join(sol.robust.lines()))


if __name__ == "__main__":
    main()
