"""Whole-process wall time and peak memory of every command, the issue-17 ratios, and where solve's time goes.

Usage: ``python benchmarks/commands.py [--runs N] [--task FILE] [--catalog-task FILE] [--tests]
[--only ratios|commands|breakdown|second-wave]``.  Prints figures; asserts nothing.

* commands: each command as a fresh process on the task (imports and model building
  included); peak memory is the child's maximum resident set size.
* ratios: pairs of whole processes, run alternately ``--runs`` times so the load of a shared
  machine falls on both alike; medians, each ratio beside its target (issue 17):

  - ``pareto --points 100`` / pymoo NSGA-II (population 100, 400 generations, the model
    vectorised in numpy; ``benchmarks/_nsga2_run.py``) — target ≤ 0.25;
  - ``solve`` with its report / ``python -c "import casadi, numpy, scipy, cvxpy, yaml, pint,
    matplotlib, pydantic"`` (the declared dependencies) — target ≤ 2;
  - a catalog ``solve --no-report`` / the same task without its ``catalog:`` — target ≤ 1.5;
  - a 16-point ``sweep --workers 1`` (4 impedance ceilings × 4 valve bandwidths) / one
    ``solve --no-report`` — target ≤ 4;
  - with ``--tests``: the whole test suite (``pytest -q -x -p no:cacheprovider``), target < 6 min.
* second-wave: the same targets on the tasks of the second wave (the completed plant, tolerances,
  a duty cycle, a nonlinear spring; :data:`SECOND_WAVE`): ``solve`` with its report / the bare
  import; ``solve --no-report`` / the paper task's (what the features cost); ``pareto --points
  100`` / NSGA-II on the same task, where the vectorised runner models it (the completed plant,
  worst-case tolerances, a periodic duty cycle: ``pareto_vs_nsga2.check_model`` decides), else the
  paper task's NSGA-II, the nearest rival there is (a nonlinear spring), and said so; on the
  completed plant, a 16-point sweep / one ``solve --no-report``.
* breakdown: the stages of ``solve`` with its report inside one process.

codesign's commands run with ``CODESIGN_FORK=1`` unless the environment sets it (:data:`FORK`).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml
from pareto_vs_nsga2 import check_model, run_runner, task_numbers
from pareto_vs_nsga2 import timed as _timed

ROOT = Path(__file__).resolve().parents[1]
TASK = "problems/mit_leglab_prototype.yaml"
CATALOG_TASK = "problems/mit_leglab_parts.yaml"
DEPENDENCIES = "import casadi, numpy, scipy, cvxpy, yaml, pint, matplotlib, pydantic"
#: Tasks of the second wave, by feature; the targets "hold also on" them (issue 17).
SECOND_WAVE = [("completed plant", "problems/mit_leglab_full.yaml"),
               ("tolerances", "problems/quadruped_knee_toleranced.yaml"),
               ("duty cycle", "problems/hopping_leg.yaml"),
               ("nonlinear spring", "problems/springs/dual_rate_spring.yaml")]
SWEEP = ["--vary", "requirements.impedance.max=5 kN/m:20 kN/m:4", "--vary", "design.valve_bandwidth=80 Hz:150 Hz:4"]

#: codesign's commands are timed on the route an idle machine takes by default, children forked where
#: a core is free (``codesign.pareto_ends.core_free``: the 1-minute load average below the cores less
#: 0.5).  Run back to back, these measurements keep that average near 1.5 on two cores, where the rule
#: would fork nothing and the figures would be those of a busy machine; ``CODESIGN_FORK=0`` in the
#: environment measures the one-process route instead.
FORK = (os.environ.get("CODESIGN_FORK") or "").strip() or "1"


def _env():
    return {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}


def _load():
    return os.getloadavg()[0]


def commands(task):
    return [["analyze", task], ["solve", task, "--no-report"], ["solve", task], ["pareto", task, "--points", "100"],
            ["simulate", task]]


def measure(args, runs):
    times, rss = [], []
    for _ in range(runs):
        with tempfile.TemporaryDirectory() as tmp:
            writes = args[0] in ("solve", "pareto", "simulate")
            start = time.perf_counter()
            proc = subprocess.Popen([sys.executable, "-m", "codesign", *args, *(["-o", tmp] if writes else [])],
                                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=ROOT,
                                    env={**_env(), "CODESIGN_FORK": FORK})
            _, _, usage = os.wait4(proc.pid, 0)  # the child's own peak resident set (kB on Linux)
            times.append(time.perf_counter() - start)
            rss.append(usage.ru_maxrss / 1024)
    return statistics.median(times), max(times), max(rss)


def timed(cmd, out_flag=True, **env):
    """(wall s, CPU s, load) of one whole process, ``-o`` a fresh folder when ``out_flag``; codesign's
    commands with ``CODESIGN_FORK`` set to :data:`FORK`."""
    env = {"CODESIGN_FORK": FORK, **env} if cmd[1:3] == ["-m", "codesign"] else env
    with tempfile.TemporaryDirectory() as tmp:
        return _timed([*cmd, *(["-o", str(Path(tmp) / "out")] if out_flag else [])], **env)


def pair(a, b, runs):
    """Alternate two process makers ``runs`` times: medians (wall a, wall b, CPU a, CPU b, load)."""
    out = {k: [] for k in ("wa", "wb", "ca", "cb", "load")}
    for _ in range(runs):
        for maker, w, c in ((a, "wa", "ca"), (b, "wb", "cb")):
            wall, cpu, load = maker()
            out[w].append(wall)
            out[c].append(cpu)
            out["load"].append(load)
    return tuple(statistics.median(out[k]) for k in ("wa", "wb", "ca", "cb", "load"))


def ratios(task, catalog_task, runs, tests):
    """Yield (name, wall a, wall b, CPU a, CPU b, load, target) as each pair is measured."""
    py, cs = sys.executable, [sys.executable, "-m", "codesign"]

    from codesign import load_problem

    with tempfile.TemporaryDirectory() as tmp:
        numbers = Path(tmp) / "task.json"
        problem = load_problem(ROOT / task)
        numbers.write_text(json.dumps(task_numbers(problem)))
        seeds = iter(range(1, 1000))

        def nsga():
            r = run_runner(numbers, "--generations", 400, "--population", 100, "--seed", next(seeds))
            return r["wall"], r["cpu"], r["load"]

        try:
            check_model(problem, task_numbers(problem))
        except SystemExit as exc:
            print(f"(pareto vs NSGA-II skipped: {exc})")
        else:
            *t, = pair(lambda: timed([*cs, "pareto", task, "--points", "100"]), nsga, runs)
            yield ("pareto --points 100 / NSGA-II (100 × 400, vectorised)", *t, "≤ 0.25")

        *t, = pair(lambda: timed([*cs, "solve", task]), lambda: timed([py, "-c", DEPENDENCIES], False), runs)
        yield ("solve with its report / bare import of the dependencies", *t, "≤ 2")

        plain = Path(tmp) / "plain" / Path(catalog_task).name
        plain.parent.mkdir()
        data = yaml.safe_load((ROOT / catalog_task).read_text())
        data.pop("catalog", None)
        plain.write_text(yaml.safe_dump(data, sort_keys=False, allow_unicode=True))
        *t, = pair(lambda: timed([*cs, "solve", catalog_task, "--no-report"]),
                          lambda: timed([*cs, "solve", str(plain), "--no-report"]), runs)
        yield (f"catalog solve / plain solve ({Path(catalog_task).name}, --no-report)", *t, "≤ 1.5")

        *t, = pair(lambda: timed([*cs, "sweep", task, *SWEEP, "--workers", "1"]),
                          lambda: timed([*cs, "solve", task, "--no-report"]), runs)
        yield ("16-point sweep, 1 worker / one solve --no-report", *t, "≤ 4")
    if tests:
        wall, cpu, load = timed([py, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider"], False)
        yield ("test suite (pytest -q -x), minutes / 1 minute", wall / 60.0, 1.0, cpu / 60.0, 1.0, load, "< 6")


def second_wave(task, runs):
    """Yield (name, wall a, wall b, CPU a, CPU b, load, target) on the second wave's tasks."""
    py, cs = sys.executable, [sys.executable, "-m", "codesign"]
    from codesign import load_problem

    with tempfile.TemporaryDirectory() as tmp:
        paper = Path(tmp) / "task.json"
        paper.write_text(json.dumps(task_numbers(load_problem(ROOT / task))))
        seeds = iter(range(1, 1000))

        def nsga(numbers):
            r = run_runner(numbers, "--generations", 400, "--population", 100, "--seed", next(seeds))
            return r["wall"], r["cpu"], r["load"]

        for feature, path in SECOND_WAVE:
            problem = load_problem(ROOT / path)
            own = Path(tmp) / f"{Path(path).stem}.json"
            try:  # NSGA-II on this very task where its vectorised model covers it
                check_model(problem, task_numbers(problem))
                own.write_text(json.dumps(task_numbers(problem)))
                rival, rival_name = own, "NSGA-II on the same task"
            except SystemExit:
                rival, rival_name = paper, "NSGA-II on the paper task (no vectorised model of this one)"
            name = Path(path).name
            *t, = pair(lambda: timed([*cs, "solve", path]), lambda: timed([py, "-c", DEPENDENCIES], False), runs)
            yield (f"{feature}: solve with its report / bare import ({name})", *t, "≤ 2")
            *t, = pair(lambda: timed([*cs, "solve", path, "--no-report"]),
                       lambda: timed([*cs, "solve", task, "--no-report"]), runs)
            yield (f"{feature}: solve --no-report / the paper task's", *t, "—")
            *t, = pair(lambda: timed([*cs, "pareto", path, "--points", "100"]), lambda: nsga(rival), runs)
            yield (f"{feature}: pareto --points 100 / {rival_name}", *t, "≤ 0.25")
        full = SECOND_WAVE[0][1]
        *t, = pair(lambda: timed([*cs, "sweep", full, *SWEEP, "--workers", "1"]),
                   lambda: timed([*cs, "solve", full, "--no-report"]), runs)
        yield ("completed plant: 16-point sweep, 1 worker / one solve --no-report", *t, "≤ 4")


def breakdown(task):
    t0 = time.perf_counter()
    import codesign  # noqa: F401
    from codesign import load_problem, prepare, solve, write_report
    from codesign.nlp import CoDesignNLP
    from codesign.review import fronts
    from codesign.sizing import size

    t1 = time.perf_counter()
    problem = load_problem(ROOT / task)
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
    return [("import codesign", t1 - t0), ("load the task (pint)", t2 - t1),
            ("GP sizing (cvxpy import and solves)", t3 - t2), ("build the NLP (CasADi SX, IPOPT)", t4 - t3),
            ("solve: GP + NLP build + leximin stages", t5 - t4), ("the two Pareto fronts", t6 - t5),
            ("review (spring window NLP, curves)", t7 - t6), ("report (matplotlib, SVG, files)", t8 - t7)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--task", default=TASK, help="task file, relative to the repository (default: %(default)s)")
    parser.add_argument("--catalog-task", default=CATALOG_TASK, help="a task with a catalog (default: %(default)s)")
    parser.add_argument("--tests", action="store_true", help="also time the whole test suite (minutes)")
    parser.add_argument("--only", choices=("commands", "ratios", "breakdown", "second-wave"), action="append",
                        help="run only these parts (repeatable)")
    parser.add_argument("--breakdown-here", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    from codesign.pareto_ends import fork_setting

    try:
        fork_setting()  # the route asked for, checked before anything is timed
    except ValueError as exc:
        parser.exit(2, f"commands.py: {exc}\n")
    parts = [] if args.breakdown_here else args.only or ["commands", "ratios", "breakdown"]
    if parts:
        print(f"{sys.platform}, Python {sys.version.split()[0]}, {os.cpu_count()} cores, "
              f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, load at start {os.getloadavg()}")
        print(f"codesign's commands run with CODESIGN_FORK={FORK} (1 by default: children forked as on an idle "
              "machine, whatever the load these runs make; 0: one process)")
    if "commands" in parts:
        print(f"\nwhole processes, median of {args.runs}")
        print(f"{'command':<60} {'median s':>8} {'worst s':>8} {'peak MB':>8} {'load':>5}")
        for cmd in commands(args.task):
            median, worst, mb = measure(cmd, args.runs)
            print(f"{'codesign ' + ' '.join(cmd):<60} {median:8.2f} {worst:8.2f} {mb:8.0f} {_load():5.2f}")
    if "ratios" in parts:
        print(f"\nratios of whole processes (issue 17), medians of {args.runs}, run alternately; printed, not asserted")
        print(f"{'ratio a / b':<66} {'wall a':>7} {'wall b':>7} {'a/b':>6} {'CPU a':>7} {'CPU b':>7} {'a/b':>6} "
              f"{'target':>7} {'load':>5}")
        for name, wa, wb, ca, cb, load, target in ratios(args.task, args.catalog_task, args.runs, args.tests):
            print(f"{name:<66} {wa:7.2f} {wb:7.2f} {wa / wb:6.2f} {ca:7.2f} {cb:7.2f} {ca / cb:6.2f} "
                  f"{target:>7} {load:5.2f}", flush=True)
        print("(wall: seconds of the whole process; CPU: its user + system seconds, children included; "
              "targets apply to wall time on an idle machine)")
    if "second-wave" in parts:
        print(f"\nthe same ratios on the second wave's tasks, medians of {args.runs}, run alternately; printed, not asserted")
        print(f"{'ratio a / b':<78} {'wall a':>7} {'wall b':>7} {'a/b':>6} {'CPU a':>7} {'CPU b':>7} {'a/b':>6} "
              f"{'target':>7} {'load':>5}")
        for name, wa, wb, ca, cb, load, target in second_wave(args.task, args.runs):
            print(f"{name:<78} {wa:7.2f} {wb:7.2f} {wa / wb:6.2f} {ca:7.2f} {cb:7.2f} {ca / cb:6.2f} "
                  f"{target:>7} {load:5.2f}", flush=True)
    if args.breakdown_here:
        for name, t in breakdown(args.task):
            print(f"  {name:<46} {t:6.2f} s")
    elif "breakdown" in parts:
        # In a fresh process: the parts above have imported much of what the stages would import.
        print(f"\nwhere solve's time goes (one fresh process; the first cvxpy use includes its import; "
              f"load {_load():.2f}):", flush=True)
        subprocess.run([sys.executable, __file__, "--breakdown-here", "--task", args.task], check=True, cwd=ROOT,
                       env=_env())


if __name__ == "__main__":
    main()
