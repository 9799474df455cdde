"""Where a solve's first leximin stage spends its IPOPT time: per start, and per NLP function.

Usage: ``python benchmarks/nlp_stats.py [TASK ...]`` (default: the completed plant and the hopping
leg).  For each task it builds the solve's NLP (:class:`codesign.nlp.CoDesignNLP`), prints its size
(variables, rows per requirement, SX nodes and nonzeros of ``g``, its Jacobian and the Lagrangian's
Hessian, and each one's evaluation time), then runs the first leximin stage from every start of the
multi-start (:func:`codesign.optimize._starts`, as :class:`codesign.optimize._Stager` does) and prints,
per start: IPOPT's status, iterations (of the last run: an iteration limit is continued once), the
level, CPU seconds, and the CPU of the last run's function evaluations (``t_proc_nlp_*``).  IPOPT's
own linear algebra and bookkeeping are the rest.  Asserts nothing; CPU seconds (``process_time``),
since the machine is shared.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from codesign import nlp as nlp_mod
from codesign import optimize
from codesign.sizing import size
from codesign.spec import load_problem

TASKS = ("problems/mit_leglab_full.yaml", "problems/hopping_leg.yaml")


def _function_table(nlp) -> None:
    rng = np.random.default_rng(0)
    x = rng.random(nlp.nx) * 0.5
    a, b = nlp.base_ab()
    p = nlp._params(a, b, np.zeros(nlp.n_req), 1.0)
    lam = rng.random(len(nlp.lbg))
    for name in ("nlp_g", "nlp_jac_g", "nlp_hess_l"):
        fn = nlp.solver.get_function(name)
        args = [x, p] + ([1.0, lam] if name == "nlp_hess_l" else [])
        t0 = time.process_time()
        for _ in range(100):
            fn(*args)
        ms = (time.process_time() - t0) * 10.0
        nnz = fn.nnz_out(fn.n_out() - 1)
        print(f"  {name:<11} {fn.n_nodes():>8} SX nodes  {nnz:>6} nonzeros  {ms:.3f} ms per evaluation")


def report(path: str) -> None:
    problem = load_problem(ROOT / path)
    sizing = size(problem)
    t0 = time.process_time()
    nlp = nlp_mod.CoDesignNLP(problem)
    print(f"{path}: {nlp.nx} variables, {len(nlp.lbg)} rows, built in {time.process_time() - t0:.2f} s CPU")
    print("  rows: " + ", ".join(f"{r.name} {r.stop - r.start}" for r in nlp.rows))
    _function_table(nlp)
    starts = optimize._starts(nlp, sizing)
    stager = optimize._Stager(nlp, dict(problem.weights), starts)
    a, b = stager.ab({}, tuple(dict(problem.weights)))
    total, iters = 0.0, 0
    print("  start  status                           runs  iter   level      CPU s  evals (last run) s")
    for k, x0 in enumerate(starts):
        runs = nlp.solves
        t0 = time.process_time()
        ok, status, x, *_ = nlp.run(x0, a, b)
        cpu = time.process_time() - t0
        stats = nlp.solver.stats()
        evals = sum(v for key, v in stats.items() if key.startswith("t_proc_nlp"))
        total += cpu
        iters += stats["iter_count"]
        level = f"{x[nlp.n_free]:.6f}" if ok else "-"
        print(f"  {k:>5}  {status:<32} {nlp.solves - runs:>4} {stats['iter_count']:>5}  {level:>9}  "
              f"{cpu:6.3f}  {evals:6.3f}")
    print(f"  first stage: {total:.2f} s CPU over {len(starts)} starts")


def main(argv=None) -> int:
    for path in (argv or sys.argv[1:]) or TASKS:
        report(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
