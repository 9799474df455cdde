"""Whole-process wall time and peak memory of every command, and where solve's time goes.

Usage: ``python benchmarks/commands.py [--runs N]``.  Prints figures; asserts nothing.  Each
command runs as a fresh process on the shipped example (imports and model building
included); peak memory is the child's maximum resident set size.  The breakdown times the
stages of ``solve`` with its report inside one process.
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
TASK = "problems/mit_leglab_prototype.yaml"

# Runs the command in a child and reports its own peak RSS (kB on Linux) on the last stderr line.
_WRAP = ("import resource, runpy, sys; sys.argv = ['codesign'] + sys.argv[1:]\n"
         "try:\n    runpy.run_module('codesign', run_name='__main__')\n"
         "except SystemExit:\n    pass\n"
         "print('maxrss', resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, file=sys.stderr)")

COMMANDS = [
    ["analyze", TASK],
    ["solve", TASK, "--no-report"],
    ["solve", TASK],
    ["pareto", TASK, "--points", "100"],
    ["simulate", TASK],
]


def measure(args, runs):
    times, rss = [], []
    for _ in range(runs):
        with tempfile.TemporaryDirectory() as tmp:
            writes = args[0] in ("solve", "pareto", "simulate")
            start = time.perf_counter()
            proc = subprocess.run([sys.executable, "-c", _WRAP, *args, *(["-o", tmp] if writes else [])],
                                  capture_output=True, text=True, cwd=ROOT)
            times.append(time.perf_counter() - start)
            rss.append(int(proc.stderr.strip().splitlines()[-1].split()[1]) / 1024)
    return statistics.median(times), max(times), max(rss)


def breakdown():
    t0 = time.perf_counter()
    import codesign  # noqa: F401
    from codesign import load_problem, prepare, write_report
    from codesign.optimize import CoDesignNLP, solve
    from codesign.review import fronts
    from codesign.sizing import size

    t1 = time.perf_counter()
    problem = load_problem(ROOT / TASK)
    t2 = time.perf_counter()
    size(problem)
    t3 = time.perf_counter()
    CoDesignNLP(problem)
    t4 = time.perf_counter()
    solution = solve(problem)
    t5 = time.perf_counter()
    front, context = fronts(solution)
    t6 = time.perf_counter()
    review = prepare(solution, front, context)
    t7 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        write_report(review, Path(tmp) / "r")
    t8 = time.perf_counter()
    return [("import codesign (casadi, numpy, pydantic)", t1 - t0), ("load the task (pint)", t2 - t1),
            ("GP sizing (cvxpy import and solves)", t3 - t2), ("build the NLP (CasADi SX, IPOPT)", t4 - t3),
            ("solve: GP + NLP build + leximin stages", t5 - t4), ("the two Pareto fronts", t6 - t5),
            ("review (spring window NLP, curves)", t7 - t6), ("report (matplotlib, SVG, files)", t8 - t7)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    args = parser.parse_args()
    print(f"whole processes, median of {args.runs} ({sys.platform}, Python {sys.version.split()[0]})")
    print(f"{'command':<52} {'median s':>8} {'worst s':>8} {'peak MB':>8}")
    for cmd in COMMANDS:
        median, worst, mb = measure(cmd, args.runs)
        print(f"{'codesign ' + ' '.join(cmd):<52} {median:8.2f} {worst:8.2f} {mb:8.0f}")
    print("\nwhere solve's time goes (one process; the first cvxpy use includes its import):")
    for name, t in breakdown():
        print(f"  {name:<46} {t:6.2f} s")


if __name__ == "__main__":
    main()
