"""Wall time of whole ``codesign`` processes on the shipped problems (prints figures; asserts nothing).

Usage: ``python benchmarks/solve_time.py [--runs N]``.  Each command runs as a
fresh process, as a user runs it, so imports and model building are counted.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def wall(args: list[str], runs: int) -> tuple[float, float, int]:
    times, code = [], 0
    for _ in range(runs):
        with tempfile.TemporaryDirectory() as tmp:
            start = time.perf_counter()
            proc = subprocess.run([sys.executable, "-m", "codesign", *args, "-o", tmp] if args[0] == "solve"
                                  else [sys.executable, "-m", "codesign", *args],
                                  capture_output=True, text=True, cwd=ROOT)
            times.append(time.perf_counter() - start)
            code = proc.returncode
    return statistics.median(times), max(times), code


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    args = parser.parse_args()
    rows = []
    for problem in sorted((ROOT / "problems").glob("*.yaml")):
        rel = str(problem.relative_to(ROOT))
        for command in (["analyze", rel], ["solve", rel]):
            median, worst, code = wall(command, args.runs)
            rows.append((" ".join(command), median, worst, code))
    width = max(len(r[0]) for r in rows)
    print(f"{'command':<{width}}  median s  worst s  exit   ({args.runs} runs, {sys.platform}, Python {sys.version.split()[0]})")
    for name, median, worst, code in rows:
        print(f"{name:<{width}}  {median:8.2f}  {worst:7.2f}  {code:4d}")


if __name__ == "__main__":
    main()
