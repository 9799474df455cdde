"""An in-process sweep's infeasible points diagnosed in a forked child beside the next points
(:mod:`codesign.sweep_local`), against the same sweep solved in turn.

The reference is the route every point took before: the cold solve with its diagnosis, in this
process, point after point (``beside=False``); the beside route must write the same point files,
byte for byte, and return the same rows.  The deferred solve itself is compared with the plain
cold solve of the same task, each on a freshly built NLP.
"""

import json
import os
from pathlib import Path

import pytest
import shared
import yaml

from codesign import nlp_structure, optimize, parse_problem, review_fork, sweep_local
from codesign.sweep import parse_vary, run_sweep

PROTOTYPE = Path("problems/mit_leglab_prototype.yaml").resolve()
# The paper's model with impedance ceilings it cannot meet with the 80 Hz valve, and at 300 N/m not
# with the 150 Hz one either: three infeasible points (dynamic conflicts), then a feasible one.
AXES = ("requirements.impedance.max=300 N/m:1 kN/m:2", "design.valve_bandwidth=80 Hz:150 Hz:2")


@pytest.fixture
def forks(monkeypatch):
    """Children forked as from a command's own single-threaded process (an xdist worker runs threads
    of its own); the pids of the forks of :mod:`codesign.review_fork` (the diagnoses' children)."""
    return shared.fork_spy(monkeypatch, "codesign.review_fork")


def _sweep(folder, beside, monkeypatch):
    monkeypatch.setattr(sweep_local, "beside_possible", lambda: beside)
    nlp_structure.BUILT.clear()  # each route on NLPs built afresh
    rows = run_sweep(PROTOTYPE, [parse_vary(a) for a in AXES], folder, workers=1)
    files = {f.name: f.read_bytes() for f in sorted((folder / "points").iterdir())}
    return json.dumps(rows, sort_keys=True), files, [r["status"] for r in rows]


@pytest.fixture(scope="module")
def in_turn(tmp_path_factory):
    with pytest.MonkeyPatch.context() as mp:
        return _sweep(tmp_path_factory.mktemp("in_turn"), False, mp)


def test_the_deferred_solve_is_the_cold_solve():
    task = yaml.safe_load(PROTOTYPE.read_text(encoding="utf-8"))
    task["requirements"]["impedance"] = {"max": "200 N/m", "up_to": "3 Hz"}
    problem = parse_problem(task, source="defer.yaml", base=PROTOTYPE.parent)
    nlp_structure.BUILT.clear()
    cold = optimize.solve(problem)
    assert cold.status == "infeasible" and cold.infeasibility.alone
    nlp_structure.BUILT.clear()
    deferred = optimize.solve(problem, defer=True)
    assert isinstance(deferred, optimize.Deferred)
    verdict = deferred.solution
    # the verdict: the closest design, its analysis and the certificate, before any relaxation
    assert verdict.status == "infeasible" and not verdict.infeasibility.alone and not verdict.infeasibility.joint
    assert verdict.analysis.design.to_dict() == cold.analysis.design.to_dict()
    assert verdict.infeasibility.level == cold.infeasibility.level
    assert verdict.infeasibility.closest_design == cold.infeasibility.closest_design
    whole = deferred.finish()
    assert json.dumps(whole.to_json(), sort_keys=True) == json.dumps(cold.to_json(), sort_keys=True)
    assert whole.infeasibility.sentences() == cold.infeasibility.sentences()
    assert whole.solves == cold.solves


def test_the_sweep_with_its_diagnoses_beside_is_the_sweep_in_turn(in_turn, forks, tmp_path, monkeypatch):
    rows, files, statuses = in_turn
    assert statuses == ["infeasible", "infeasible", "infeasible", "optimal"]
    assert _sweep(tmp_path / "beside", True, monkeypatch) == in_turn
    assert len(forks) == 3  # each infeasible point's diagnosis went to a child


def test_a_diagnosis_child_that_dies_leaves_it_to_this_process(in_turn, forks, tmp_path, monkeypatch):
    monkeypatch.setattr(review_fork, "_child", lambda *args: os._exit(1))
    assert _sweep(tmp_path / "dead", True, monkeypatch) == in_turn
    assert len(forks) == 3


def test_without_a_fork_the_points_are_solved_in_turn(in_turn, tmp_path, monkeypatch):
    monkeypatch.setenv("CODESIGN_FORK", "0")
    monkeypatch.setattr(os, "fork", lambda: pytest.fail("forked with CODESIGN_FORK=0"))
    assert sweep_local.beside_possible() is False
    nlp_structure.BUILT.clear()
    rows = run_sweep(PROTOTYPE, [parse_vary(a) for a in AXES], tmp_path / "off", workers=1)
    assert json.dumps(rows, sort_keys=True) == in_turn[0]
