"""Speed-up of ``codesign sweep`` with workers (prints figures; asserts nothing).

Usage: ``python benchmarks/sweep_scaling.py [--workers 1 2] [--points 50]``: a sweep of the shipped
example over impedance ceiling × valve bandwidth, each time into a fresh folder (nothing resumed),
as a whole process.  Needs the distributed extra.
"""

from __future__ import annotations

import argparse
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--points", type=int, default=50)
    args = parser.parse_args()
    a = max(2, round(math.sqrt(args.points * 2)))  # a × b ≈ points
    b = max(1, round(args.points / a))
    vary = ["--vary", f"requirements.impedance.max=5 kN/m:20 kN/m:{a}",
            "--vary", f"design.valve_bandwidth=80 Hz:150 Hz:{b}"]
    rows = []
    for n in args.workers:
        with tempfile.TemporaryDirectory() as tmp:
            start = time.perf_counter()
            proc = subprocess.run([sys.executable, "-m", "codesign", "sweep", "problems/mit_leglab_prototype.yaml",
                                   *vary, "--workers", str(n), "-o", tmp], cwd=ROOT, check=False, capture_output=True, text=True)
            rows.append((n, time.perf_counter() - start, proc.returncode))
    base = rows[0][1]
    print(f"sweep of {a} × {b} = {a * b} points (impedance ceiling × valve bandwidth), {sys.platform}, "
          f"{__import__('os').cpu_count()} cores")
    print("workers  wall s  speed-up  exit")
    for n, t, code in rows:
        print(f"{n:7d}  {t:6.1f}  {base / t:8.2f}  {code:4d}")


if __name__ == "__main__":
    main()
