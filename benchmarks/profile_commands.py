"""Where the time of ``codesign solve`` (with its report) and ``codesign pareto --points 100`` goes (cProfile).

Usage: ``python benchmarks/profile_commands.py [--task FILE] [--keep DIR]``.  Prints one table per
command; asserts nothing.  Each command runs twice as a fresh process: once plain (the wall
time a user sees) and once under ``python -m cProfile`` (the breakdown).  Figures are
cumulative times of the profiled run — they overlap (an import inside the GP counts in both)
and cProfile inflates Python-heavy parts (imports, matplotlib) more than compiled ones (IPOPT),
so read them as shares, beside the plain wall time.  ``--keep DIR`` keeps the ``.prof`` files
(for ``python -m pstats`` or snakeviz).
"""

from __future__ import annotations

import argparse
import os
import pstats
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TASK = "problems/mit_leglab_prototype.yaml"

# (label, file suffix, function name); the first match wins.  Cumulative time and calls.
ROWS = [
    ("all imports", "<frozen importlib._bootstrap>", "_find_and_load"),
    ("  import cvxpy", "cvxpy/__init__.py", "<module>"),
    ("    of which scipy.stats (cvxpy.atoms.quantum_rel_entr)", "scipy/stats/__init__.py", "<module>"),
    ("  import matplotlib", "matplotlib/__init__.py", "<module>"),
    ("  import matplotlib.pyplot", "matplotlib/pyplot.py", "<module>"),
    ("  import pint", "pint/__init__.py", "<module>"),
    ("    of which dask (pint.compat probes it)", "dask/__init__.py", "<module>"),
    ("  import pydantic", "pydantic/__init__.py", "<module>"),
    ("  import casadi", "casadi/__init__.py", "<module>"),
    ("  import scipy.integrate", "scipy/integrate/__init__.py", "<module>"),
    ("load the task (YAML, pint registry, pydantic)", "codesign/spec.py", "load_problem"),
    ("  pint registry", "codesign/units.py", "_registry"),
    ("GP sizing (size, incl. the cvxpy import on first use)", "codesign/sizing.py", "size"),
    ("  cvxpy solves", "codesign/sizing.py", "_solve"),
    ("NLP builds (CoDesignNLP)", "codesign/nlp.py", "__init__"),
    ("NLP solves (CoDesignNLP.run)", "codesign/nlp.py", "run"),
    ("  CasADi Function calls (IPOPT and the model)", "~", "<built-in method casadi._casadi.Function_call>"),
    ("  refine / dense check", "codesign/nlp.py", "refine"),
    ("exact analyses (metrics.evaluate)", "codesign/metrics.py", "evaluate"),
    ("solve (GP + NLP + leximin)", "codesign/optimize.py", "solve"),
    ("Pareto fronts (pareto_front)", "codesign/pareto.py", "pareto_front"),
    ("review: fronts", "codesign/review.py", "fronts"),
    ("review: prepare (spring window, curves)", "codesign/review.py", "prepare"),
    ("write the report", "codesign/report/__init__.py", "write_report"),
    ("write the front (pareto.csv/json/png)", "codesign/report/__init__.py", "write_pareto"),
    ("catalog search (choose_parts)", "codesign/catalog.py", "choose_parts"),
    ("  figures rendered (canvas.render: each format drawn once)", "codesign/report/canvas.py", "render"),
]


def _env():
    return {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}


def _run(cmd):
    load = os.getloadavg()[0]
    start = time.perf_counter()
    proc = subprocess.run(cmd, check=False, capture_output=True, text=True, cwd=ROOT, env=_env())
    wall = time.perf_counter() - start
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)}: exit {proc.returncode}\n{proc.stderr[-2000:]}")
    return wall, (load + os.getloadavg()[0]) / 2


def profile(args, keep: Path, name: str):
    with tempfile.TemporaryDirectory() as tmp:
        plain, load = _run([sys.executable, "-m", "codesign", *args, "-o", str(Path(tmp) / "a")])
        prof = keep / f"{name}.prof"
        profiled, _ = _run([sys.executable, "-m", "cProfile", "-o", str(prof), "-m", "codesign", *args,
                            "-o", str(Path(tmp) / "b")])
    stats = pstats.Stats(str(prof)).stats
    rows = []
    for label, suffix, func in ROWS:
        best = None
        for (file, _line, fn), (_cc, nc, _tt, ct, _callers) in stats.items():
            if fn == func and file.endswith(suffix) and (best is None or ct > best[1]):
                best = (nc, ct)
        rows.append((label, best))
    total = max(ct for (_f, _l, fn), (_cc, _nc, _tt, ct, _c) in stats.items() if fn == "<module>")
    return plain, load, profiled, total, rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default=TASK)
    parser.add_argument("--keep", type=Path, help="keep the .prof files in this folder")
    parser.add_argument("--command", action="append", metavar="ARGS",
                        help="profile this command line instead, e.g. 'solve problems/X.yaml --no-report' (repeatable)")
    args = parser.parse_args()
    print(f"{sys.platform}, Python {sys.version.split()[0]}, {os.cpu_count()} cores, "
          f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    with tempfile.TemporaryDirectory() as tmp:
        keep = args.keep or Path(tmp)
        keep.mkdir(parents=True, exist_ok=True)
        cmds = [c.split() for c in args.command] if args.command else [["solve", args.task],
                                                                     ["pareto", args.task, "--points", "100"]]
        for k, cmd in enumerate(cmds):
            plain, load, profiled, total, rows = profile(cmd, keep, f"{k}_{cmd[0]}")
            print(f"\n`codesign {' '.join(cmd)}`: {plain:.2f} s plain (load {load:.2f}), "
                  f"{profiled:.2f} s under cProfile ({total:.2f} s profiled)\n")
            print("| where | calls | cumulative s | share of profiled |")
            print("|---|---|---|---|")
            for label, best in rows:
                if best is None:
                    continue
                nc, ct = best
                print(f"| {label.strip() if not label.startswith(' ') else '↳ ' + label.strip()} | {nc} "
                      f"| {ct:.2f} | {100 * ct / total:.0f} % |")


if __name__ == "__main__":
    main()
