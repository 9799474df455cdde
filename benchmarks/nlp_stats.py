"""Where a solve's first leximin stage spends its IPOPT time: per start, and per NLP function.

Usage: ``python benchmarks/nlp_stats.py [TASK ...]`` (default: the completed plant and the hopping
leg).  For each task it builds the solve's NLP (:class:`codesign.nlp.CoDesignNLP`), prints its size
(variables, rows per requirement, SX nodes and nonzeros of ``g``, its Jacobian and the Lagrangian's
Hessian, and each one's evaluation time), then runs the first leximin stage from every start of the
multi-start (:func:`codesign.optimize._starts`, as :class:`codesign.optimize._Stager` does) and prints,
per start: IPOPT's status, its runs (an iteration limit is continued once) and their iterations, the
level, CPU seconds, the CPU of the runs' function evaluations (``t_proc_nlp_*``, every run's) and of
the Hessian's among them, and IPOPT's own CPU per iteration: the rest, its linear algebra (MUMPS's
factorisation and back-solves of the KKT system, a fixed cost per call at this size) and bookkeeping.
Asserts nothing; CPU seconds (``process_time``), since the machine is shared.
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


class _Counting:
    """The solver, summing every run's iterations and evaluation times (``stats()`` is the last run's)."""

    def __init__(self, solver):
        self.solver, self.iters, self.evals, self.hess = solver, 0, 0.0, 0.0

    def __call__(self, **kwargs):
        out = self.solver(**kwargs)
        stats = self.solver.stats()
        self.iters += stats["iter_count"]
        self.evals += sum(v for key, v in stats.items() if key.startswith("t_proc_nlp"))
        self.hess += stats["t_proc_nlp_hess_l"]
        return out

    def __getattr__(self, name):
        return getattr(self.solver, name)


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
    total, iters, own = 0.0, 0, 0.0
    print("  start  status                           runs  iter   level      CPU s  evals s  (hess s)  own ms/iter")
    cold, capped = nlp.solver, nlp.hypercube_solver()
    try:
        for k, x0 in enumerate(starts):
            runs, nlp.solver = nlp.solves, _Counting(cold)
            nlp._warm_solver["hypercube"] = _Counting(capped)
            t0 = time.process_time()
            ok, status, x, *_ = nlp.run(x0, a, b, hypercube=k > 0)  # as the stager runs them
            cpu = time.process_time() - t0
            pair = (nlp.solver, nlp._warm_solver["hypercube"])  # a hypercube run continued goes cold
            count = type("Both", (), {f: sum(getattr(c, f) for c in pair) for f in ("iters", "evals", "hess")})
            total, iters, own = total + cpu, iters + count.iters, own + cpu - count.evals
            level = f"{x[nlp.n_free]:.6f}" if ok else "-"
            print(f"  {k:>5}  {status:<32} {nlp.solves - runs:>4} {count.iters:>5}  {level:>9}  {cpu:6.3f}  "
                  f"{count.evals:6.3f}  ({count.hess:5.3f})  {1e3 * (cpu - count.evals) / max(count.iters, 1):6.2f}")
    finally:
        nlp.solver, nlp._warm_solver["hypercube"] = cold, capped
    print(f"  first stage: {total:.2f} s CPU over {len(starts)} starts, {iters} iterations, "
          f"{1e3 * total / max(iters, 1):.2f} ms each, of which IPOPT's own {1e3 * own / max(iters, 1):.2f} ms")


def main(argv=None) -> int:
    for path in (argv or sys.argv[1:]) or TASKS:
        report(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
