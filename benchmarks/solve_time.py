"""Wall time of whole ``codesign`` processes on the shipped problems (prints figures; asserts nothing).

Usage: ``python benchmarks/solve_time.py [--runs N] [--problem PATH]``.  Each command runs as a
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
            writes = args[0] in ("solve", "pareto", "simulate")
            proc = subprocess.run([sys.executable, "-m", "codesign", *args, *(["-o", tmp] if writes else [])],
                                  check=False, capture_output=True, text=True, cwd=ROOT)
            times.append(time.perf_counter() - start)
            code = proc.returncode
    return statistics.median(times), max(times), code


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--problem", action="append", help="task files (default: every shipped one)")
    args = parser.parse_args()
    rows = []
    problems = [Path(p).resolve() for p in args.problem] if args.problem else sorted((ROOT / "problems").glob("*.yaml"))
    for problem in problems:
        rel = str(problem.relative_to(ROOT))
        for command in (["analyze", rel], ["solve", rel, "--no-report"], ["solve", rel], ["pareto", rel],
                        ["simulate", rel]):
            median, worst, code = wall(command, args.runs)
            rows.append((" ".join(command), median, worst, code))
    width = max(len(r[0]) for r in rows)
    print(f"{'command':<{width}}  median s  worst s  exit   ({args.runs} runs, {sys.platform}, Python {sys.version.split()[0]})")
    for name, median, worst, code in rows:
        print(f"{name:<{width}}  {median:8.2f}  {worst:7.2f}  {code:4d}")


if __name__ == "__main__":
    main()
