"""The in-process sweep (``--workers 1``): each point started from its neighbour's design, equal to cold solves.

The reference of every row is an independent cold :func:`codesign.solve` of the same resolved task, with
the NLP built afresh (the structure cache emptied first), so neither the warm start nor the shared solver
is on its side.
"""

import math
from pathlib import Path

import pytest
import yaml

from codesign import nlp_structure, optimize, parse_problem
from codesign.spec import DESIGN_KEYS
from codesign.sweep import grid, parse_vary, resolved_task, run_sweep, solve_point

PROTOTYPE = Path("problems/mit_leglab_prototype.yaml").resolve()
# Impedance ceilings from high to low: at 16 kN/m the power point alone sets the first leximin level, at
# 4 kN/m the impedance joins it (the optimum's active constraints switch), and 1 kN/m cannot be met with
# the 80 Hz valve (infeasible) but can with the 150 Hz one; two valve bandwidths (a swept fixed value).
AXES = ("requirements.impedance.max=16 kN/m:1 kN/m:3", "design.valve_bandwidth=80 Hz:150 Hz:2")
REL = 1e-6


def _cold(task, point):
    nlp_structure.BUILT.clear()  # a fresh build of the NLP, not the structure the sweep used
    return optimize.solve(parse_problem(resolved_task(task, point), base=PROTOTYPE.parent))


def _assert_row_is(row, sol):
    assert row["status"] == sol.status
    if sol.analysis is not None:
        for key, value in sol.analysis.design.to_dict().items():
            assert math.isclose(row[key], value, rel_tol=REL), key
        assert row["stable"] == sol.analysis.metrics["stable"]
    assert set(row["levels"]) == set(sol.levels)
    for name, level in sol.levels.items():
        assert math.isclose(row["levels"][name], level, rel_tol=REL, abs_tol=1e-12), name
    assert len(row["leximin"]) == len(sol.leximin)
    for got, want in zip(row["leximin"], sol.leximin):
        assert math.isclose(got, want, rel_tol=REL, abs_tol=1e-12)


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    calls = []
    real = optimize.solve

    def counted(problem, **kwargs):
        calls.append(problem.requirement("impedance").required)
        return real(problem, **kwargs)

    optimize.solve = counted  # the cold solves the in-process sweep falls back to
    try:
        rows = run_sweep(PROTOTYPE, [parse_vary(a) for a in AXES], tmp_path_factory.mktemp("warm"), workers=1)
    finally:
        optimize.solve = real
    return rows, calls


@pytest.mark.xdist_group("test_sweep_warm:swept")
def test_every_in_process_row_equals_a_cold_solve_of_its_task(swept):
    rows, _ = swept
    task = yaml.safe_load(PROTOTYPE.read_text())
    points = grid([parse_vary(a) for a in AXES])
    assert len(rows) == len(points) == 6
    statuses = []
    for row, point in zip(rows, points):
        sol = _cold(task, point)
        _assert_row_is(row, sol)
        if sol.status == "infeasible":
            assert row["diagnosis"] == " / ".join(sol.to_json()["infeasibility"]["sentences"])  # design.json's
        statuses.append(sol.status)
    assert statuses == ["optimal"] * 4 + ["infeasible", "optimal"]
    # the optimum's active constraints switch between the ceilings: the first leximin level is the power
    # point's alone at 16 kN/m, shared with the impedance at 4 kN/m
    assert math.isclose(rows[0]["levels"]["power"], rows[0]["leximin"][0], rel_tol=1e-12)
    assert rows[0]["levels"]["impedance"] > rows[0]["leximin"][0] + 1e-3
    assert math.isclose(rows[2]["levels"]["impedance"], rows[2]["leximin"][0], rel_tol=1e-6)


@pytest.mark.xdist_group("test_sweep_warm:swept")
def test_the_warm_start_answers_the_neighbours_and_the_cold_solve_the_rest(swept):
    _, calls = swept
    # cold: the first point (no neighbour yet) and the infeasible one (the guard sends it to the cold
    # solve, which gives the certificate and the diagnosis); the four others are warm
    assert calls == [16e3, 1e3]


def test_a_rejected_warm_start_gives_the_cold_row(monkeypatch):
    from codesign import optimize_warm

    task = yaml.safe_load(PROTOTYPE.read_text())
    point = grid([parse_vary("requirements.impedance.max=8 kN/m:8 kN/m:1")])[0]
    problem = parse_problem(resolved_task(task, point), base=PROTOTYPE.parent)
    cold = optimize.solve(problem)
    start = cold.analysis.design.to_dict()
    warm = optimize_warm.solve_from(problem, start)
    assert warm is not None and warm.status == "optimal" and warm.solves < cold.solves
    # the probe made to win: the warm start is refused, and the row is the cold solve's, to the bit
    monkeypatch.setattr(optimize_warm, "PROBE_TIE", -1.0)
    assert optimize_warm.solve_from(problem, start) is None
    row = solve_point(task, str(PROTOTYPE.parent), str(PROTOTYPE), point, start=start, problem=problem)
    assert row["status"] == "optimal"
    assert {k: row[k] for k in DESIGN_KEYS} == cold.analysis.design.to_dict()
    assert row["levels"] == dict(cold.levels)


def test_a_warm_stage_that_ipopt_does_not_solve_is_refused(monkeypatch):
    from codesign import optimize_warm
    from codesign.nlp import CoDesignNLP

    task = yaml.safe_load(PROTOTYPE.read_text())
    point = grid([parse_vary("requirements.impedance.max=8 kN/m:8 kN/m:1")])[0]
    problem = parse_problem(resolved_task(task, point), base=PROTOTYPE.parent)
    real = CoDesignNLP.run

    def failing(self, *args, **kwargs):
        ok, status, *rest = real(self, *args, **kwargs)
        return False, "Maximum_Iterations_Exceeded", *rest

    monkeypatch.setattr(CoDesignNLP, "run", failing)
    assert optimize_warm.solve_from(problem, {"spring_rate": 4e5, "piston_area": 1.4e-4, "kappa": 2.5,
                                              "I": 0.4}) is None


def test_the_points_of_a_duty_task_share_one_solver_with_the_answer_of_a_fresh_build():
    from codesign import optimize_warm
    from codesign.nlp import CoDesignNLP

    hop = PROTOTYPE.parent / "hopping_leg.yaml"
    task = yaml.safe_load(hop.read_text())
    points = grid([parse_vary("requirements.impedance.max=30 kN/m:40 kN/m:2")])
    # each point parsed on its own: two DutyCycle objects read from the one file
    problems = [parse_problem(resolved_task(task, p), base=hop.parent) for p in points]
    assert problems[0].duty_cycle is not problems[1].duty_cycle
    nlp_structure.BUILT.clear()
    reference = optimize.solve(problems[1])  # cold, on a solver built for this problem
    assert reference.status == "optimal"
    # a start near the optimum, as a neighbouring point's design would be (a few per cent away: from
    # 20 % away IPOPT may stop at Infeasible_Problem_Detected, which the guard turns into a cold solve)
    moved = {"spring_rate": 1.05, "piston_area": 0.95, "kappa": 0.95, "I": 1.05}
    start = {k: v * moved.get(k, 1.0) for k, v in reference.analysis.design.to_dict().items()}
    nlp_structure.BUILT.clear()
    assert CoDesignNLP(problems[0]).solver is CoDesignNLP(problems[1]).solver  # built for the other point
    shared = optimize_warm.solve_from(problems[1], start)
    nlp_structure.BUILT.clear()
    fresh = optimize_warm.solve_from(problems[1], start)  # the same start on a solver built for this problem
    assert shared is not None and fresh is not None
    assert shared.analysis.design.to_dict() == fresh.analysis.design.to_dict()
    assert dict(shared.levels) == dict(fresh.levels)
    for key, value in reference.analysis.design.to_dict().items():
        assert math.isclose(shared.analysis.design.to_dict()[key], value, rel_tol=REL), key
    for name, level in reference.levels.items():
        assert math.isclose(shared.levels[name], level, rel_tol=REL, abs_tol=1e-12), name


def test_the_start_of_a_point_is_its_nearest_solved_neighbour():
    from codesign.sweep import _nearest

    solved = {(0, 0): 0, (0, 1): 1, (2, 3): 11}
    assert _nearest({}, (0, 0)) is None
    assert _nearest(solved, (1, 0)) == 0  # one step
    assert _nearest(solved, (0, 3)) == 1  # two steps from (0, 1), three from (2, 3)
    assert _nearest({(0, 0): 0, (1, 1): 5}, (1, 0)) == 0  # a tie: the earlier point
    assert _nearest({(0, 0): 0, (2, 2): 10}, (2, 3)) == 10


def test_a_point_with_no_solved_neighbour_starts_from_an_infeasible_one_s_closest_design(tmp_path):
    """The grid starts at the infeasible corner (1 kN/m with the 80 Hz valve): the next point, feasible with
    the 150 Hz valve, has no solved neighbour and starts from that corner's closest design; every row is
    still a cold solve's, and only the infeasible corner was solved cold."""
    calls = []
    real = optimize.solve

    def counted(problem, **kwargs):
        calls.append((problem.requirement("impedance").required, problem.parameter("valve_time_constant").value))
        return real(problem, **kwargs)

    axes = [parse_vary("requirements.impedance.max=1 kN/m:4 kN/m:2"), parse_vary("design.valve_bandwidth=80 Hz:150 Hz:2")]
    optimize.solve = counted
    try:
        rows = run_sweep(PROTOTYPE, axes, tmp_path / "corner", workers=1)
    finally:
        optimize.solve = real
    task = yaml.safe_load(PROTOTYPE.read_text())
    statuses = []
    for row, point in zip(rows, grid(axes)):
        sol = _cold(task, point)
        _assert_row_is(row, sol)
        if sol.status == "infeasible":
            assert row["diagnosis"] == " / ".join(sol.to_json()["infeasibility"]["sentences"])  # design.json's
        statuses.append(sol.status)
    assert statuses == ["infeasible", "optimal", "optimal", "optimal"]
    assert len(calls) == 1 and calls[0][0] == 1e3  # the corner alone went cold
