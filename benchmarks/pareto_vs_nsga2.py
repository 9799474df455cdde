"""Our ε-constraint front against pymoo's NSGA-II and random sampling, whole process against whole process.

Usage: ``python benchmarks/pareto_vs_nsga2.py [--repeats 5] [--quick] [--task FILE]`` (bench extra:
pymoo).  Prints a table, asserts nothing; a full run writes
``benchmarks/results/pareto_vs_nsga2.md`` (another task's: ``pareto_vs_nsga2_<stem>.md``; scored here
are fronts of ω_o and the impedance peak without tolerances, the paper's prototype and the completed
plant ``problems/mit_leglab_full.yaml``, whose NSGA-II models the completed loop, see ``_nsga2_run.py``).

Both sides run as fresh processes in the same run, interleaved (ours, ours in one process, then each NSGA-II
budget, repeat after repeat) so that the load of a shared machine falls on both alike; the
table gives the median wall time, its range and the 1-minute load average around the runs.

* ours: ``python -m codesign pareto TASK --points 100 -o DIR`` (parsing, the NLP's
  feasibility phase — the GP only should it fail —, NLP build and solves, analysis, files and
  figure: the whole command).  The command forks two children (matplotlib's import and the
  figure, :mod:`codesign.report.painter`; the front's later ends, :mod:`codesign.pareto_ends`)
  and waits for both, so their CPU time is in its CPU column; with a free core they are off
  its wall time.  The command forks them only with a core free (the load average); here it is
  made to (``CODESIGN_FORK=1``), and its one-process route (``CODESIGN_FORK=0``, the same files)
  is timed beside it;
* NSGA-II: ``python benchmarks/_nsga2_run.py`` — pymoo's ``Problem`` with ``_evaluate(X, out)``
  on whole populations, the model vectorised in numpy (exact metrics: batched polynomial
  roots of eqs 13–14's magnitudes; the completed plant's loop sampled on a grid and polished),
  every requirement a constraint (checked against codesign's analysis first), given the task's numbers
  in SI so that it imports numpy and pymoo only.  Each repeat uses a new seed.
* random sampling: the same vectorised model on uniform samples of the same unit cube.

Scoring is independent of both solvers' own bookkeeping: every NSGA-II / random point is
re-analysed one by one with :func:`codesign.metrics.evaluate` (points found infeasible
there are counted and dropped), then the non-dominated set's hypervolume in
``y = (ln ω_o, −ln Z)`` from our front's reference point, and the gap in ln ω_o to our
front at equal impedance (interpolated in ln Z between our points; median and worst over
the method's points inside our front's span; positive: the method falls short).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
TASK = ROOT / "problems" / "mit_leglab_prototype.yaml"
RUNNER = ROOT / "benchmarks" / "_nsga2_run.py"


def task_numbers(problem) -> dict:
    """What the NSGA-II process needs, in SI: free bounds, fixed values, requirements, the pareto
    objectives as ``[metric, sense]``, and where the task has them its tolerances and its cycle's samples."""
    from codesign.pareto import OBJECTIVES

    power, impedance, passive = (problem.requirement(n) for n in ("power", "impedance", "passive"))
    numbers = {
        "free": [{"name": p.name, "lower": p.lower, "upper": p.upper} for p in problem.parameters if not p.fixed],
        "fixed": {p.name: p.value for p in problem.parameters if p.fixed},
        "requirements": [{"name": r.name, "metric": r.metric, "sense": r.sense, "required": r.required,
                          "dimension": r.dimension} for r in problem.requirements],
        "point_force": power.point_force if power else 0.0,
        "band": impedance.band if impedance else None,
        "passive_band": passive.band if passive else None,
        "objectives": [list(OBJECTIVES[o][:2]) for o in (problem.pareto_objectives or
                                                          ("large_force_bandwidth", "impedance"))],
    }
    if problem.tolerances:
        numbers["tolerances"] = [{"name": t.name, "relative": t.relative, "lower": t.lower, "upper": t.upper}
                                 for t in problem.tolerances]
    if problem.duty_cycle is not None:
        c = problem.duty_cycle
        numbers["duty"] = {"time": c.time.tolist(), "force": c.force.tolist(), "position": c.position.tolist()}
    return numbers


def load_runner():
    """The NSGA-II process's module (``_nsga2_run.py``), loaded here to check its model."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("_nsga2_run", RUNNER)
    runner = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(runner)
    return runner


def check_model(problem, numbers: dict, n: int = 200, runner=None) -> float:
    """Stop unless the vectorised model agrees with codesign's own analysis on this task; return the
    largest difference in a constraint (``ln`` of a margin) over ``n`` random designs.

    The NSGA-II process models the first wave's plant (eqs 7, 11–14), the completed plant (a single
    rod's two directions, the oil column, the valve's second-order stage, the digital PI's hold and
    delay), a periodic duty cycle and worst-case tolerances.  A task with another feature (a yield
    target, a nonlinear spring) has other metrics, and a baseline on the wrong model would be no
    baseline.  Compared: every constraint NSGA-II sees, ``−ln`` of each requirement's margin (its worst
    over the directions, and over the tolerance box's vertices by :func:`codesign.robust.margins_at`),
    with :func:`codesign.metrics.evaluate`'s, to 1e-6 (the first wave's exact roots) or, on the completed
    plant's sampled loop, to 2e-3 where its closed loop is stable and the margin within a factor e of
    its bound (beyond it, the side of the bound: a lightly damped peak of 20 dB is sampled short, as
    it is by any grid); the verdict, feasible or not, on every design; and each objective where the
    task has no tolerances.
    """
    from codesign.metrics import Design, evaluate
    from codesign.pareto import OBJECTIVES

    runner = runner if runner is not None else load_runner()
    known = {"spring_rate", "piston_area", "supply_pressure", "valve_rated_flow", "valve_time_constant", "kappa",
             "I", "sensor_resolution", *runner.PLANT_KEYS}
    bad = [p.name for p in problem.parameters if p.name not in known]
    if problem.spring:
        bad.append("a spring profile")
    if problem.tolerances and (problem.robust is None or problem.robust.method != "worst_case"):
        bad.append("a yield target")
    if problem.duty_cycle is not None and not problem.duty_cycle.periodic:
        bad.append("a cycle that is not periodic")
    full = any(p.name in runner.PLANT_KEYS for p in problem.parameters)
    if full and problem.duty_cycle is not None:
        bad.append("a duty cycle on the completed plant")
    tol = 2e-3 if full else 1e-6
    worst_seen = 0.0
    if not bad:
        from codesign.robust import box_points, margins_at

        ev = runner.Evaluator(numbers)
        U = np.random.default_rng(0).uniform(0.0, 1.0, (n, len(ev.names)))
        values = ev.values(U)
        F, G = ev(U)
        vertices = box_points(problem, samples=0) if problem.tolerances else None
        for i in range(n):
            d = {**numbers["fixed"], **{k: values[k][i] for k in ev.names}}
            a = evaluate(problem, Design.from_mapping(d))
            if vertices is not None:
                worst = np.min(margins_at(problem, d, vertices), axis=0)
            else:
                worst = np.array([m.margin if m.margin is not None else 0.0 for m in a.requirements.values()])
            if bool(np.all(G[i] <= 0.0)) != (bool(np.all(worst >= 1.0)) if vertices is not None else a.feasible):
                bad.append("the verdict feasible or not")
            if full and not a.metrics["stable"]:
                continue  # a closed loop that is not stable: its sharp peaks, beyond the grid's reach, only say how far
            for j, r in enumerate(numbers["requirements"]):
                want = min(-math.log(worst[j]), runner.INFEASIBLE) if worst[j] > 0.0 else runner.INFEASIBLE
                if math.isinf(want) or math.isinf(G[i, j]):
                    if want != G[i, j]:
                        bad.append(r["name"])
                    continue
                if full and abs(want) > 1.0:  # a factor e from the bound: sampled, only its side is compared
                    if np.sign(G[i, j]) != np.sign(want):
                        bad.append(r["name"])
                    continue
                worst_seen = max(worst_seen, abs(G[i, j] - want))
                if not math.isclose(G[i, j], want, rel_tol=tol, abs_tol=tol):
                    bad.append(r["name"] + (" (worst case)" if vertices is not None else ""))
            if vertices is None:
                for k, obj in enumerate(problem.pareto_objectives or ("large_force_bandwidth", "impedance")):
                    key, sense = OBJECTIVES[obj][:2]
                    got = a.metrics[key]
                    if key == "omega_o" and a.metrics.get("omega_o_retract") is not None:
                        got = min(got, a.metrics["omega_o_retract"])  # the worse direction's
                    want = -math.log(got) if sense == "max" else math.log(got)
                    if not math.isclose(F[i, k], want, rel_tol=tol, abs_tol=tol):
                        bad.append(f"objective {obj}")
    if bad:
        raise SystemExit(f"{problem.source}: the vectorised NSGA-II model does not cover this task "
                         f"({', '.join(sorted(set(bad)))}); no fair baseline here")
    return worst_seen


def _env():
    return {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}


def _cpu():
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def timed(cmd, **env):
    """(wall s, CPU s, load) of one whole process: CPU = user + system of it and the children it waited for.

    On a shared machine the wall time grows with the others' load; the CPU time much less so.
    """
    load, cpu = os.getloadavg()[0], _cpu()
    start = time.perf_counter()
    proc = subprocess.run(cmd, check=False, capture_output=True, text=True, cwd=ROOT, env={**_env(), **env})
    wall = time.perf_counter() - start
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(map(str, cmd))}: exit {proc.returncode}\n{proc.stderr[-3000:]}")
    return wall, _cpu() - cpu, (load + os.getloadavg()[0]) / 2


def compiled() -> None:
    """Compile the package's modules to bytecode where stale, as ``pip install`` does for an installed
    package (and the test suite does, tests/conftest.py): with ``PYTHONDONTWRITEBYTECODE`` set, as this
    machine's shell sets it, a checkout is otherwise compiled again by every run, about 0.3 s of CPU that
    an installed package never spends.  pymoo and numpy are installed packages, compiled already; the
    NSGA-II runner is a script, compiled on every run like any user's script."""
    import compileall

    compileall.compile_dir(str(ROOT / "codesign"), quiet=2)


def run_ours(task: Path, points: int, fork: str = "1"):
    """Our command; ``fork="0"``: its one-process route (``CODESIGN_FORK=0``: no figure process, the
    ends solved one after the other), the same files."""
    with tempfile.TemporaryDirectory() as tmp:
        wall, cpu, load = timed([sys.executable, "-m", "codesign", "pareto", str(task), "--points", str(points),
                                 "-o", tmp], CODESIGN_FORK=fork)
        meta = json.loads((Path(tmp) / "pareto.json").read_text())
        with open(Path(tmp) / "pareto.csv") as fh:
            rows = list(csv.DictReader(fh))
    y = np.array([[math.log(worst_omega(r)), -math.log(float(r["impedance_peak"]))] for r in rows])
    return {"wall": wall, "cpu": cpu, "load": load, "evaluations": meta["solves"], "y": y,
            "reference": meta["reference"]}


def worst_omega(metrics) -> float:
    """ω_o of the worse direction (a single rod's retracting side, where the task has one), rad/s: the
    front's objective (a row of ``pareto.csv`` or an analysis's metrics)."""
    back = metrics.get("omega_o_retract")
    return min(float(metrics["omega_o"]), float(back)) if back not in (None, "") else float(metrics["omega_o"])


def run_runner(numbers: Path, *flags):
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "out.json"
        wall, cpu, load = timed([sys.executable, str(RUNNER), str(numbers), str(out), *map(str, flags)])
        res = json.loads(out.read_text())
    return {"wall": wall, "cpu": cpu, "load": load, "evaluations": res["evaluations"], "X": res["X"],
            "inside": res["seconds_after_imports"]}


def exact_points(problem, X: dict):
    """Re-analyse every point with codesign's per-design analysis; (y of the feasible, count infeasible)."""
    from codesign.metrics import Design, evaluate

    fixed = {p.name: p.value for p in problem.parameters if p.fixed}
    names = list(X)
    y, bad = [], 0
    for row in zip(*(X[n] for n in names)):
        a = evaluate(problem, Design.from_mapping({**fixed, **dict(zip(names, row))}))
        if not a.feasible:
            bad += 1
            continue
        y.append([math.log(worst_omega(a.metrics)), -math.log(a.metrics["impedance_peak"])])
    return np.array(y).reshape(-1, 2), bad


def nondominated(y):
    keep = [i for i in range(len(y)) if not np.any(np.all(y >= y[i], axis=1) & np.any(y > y[i], axis=1))]
    return y[keep]


def hypervolume(y, ref):
    y = y[np.all(y > ref, axis=1)]
    area, top = 0.0, ref[1]
    for i in np.argsort(-y[:, 0]):
        if y[i, 1] > top:
            area += (y[i, 0] - ref[0]) * (y[i, 1] - top)
            top = y[i, 1]
    return area


def score(y, ours, reference):
    """(hypervolume, median gap, worst gap, best gap, points scored) of a method's feasible points ``y``."""
    if len(y) == 0:
        return 0.0, math.nan, math.nan, math.nan, 0
    y = nondominated(y)
    order = np.argsort(-ours[:, 1])  # ln Z ascending
    lnz, lnw = -ours[order, 1], ours[order, 0]
    gaps = np.array([np.interp(-nz, lnz, lnw) - w for w, nz in y if lnz[0] <= -nz <= lnz[-1]])
    if len(gaps) == 0:
        return hypervolume(y, np.asarray(reference)), math.nan, math.nan, math.nan, 0
    return (hypervolume(y, np.asarray(reference)), float(np.median(gaps)), float(np.max(gaps)), float(np.min(gaps)),
            len(gaps))


def _shown(path: Path) -> str:
    path = path.resolve()
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


def _range(values):
    return f"{statistics.median(values):.2f} ({min(values):.2f}–{max(values):.2f})"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--quick", action="store_true", help="a reduced run in about a minute; writes nothing")
    parser.add_argument("--task", type=Path, default=TASK)
    args = parser.parse_args()
    from codesign import load_problem

    problem = load_problem(args.task)
    if tuple(problem.pareto_objectives or ("large_force_bandwidth", "impedance")) != (
            "large_force_bandwidth", "impedance") or problem.tolerances:
        raise SystemExit(f"{args.task}: scored here are fronts of ω_o (its worse direction) and the impedance peak "
                         "without tolerances; benchmarks/commands.py --only second-wave times the others")
    compiled()
    points = 30 if args.quick else 100
    gens = [20, 100] if args.quick else [100, 400, 1000]
    pop = 50 if args.quick else 100
    repeats = 1 if args.quick else args.repeats
    budget = pop * gens[len(gens) // 2]
    with tempfile.TemporaryDirectory() as tmp:
        numbers = Path(tmp) / "task.json"
        numbers.write_text(json.dumps(task_numbers(problem)))
        check_model(problem, task_numbers(problem))
        ours, single, nsga, rand = [], [], {g: [] for g in gens}, []
        for r in range(repeats):
            ours.append(run_ours(args.task, points))
            single.append(run_ours(args.task, points, fork="0"))
            for g in gens:
                nsga[g].append(run_runner(numbers, "--generations", g, "--population", pop, "--seed", r + 1))
            rand.append(run_runner(numbers, "--random", budget, "--seed", r + 1))
            print(f"repeat {r + 1}/{repeats}: ours {ours[-1]['wall']:.2f} s (one process {single[-1]['wall']:.2f} s), "
                  + ", ".join(f"NSGA-II {g} gen {nsga[g][-1]['wall']:.2f} s" for g in gens)
                  + f" (load {ours[-1]['load']:.2f})", file=sys.stderr)
    front = ours[len(ours) // 2]  # the fronts are deterministic; any repeat serves as the exact front
    exact, reference = front["y"], front["reference"]
    rows = []
    ours_hv = hypervolume(nondominated(exact), np.asarray(reference))
    rows.append((f"ε-constraint, `codesign pareto --points {points}`", [o["wall"] for o in ours],
                 [o["cpu"] for o in ours], None, [o["load"] for o in ours], front["evaluations"], [ours_hv], [0.0], [0.0], [0.0], [len(exact)], [0]))
    if any(not np.array_equal(o["y"], exact) for o in ours + single):
        raise SystemExit("our front differs between repeats or between the forked and the one-process route")
    rows.append(("the same, one process (`CODESIGN_FORK=0`)", [o["wall"] for o in single],
                 [o["cpu"] for o in single], None, [o["load"] for o in single], front["evaluations"], [ours_hv], [0.0],
                 [0.0], [0.0], [len(exact)], [0]))

    def method(name, runs):
        hv, med, worst, best, n, bad = [], [], [], [], [], []
        for run in runs:
            y, b = exact_points(problem, run["X"])
            s = score(y, exact, reference)
            hv.append(s[0])
            med.append(s[1])
            worst.append(s[2])
            best.append(s[3])
            n.append(s[4])
            bad.append(b)
        rows.append((name, [r["wall"] for r in runs], [r["cpu"] for r in runs], [r["inside"] for r in runs],
                     [r["load"] for r in runs],
                     runs[0]["evaluations"], hv, med, worst, best, n, bad))

    for g in gens:
        method(f"NSGA-II, population {pop}, {g} generations", nsga[g])
    method(f"random sampling, {budget} designs", rand)

    lines = [("| method | wall s, median (range) | CPU s, median (range) | wall s after imports | load "
              "| evaluations | hypervolume | gap median (%) | gap worst (%) | gap best (%) | points scored "
              "| exact-infeasible |"),
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, wall, cpu, inside, load, ev, hv, med, worst, best, n, bad in rows:
        lines.append(f"| {name} | {_range(wall)} | {_range(cpu)} | {_range(inside) if inside else '—'} "
                     f"| {statistics.median(load):.2f} | {ev} | {statistics.median(hv):.4f} "
                     f"| {100 * statistics.median(med):.3f} | {100 * max(worst):.3f} | {100 * min(best):.3f} "
                     f"| {int(statistics.median(n))} "
                     f"| {max(bad)} |")
    ours_wall, ours_cpu = statistics.median(rows[0][1]), statistics.median(rows[0][2])
    one_wall, one_cpu = statistics.median(rows[1][1]), statistics.median(rows[1][2])
    ratios = [f"- `codesign pareto --points {points}` / NSGA-II {g} generations (whole processes, medians): "
              f"wall **{ours_wall / statistics.median(r[1]):.2f}×**, CPU {ours_cpu / statistics.median(r[2]):.2f}× "
              f"(one process: wall {one_wall / statistics.median(r[1]):.2f}×, CPU {one_cpu / statistics.median(r[2]):.2f}×)"
              for g, r in zip(gens, rows[2:])]
    target = gens[len(gens) // 2]
    head = (f"Task: `{_shown(args.task)}` — max ω_o (of the worse direction, on a single rod), "
            f"min impedance peak, every requirement a constraint. {repeats} repeats, interleaved, each NSGA-II "
            f"repeat with a new seed; wall time = the whole process (Python start, imports, work, output); CPU = its user + system time. "
            f"Machine: {os.cpu_count()} cores shared with other jobs (load = 1-minute load average around the "
            f"runs), {sys.platform}, Python {sys.version.split()[0]}, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}."
            f"{' Quick run.' if args.quick else ''}\n\n"
            f"Hypervolume in y = (ln ω_o, −ln Z) from our front's reference point ({reference[0]:.4f}, "
            f"{reference[1]:.4f}), median over repeats. Gap = our ln ω_o minus the method's at equal impedance, "
            f"over the method's non-dominated points inside our front's impedance span (\"points scored\"); "
            f"median: the median over repeats of each run's median; worst and best: over all runs (a negative best would be a point beyond our front). Every NSGA-II and "
            f"random point is re-analysed by `codesign.metrics.evaluate` before scoring (\"exact-infeasible\": "
            f"points its vectorised model called feasible that the exact analysis does not). Evaluations: model "
            f"evaluations, or for our row NLP solves. "
            f"Until issue 17 this table's NSGA-II evaluated designs one at a time through codesign's per-design "
            f"analysis (about 1 ms each, 40 s for 400 generations): an unfair baseline, replaced by this one.\n")
    text = (head + "\n" + "\n".join(lines) + f"\n\nRatios (target: ours ≤ 0.25× NSGA-II at population {pop}, "
            f"{target} generations, at a median gap ≤ 0.2 %):\n\n" + "\n".join(ratios) + "\n")
    print(text)
    if not args.quick:
        out = ROOT / "benchmarks" / "results"
        out.mkdir(exist_ok=True)
        default = args.task.resolve() == TASK.resolve()
        name = "pareto_vs_nsga2.md" if default else f"pareto_vs_nsga2_{args.task.stem}.md"
        again = "`python benchmarks/pareto_vs_nsga2.py`" + ("" if default else f" --task {_shown(args.task)}")
        (out / name).write_text("# Our front against NSGA-II\n\n" + text + f"\nRegenerate with {again}.\n")


if __name__ == "__main__":
    main()
