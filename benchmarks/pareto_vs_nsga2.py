"""Our ε-constraint front against pymoo's NSGA-II and random sampling (prints a table; asserts nothing).

Usage: ``python benchmarks/pareto_vs_nsga2.py [--quick]`` (bench extra: pymoo).  All methods
face the same problem: the shipped example's free parameters (in log coordinates scaled to
[0, 1]), the objectives max ω_o and min impedance peak, and every requirement as a
constraint, evaluated by :mod:`codesign.metrics`.  For each: wall time, evaluations,
hypervolume (in y = ±ln metric, from our front's reference point) and the gap in ln ω_o to
our front at equal impedance (median and worst over the method's non-dominated feasible
points inside our front's span).  Writes ``benchmarks/results/pareto_vs_nsga2.md``.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
TASK = ROOT / "problems" / "mit_leglab_prototype.yaml"


class _Evaluator:
    def __init__(self, problem):
        from codesign.metrics import Design, evaluate

        self.problem, self.evaluate, self.Design = problem, evaluate, Design
        self.free = [p for p in problem.parameters if not p.fixed]
        self.fixed = {p.name: p.value for p in problem.parameters if p.fixed}
        self.lo = np.array([math.log(p.lower) for p in self.free])
        self.hi = np.array([math.log(p.upper) for p in self.free])
        self.count = 0

    def __call__(self, u):
        values = dict(self.fixed)
        values.update({p.name: math.exp(v) for p, v in zip(self.free, self.lo + np.asarray(u) * (self.hi - self.lo))})
        a = self.evaluate(self.problem, self.Design.from_mapping(values))
        self.count += 1
        f = np.array([-math.log(a.metrics["omega_o"]), math.log(a.metrics["impedance_peak"])])
        g = []
        for m in a.requirements.values():
            g.append(-math.log(m.margin) if m.margin is not None and m.margin > 0 else 50.0)
        return f, np.array(g)


def _our_front(points: int):
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "codesign", "pareto", str(TASK), "--points", str(points),
                               "-o", tmp], capture_output=True, text=True, cwd=ROOT)
        wall = time.perf_counter() - start
        if proc.returncode != 0:
            raise SystemExit(proc.stderr)
        meta = json.loads((Path(tmp) / "pareto.json").read_text())
        with open(Path(tmp) / "pareto.csv") as fh:
            rows = list(csv.DictReader(fh))
    y = np.array([[math.log(float(r["omega_o"])), -math.log(float(r["impedance_peak"]))] for r in rows])
    return wall, meta, y


def _score(y, ours, reference):
    from codesign.pareto import hypervolume, nondominated

    if len(y) == 0:
        return 0.0, math.nan, math.nan
    y = y[nondominated(y)]
    hv = hypervolume(y, reference)
    order = np.argsort(-ours[:, 1])  # by ln Z ascending
    z_ours, w_ours = -ours[order, 1], ours[order, 0]
    gaps = []
    for w, nz in y:
        z = -nz
        if z_ours[0] <= z <= z_ours[-1]:
            gaps.append(np.interp(z, z_ours, w_ours) - w)
    gaps = np.array(gaps)
    return hv, (float(np.median(gaps)) if len(gaps) else math.nan), (float(np.max(gaps)) if len(gaps) else math.nan)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a reduced run in under a minute")
    args = parser.parse_args()
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.core.problem import Problem as PymooProblem
    from pymoo.optimize import minimize

    from codesign import load_problem

    problem = load_problem(TASK)
    points = 30 if args.quick else 100
    gens = [20, 50] if args.quick else [100, 400, 1000]
    pop = 50 if args.quick else 100
    wall, meta, ours = _our_front(points)
    reference = meta["reference"]
    rows = [("ε-constraint (codesign pareto, whole process)", wall, meta["solves"], *_score(ours, ours, reference)[:1],
             0.0, 0.0)]

    class Bench(PymooProblem):
        def __init__(self, ev):
            self.ev = ev
            super().__init__(n_var=len(ev.free), n_obj=2, n_ieq_constr=len(problem.requirements), xl=0.0, xu=1.0)

        def _evaluate(self, X, out, *a, **k):
            res = [self.ev(x) for x in X]
            out["F"] = np.array([r[0] for r in res])
            out["G"] = np.array([r[1] for r in res])

    for g in gens:
        ev = _Evaluator(problem)
        start = time.perf_counter()
        res = minimize(Bench(ev), NSGA2(pop_size=pop), ("n_gen", g), seed=1, verbose=False)
        t = time.perf_counter() - start
        y = np.empty((0, 2))
        if res.F is not None:
            F = np.atleast_2d(res.F)
            G = np.atleast_2d(res.G) if res.G is not None else np.zeros((len(F), 1))
            F = F[np.all(G <= 0, axis=1)]
            y = np.column_stack([-F[:, 0], -F[:, 1]])
        rows.append((f"NSGA-II, population {pop}, {g} generations", t, ev.count, *_score(y, ours, reference)))
    budget = pop * gens[len(gens) // 2]
    ev = _Evaluator(problem)
    rng = np.random.default_rng(1)
    start = time.perf_counter()
    feas = []
    for u in rng.uniform(0, 1, (budget, len(ev.free))):
        f, g = ev(u)
        if np.all(g <= 0):
            feas.append([-f[0], -f[1]])
    t = time.perf_counter() - start
    rows.append((f"random sampling, {budget} designs", t, ev.count, *_score(np.array(feas).reshape(-1, 2), ours,
                                                                            reference)))
    lines = ["| method | wall s | evaluations | hypervolume | gap median (%) | gap worst (%) |",
             "|---|---|---|---|---|---|"]
    for name, t, n, hv, med, worst in rows:
        lines.append(f"| {name} | {t:.2f} | {n} | {hv:.4f} | {100 * med:.3f} | {100 * worst:.3f} |")
    head = (f"Pareto front of the shipped example (max ω_o, min impedance peak; every requirement a constraint).\n"
            f"Hypervolume in y = (ln ω_o, −ln Z) from the reference point ({reference[0]:.4f}, {reference[1]:.4f}); "
            f"gap = our ln ω_o minus the method's, at equal impedance (positive: the method falls short). "
            f"Evaluations: model evaluations, or for the ε-constraint row NLP solves. "
            f"{'Quick run. ' if args.quick else ''}Machine: {sys.platform}, Python {sys.version.split()[0]}.\n")
    text = head + "\n" + "\n".join(lines) + "\n"
    print(text)
    if not args.quick:
        out = ROOT / "benchmarks" / "results"
        out.mkdir(exist_ok=True)
        (out / "pareto_vs_nsga2.md").write_text("# Our front against NSGA-II\n\n" + text + "\nRegenerate with "
                                                "`python benchmarks/pareto_vs_nsga2.py`.\n")


if __name__ == "__main__":
    main()
