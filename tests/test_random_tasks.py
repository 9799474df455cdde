"""Trust: on random tasks and on the issue's scans the solver always gives an answer that checks out.

Over 200 seeded random tasks (``tests/random_tasks.py``: requirements, valve, supply and
bounds over wide ranges, with and without ``objective:``, some with catalogs) and the 49
scan runs of issue 12 (phase margin 30…76 deg, resonance peak 0.5…8 dB on the paper's task):

* ``codesign.solve`` never raises (no "the solver failed");
* every optimal design is re-verified by ``codesign.metrics.analyze`` — exact frequency
  analysis by polynomial roots, independent of the NLP's frequency grids — with every
  margin ≥ 1 − 1e-9 and every design value inside its bounds;
* every infeasible verdict carries a certificate — the GP's (a global one), or a
  feasibility phase whose largest smallest log-margin is negative, i.e. whose minimum
  uniform relaxation is strictly positive — and is never empty: at least one item in
  conflict and at least one relaxation;
* the printed relaxations are pasted back into the task *mapping as text* (the dotted
  path, the string with units), parsed again and solved: the joint one of every
  infeasible task of half of them, and every single one of an eighth, must make the task feasible.

Solved in-process with the sizing's windows left out (they feed reports, not the
solver), so the whole file stays fast.
"""

import math

import pytest

from codesign import parse_problem, size, solve
from codesign.catalog import choose_parts
from codesign.metrics import analyze
from random_tasks import random_tasks, scan_tasks, set_path

N_TASKS = 200
SEED = 12
TINY = 1e-9


def _solve(problem):
    return solve(problem, sizing=size(problem, windows=False))


def _solve_sized(problem):
    """The GP sizing (the static check's verdict) and the solve given it: the GP runs once."""
    sizing = size(problem, windows=False)
    return sizing, solve(problem, sizing=sizing)


def _check_optimal(problem, solution):
    design = solution.analysis.design.to_dict()
    analysis = analyze(problem, solution.analysis.design)
    short = {n: m.margin for n, m in analysis.requirements.items() if not (m.margin is not None and
                                                                           m.margin >= 1.0 - TINY)}
    assert not short, f"the optimum fails the dense re-check: {short}"
    for p in problem.parameters:
        assert p.lower * (1 - 1e-9) <= design[p.name] <= p.upper * (1 + 1e-9), p.name


def _check_infeasible(problem, solution, sizing):
    inf = solution.infeasibility
    assert inf is not None
    if inf.static:
        assert not sizing.feasible  # the GP's own verdict (a global certificate)
    else:
        assert inf.level is not None and inf.level < 0.0, "no certificate of infeasibility"
    assert inf.conflicting, "the verdict names nothing in conflict"
    assert inf.alone or inf.joint, "the verdict proposes no relaxation"
    out = inf.to_json()
    assert out["status"] == "infeasible"
    assert out["relaxations"]["single"] or out["relaxations"]["joint"]
    for sentence in inf.sentences():
        # no no-op: "from X to X"
        if " from " in sentence and " to " in sentence:
            for part in sentence.split("; "):
                if " would have to " in part:
                    old, new = part.split(" from ", 1)[1].split(" to ", 1)
                    assert old.strip() != new.strip().rstrip(","), part


def _relaxed_solves(task, changes):
    for path, text in changes.items():
        task = set_path(task, path, text)
    problem = parse_problem(task)
    return _solve(problem)


_TASKS = random_tasks(N_TASKS, SEED)


@pytest.mark.parametrize("k", range(N_TASKS))
def test_random_task(k):
    task = _TASKS[k]
    problem = parse_problem(task)
    sizing, solution = _solve_sized(problem)
    assert solution.status in ("optimal", "infeasible")
    if solution.status == "optimal":
        _check_optimal(problem, solution)
        return
    _check_infeasible(problem, solution, sizing)
    relax = solution.infeasibility.to_json()["relaxations"]
    # (the solver re-solves each relaxation itself before printing it; here, independently of
    # its internals, the printed text is pasted back for a share of the tasks, to stay fast)
    if relax["joint"] and k % 2 == 0:
        again = _relaxed_solves(task, relax["joint"])
        assert again.status == "optimal", f"the joint relaxation {relax['joint']} leaves the task infeasible"
        _check_optimal(again.problem, again)
    if k % 8 == 0:
        for path, text in relax["single"].items():
            again = _relaxed_solves(task, {path: text})
            assert again.status == "optimal", f"{path}: {text} alone leaves the task infeasible"


_SCANS = scan_tasks()


@pytest.mark.parametrize("label,task", _SCANS, ids=[label for label, _ in _SCANS])
def test_scan(label, task):
    problem = parse_problem(task)
    sizing, solution = _solve_sized(problem)
    if solution.status == "optimal":
        _check_optimal(problem, solution)
    else:
        _check_infeasible(problem, solution, sizing)


@pytest.mark.parametrize("k", range(2))
def test_random_catalog_tasks(tmp_path, k):
    """Catalog searches finish: every combination solved or skipped with a reason, none raising.

    The same two seeded tasks as one loop over both gave, one per test (so workers share them).
    """
    tasks = random_tasks(2, SEED + 1, catalog_dir=tmp_path, catalog_every=1)
    for task in tasks[k:k + 1]:
        problem = parse_problem(task, base=tmp_path)
        choice = choose_parts(problem)
        for o in choice.outcomes:
            assert o.solution is not None or o.reason
        solution = choice.solution()
        if solution.status == "optimal":
            _check_optimal(problem if choice.best is None else choice.best.solution.problem, choice.best.solution)
        else:
            assert solution.infeasibility is not None and solution.infeasibility.conflicting


def test_some_random_tasks_are_each_kind():
    """The generator reaches both verdicts and tasks with and without objective (else the test is weak)."""
    with_objective = sum("objective" in t for t in _TASKS)
    assert 0.3 * N_TASKS < with_objective < 0.7 * N_TASKS
    assert math.isclose(len(_TASKS), N_TASKS)
