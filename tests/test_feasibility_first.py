"""A sweep point whose neighbour met no design asks the feasibility phase first (``solve(feasibility_first=True)``).

The reference of each answer is the default cold :func:`codesign.solve` of the same task, on an NLP
built afresh: the infeasible verdict, closest design and diagnosis must be its own to the bit, with
the first leximin stage's nine runs fewer; a feasible task must still reach the same leximin levels.
"""

import math
from pathlib import Path

import pytest
import yaml

from codesign import nlp_structure, optimize, optimize_warm, parse_problem
from codesign.sweep import grid, parse_vary, point_solution, resolved_task

PROTOTYPE = Path("problems/mit_leglab_prototype.yaml").resolve()


def _problem(ceiling: str):
    task = yaml.safe_load(PROTOTYPE.read_text())
    point = grid([parse_vary(f"requirements.impedance.max={ceiling}:{ceiling}:1"),
                  parse_vary("design.valve_bandwidth=80 Hz:80 Hz:1")])[0]
    return parse_problem(resolved_task(task, point), base=PROTOTYPE.parent)


def _fresh(problem, **kwargs):
    nlp_structure.BUILT.clear()  # neither route reuses the other's solver
    return optimize.solve(problem, **kwargs)


@pytest.fixture(scope="module")
def infeasible():
    # 1 kN/m with the 80 Hz valve: a dynamic conflict (the GP's windows exist, the NLP meets no design)
    problem = _problem("1 kN/m")
    return problem, _fresh(problem), _fresh(problem, feasibility_first=True)


def test_an_infeasible_task_gets_the_default_routes_verdict_and_diagnosis_to_the_bit(infeasible):
    _, default, first = infeasible
    assert default.status == first.status == "infeasible"
    assert default.sizing.feasible  # a dynamic conflict: the NLP's feasibility phase decided
    assert first.analysis.design.to_dict() == default.analysis.design.to_dict()
    assert first.infeasibility.sentences() == default.infeasibility.sentences()
    assert first.infeasibility.to_json() == default.infeasibility.to_json()


def test_the_feasibility_phase_first_skips_the_first_stages_runs(infeasible):
    _, default, first = infeasible
    # the default route's first stage ran from the GP's start and the hypercube's eight (each at least
    # one IPOPT run) before its feasibility phase; asked first, the phase and the diagnosis are the rest
    assert first.solves <= default.solves - (optimize._N_STARTS + 1)


def test_a_feasible_task_asked_so_still_reaches_the_leximin_optimum():
    problem = _problem("4 kN/m")
    default, first = _fresh(problem), _fresh(problem, feasibility_first=True)
    assert default.status == first.status == "optimal"
    assert first.analysis.feasible  # the dense check of codesign.metrics, independent of the NLP
    assert len(first.leximin) == len(default.leximin)
    for got, want in zip(first.leximin, default.leximin):
        assert math.isclose(got, want, rel_tol=1e-6), (first.leximin, default.leximin)


def test_a_neighbour_that_meets_no_design_sends_the_point_to_the_feasibility_phase_first(infeasible, monkeypatch):
    problem, default, _ = infeasible
    neighbour = _fresh(_problem("4 kN/m")).analysis.design.to_dict()
    sol, no_design = optimize_warm.solve_near(problem, neighbour)
    assert sol is None and no_design
    asked = []
    real = optimize.solve

    def spy(p, **kwargs):
        asked.append(kwargs.get("feasibility_first"))
        return real(p, **kwargs)

    monkeypatch.setattr(optimize, "solve", spy)
    got = point_solution(problem, neighbour)
    assert asked == [True]
    assert got.status == "infeasible"
    assert got.analysis.design.to_dict() == default.analysis.design.to_dict()
    assert got.infeasibility.sentences() == default.infeasibility.sentences()


def test_a_start_refused_for_another_reason_is_not_taken_for_infeasibility(monkeypatch):
    problem = _problem("8 kN/m")
    start = _fresh(problem).analysis.design.to_dict()
    sol, no_design = optimize_warm.solve_near(problem, start)
    assert sol is not None and sol.status == "optimal" and not no_design
    monkeypatch.setattr(optimize_warm, "PROBE_TIE", -1.0)  # the probe made to win: refused, yet feasible
    assert optimize_warm.solve_near(problem, start) == (None, False)
