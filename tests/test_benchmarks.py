"""The benchmark's NSGA-II model and the package's lazy namespace.

The vectorised model of ``benchmarks/_nsga2_run.py`` (batched companion-matrix eigenvalues
over a population) is checked design by design against :func:`codesign.metrics.evaluate`
(``np.roots`` and Newton per design), and its stability against the poles; its constraint
values against :class:`codesign.metrics.Margin`.  The namespace test looks at
``sys.modules`` of a fresh interpreter.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from codesign import load_problem
from codesign.metrics import Design, evaluate

ROOT = Path(__file__).resolve().parents[1]


def _bench():
    """benchmarks/pareto_vs_nsga2.py, imported from its folder."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import pareto_vs_nsga2
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))
    return pareto_vs_nsga2


def _runner():
    return _bench().load_runner()


def _numbers(problem):
    return _bench().task_numbers(problem)


@pytest.fixture(scope="module")
def population():
    problem = load_problem(ROOT / "problems" / "mit_leglab_prototype.yaml")
    runner = _runner()
    ev = runner.Evaluator(_numbers(problem))
    # Random designs over the whole box and a corner (both loop shapes, mostly infeasible), and the
    # designs of a larger sample that the vectorised model calls feasible (the exact analysis decides).
    rng = np.random.default_rng(7)
    big = rng.uniform(0.0, 1.0, (20000, len(ev.names)))
    _, G = ev(big)
    U = np.vstack([rng.uniform(0.0, 1.0, (300, len(ev.names))), np.zeros(len(ev.names)),
                   big[np.all(G <= 0.0, axis=1)][:40]])
    return problem, runner, ev, U


@pytest.mark.xdist_group("test_benchmarks:population")  # one worker computes the shared result once
def test_vectorised_metrics_match_the_per_design_analysis(population):
    problem, runner, ev, U = population
    values = ev.values(U)
    m = runner.metrics(values, problem.requirement("power").point_force, problem.requirement("impedance").band)
    fixed = {p.name: p.value for p in problem.parameters if p.fixed}
    for i in range(len(U)):
        a = evaluate(problem, Design.from_mapping({**fixed, **{n: values[n][i] for n in ev.names}}))
        assert bool(m["stable"][i]) == a.metrics["stable"]
        for key in ("omega_o", "closed_loop_bandwidth", "impedance_peak", "max_force", "no_load_speed",
                    "speed_at_power_point", "force_resolution", "spring_travel"):
            want = a.metrics[key]
            if math.isinf(want):
                assert math.isinf(m[key][i])
            else:
                assert m[key][i] == pytest.approx(want, rel=1e-8), key
        assert m["phase_margin_deg"][i] == pytest.approx(a.metrics["phase_margin_deg"], abs=1e-8)
        assert m["resonance_peak_db"][i] == pytest.approx(a.metrics["resonance_peak_db"], abs=1e-8)


@pytest.mark.xdist_group("test_benchmarks:population")  # one worker computes the shared result once
def test_constraints_are_minus_log_margins(population):
    problem, runner, ev, U = population
    _, G = ev(U)
    fixed = {p.name: p.value for p in problem.parameters if p.fixed}
    values = ev.values(U)
    feasible = 0
    for i in range(len(U)):
        a = evaluate(problem, Design.from_mapping({**fixed, **{n: values[n][i] for n in ev.names}}))
        for j, r in enumerate(problem.requirements):
            margin = a.requirements[r.name].margin
            want = min(-math.log(margin), runner.INFEASIBLE) if margin > 0.0 else runner.INFEASIBLE
            assert G[i, j] == pytest.approx(want, abs=1e-9), r.name
        assert bool(np.all(G[i] <= 0.0)) == a.feasible
        feasible += a.feasible
    assert 0 < feasible < len(U)  # the sample exercises both sides


@pytest.mark.xdist_group("test_benchmarks:population")  # one worker computes the shared result once
def test_stability_is_the_poles_sign(population):
    _, runner, ev, U = population
    m = runner.metrics(ev.values(U), 0.0, None)
    for kappa, I, V, stable in zip(m["kappa"], m["I"], m["V"], m["stable"]):
        poles = np.roots([1.0, V, kappa * V, kappa * I * V])
        assert bool(np.all(poles.real < 0.0)) == bool(stable)


def _checker():
    bench = _bench()
    return bench.check_model, bench.task_numbers


@pytest.mark.parametrize("task, within", [("mit_leglab_full.yaml", 2e-3), ("quadruped_knee_toleranced.yaml", 1e-9),
                                          ("hopping_leg.yaml", 1e-9)])
def test_the_second_wave_s_baselines_model_their_tasks(task, within):
    """The NSGA-II model of the completed plant (a numpy grid over both directions' loops), of worst-case
    tolerances (every vertex of the box, the physical gains kept) and of a duty cycle (numpy's FFT) gives
    every constraint as codesign's own analysis does (``loopshape``'s bisection, ``robust.margins_at``,
    ``duty``), on 200 random designs: ``check_model`` stops on a disagreement, else returns the largest
    difference in ln margin."""
    check_model, task_numbers = _checker()
    problem = load_problem(ROOT / "problems" / task)
    assert check_model(problem, task_numbers(problem)) <= within


def test_the_model_check_stops_a_baseline_that_leaves_a_feature_out(monkeypatch):
    """The same check, on a runner that forgets the retracting direction or the tolerance box, stops."""
    check_model, task_numbers = _checker()
    for task, name in (("mit_leglab_full.yaml", "directions"), ("quadruped_knee_toleranced.yaml", "toleranced")):
        runner = _runner()
        monkeypatch.setattr(runner, name, lambda *args: [dict(args[-1], cap_area=args[-1]["piston_area"])])
        problem = load_problem(ROOT / "problems" / task)
        with pytest.raises(SystemExit, match="does not cover this task"):
            check_model(problem, task_numbers(problem), runner=runner)


def test_the_completed_plant_s_front_meets_the_baseline_s_constraints():
    """codesign's front of the completed plant (results/, pareto.csv's margins) seen by the NSGA-II model:
    each constraint within 1e-4 of −ln of the file's margin, so each point feasible there too."""
    import csv

    check_model, task_numbers = _checker()
    problem = load_problem(ROOT / "problems" / "mit_leglab_full.yaml")
    numbers = task_numbers(problem)
    ev = _runner().Evaluator(numbers)
    with open(ROOT / "results" / "mit_leglab_full" / "pareto.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    U = np.array([[(math.log(float(r[n])) - lo) / (hi - lo) for n, lo, hi in zip(ev.names, ev.lo, ev.hi)]
                  for r in rows])
    _, G = ev(U)
    for row, g in zip(rows, G):
        want = [-math.log(float(row[f"margin_{r['name']}"])) for r in numbers["requirements"]]
        assert np.max(np.abs(g - want)) < 1e-4
        assert np.all(g <= 1e-6)


def test_import_codesign_loads_no_heavy_dependency():
    code = ("import sys, codesign; heavy = [m for m in ('casadi', 'cvxpy', 'matplotlib', 'dask', 'scipy', 'pint') "
            "if m in sys.modules]; print(','.join(heavy)); "
            "missing = [n for n in codesign.__all__ if not hasattr(codesign, n)]; print(','.join(missing))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT,
                         env={**os.environ, "PYTHONPATH": str(ROOT)}).stdout.splitlines()
    assert out[0] == ""
    assert out[1] == ""
