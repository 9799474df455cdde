"""The report's front solver built beside the first leximin stage's runs (issue 17:
codesign.parallel.meanwhile, codesign.nlp_structure.prebuild_report).

Every check compares against the route without it:

* a job given to :func:`codesign.parallel.meanwhile` runs once, in this process, while forked children
  take the runs, which are the runs solved in turn, to the bit; not after its block, not without forks;
* the solver built ahead is the one the report's front, its warm variant and the spring window take
  (the same object: no second build), on the paper's model and on the completed plant (whose key holds
  the references' sign), and the fronts solved on it are those solved on a solver built after the solve;
* ``solve`` with its report (and without) writes the files of the one-process route;
* a robust solve builds its report's front solver on its final scenarios beside its last round's runs,
  the one the report then finds built, and answers as without it.
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from codesign import load_problem, parallel, size, solve
from codesign.nlp import CoDesignNLP
from codesign.nlp_structure import (
    BUILT,
    prebuild_report,
    report_rows,
    shared_window_rows,
    window_rows,
)
from codesign.optimize import _starts

ROOT = Path(__file__).resolve().parents[1]
PROTOTYPE = "problems/mit_leglab_prototype.yaml"
FULL = "problems/mit_leglab_full.yaml"

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the children are forked (Linux)")


@pytest.fixture
def forking(monkeypatch):
    """Runs shared out with forked children whatever the load, as from a command's single-threaded process."""
    monkeypatch.setenv(parallel.ENV, "2")
    monkeypatch.setattr(threading, "active_count", lambda: 1)


def _calls(problem):
    nlp = CoDesignNLP(problem)
    a, b = nlp.base_ab()
    a[:] = [1.0 if nlp.real(j) else 0.0 for j in range(nlp.n_req)]
    return nlp, [((x0, a, b), {}) for x0 in _starts(nlp, size(problem))]


def _same_runs(got, want):
    assert len(got) == len(want)
    for g, w in zip(got, want):
        assert g[:2] == w[:2]
        for x, y in zip(g[2:], w[2:]):
            assert np.array_equal(np.asarray(x), np.asarray(y))


def test_a_meanwhile_job_runs_once_here_beside_the_forked_runs_which_are_those_in_turn(forking):
    problem = load_problem(PROTOTYPE)
    nlp, calls = _calls(problem)
    in_turn = [CoDesignNLP(problem).run(*args, **kw) for args, kw in calls]
    ran = []
    with parallel.meanwhile(lambda: ran.append(os.getpid()) or prebuild_report(problem)):
        first = parallel.run_all(nlp, calls)
        again = parallel.run_all(nlp, calls)
    assert ran == [os.getpid()]  # once, in this process
    _same_runs(first, in_turn)
    _same_runs(again, in_turn)
    with parallel.meanwhile(lambda: ran.append("late")):
        pass
    parallel.run_all(nlp, calls)
    assert ran == [os.getpid()]  # nothing left behind by a block


def test_no_job_runs_where_nothing_is_forked(monkeypatch):
    monkeypatch.setenv(parallel.ENV, "1")
    problem = load_problem(PROTOTYPE)
    nlp, calls = _calls(problem)
    ran = []
    with parallel.meanwhile(lambda: ran.append(1)):
        parallel.run_all(nlp, calls)
    assert ran == []


def _front(front):
    return ([p.values for p in front.points], [tuple(p.analysis.metrics.items()) for p in front.points],
            front.solves, front.hypervolume)


def test_the_fronts_on_the_solver_built_ahead_are_those_on_one_built_after():
    from codesign.review import fronts

    problem = load_problem(PROTOTYPE)
    solution = solve(problem)
    BUILT.clear()
    after = [_front(f) for f in fronts(solution) if f is not None]
    BUILT.clear()
    prebuild_report(problem)
    ahead = BUILT[next(k for k in BUILT)][0]["solver"]
    nlp = CoDesignNLP(problem, report_rows(problem, solution.sizing))  # the front's, valued from the sizing
    assert nlp.solver is ahead and "warm" in nlp._warm_solver  # no second build of either
    assert [_front(f) for f in fronts(solution) if f is not None] == after


def test_the_completed_plants_front_and_window_take_the_solver_built_ahead():
    problem = load_problem(FULL)
    sizing = size(problem)
    BUILT.clear()
    prebuild_report(problem)
    assert len(BUILT) == 1
    ahead = next(iter(BUILT.values()))[0]["solver"]
    front = CoDesignNLP(problem, report_rows(problem, sizing))
    refs = tuple(sizing.windows["spring_rate"])
    window = CoDesignNLP(problem, shared_window_rows(problem, sizing, window_rows(problem, refs)))
    assert front.solver is ahead and window.solver is ahead and len(BUILT) == 1
    assert not np.array_equal(front._q, CoDesignNLP(problem, report_rows(problem))._q)  # the values differ


_TASK_CMD = [sys.executable, "-m", "codesign", "solve", PROTOTYPE]


# With the report only: design.json's window without it is tests/test_window_beside.py's (suite time).
@pytest.mark.parametrize("extra", [[]])
def test_solve_writes_the_files_of_the_one_process_route(tmp_path, extra):
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env.update(PYTHONPATH=str(ROOT), SOURCE_DATE_EPOCH="0")
    outs = {}
    for fork in ("0", "1"):
        out = tmp_path / fork
        proc = subprocess.run([*_TASK_CMD, *extra, "-o", str(out)], capture_output=True, text=True, cwd=ROOT,
                              env={**env, "CODESIGN_FORK": fork, parallel.ENV: "1" if fork == "0" else "2"},
                              timeout=300, check=False)
        assert proc.returncode == 0, proc.stderr
        outs[fork] = out
    for name in ("design.json", "report.md") if not extra else ("design.json",):
        assert (outs["1"] / name).read_bytes() == (outs["0"] / name).read_bytes(), name


@pytest.mark.parametrize("ready", [False, True])
def test_a_job_runs_while_the_sizing_child_answers_not_once_it_has(monkeypatch, ready):
    from codesign import sizing_child

    monkeypatch.setattr(threading, "active_count", lambda: 1)
    problem = load_problem(PROTOTYPE)
    want = sizing_child._here("size", (problem,), {})
    assert sizing_child.start(fork=True)
    try:
        monkeypatch.setattr(sizing_child.SizingServer, "ready", lambda self, n: ready)
        ran = []
        with parallel.meanwhile(lambda: ran.append(os.getpid())):
            got = sizing_child.later(problem)()
            sizing_child.later(problem)()  # once only
    finally:
        sizing_child.stop()
    assert ran == ([] if ready else [os.getpid()])
    assert got == want


def test_a_window_of_its_own_takes_the_solver_built_ahead_too():
    """The hopping leg's window has an NLP of its own (a duty cycle's front does not carry its rows):
    built ahead beside the front's, the one both window ends take."""
    from codesign.nlp_structure import shared_front_extra

    problem = load_problem("problems/hopping_leg.yaml")
    assert not shared_front_extra(problem, problem.pareto_objectives, None)
    sizing = size(problem)
    BUILT.clear()
    prebuild_report(problem)
    assert len(BUILT) == 2
    solvers = {id(entry[0]["solver"]) for entry in BUILT.values()}
    refs = tuple(sizing.windows["spring_rate"])
    window = CoDesignNLP(problem, shared_window_rows(problem, sizing, window_rows(problem, refs)))
    front = CoDesignNLP(problem, report_rows(problem, sizing))
    assert {id(window.solver), id(front.solver)} == solvers and len(BUILT) == 2


def test_the_jobs_left_when_the_answer_comes_run_beside_the_first_forked_runs(monkeypatch, forking):
    from codesign import sizing_child

    problem = load_problem(PROTOTYPE)
    nlp, calls = _calls(problem)
    in_turn = [CoDesignNLP(problem).run(*args, **kw) for args, kw in calls]
    assert sizing_child.start(fork=True)
    try:
        answers = iter([False, True])  # not there before the first job, there before the second
        monkeypatch.setattr(sizing_child.SizingServer, "ready", lambda self, n: next(answers, True))
        ran = []
        with parallel.meanwhile(lambda: ran.append("first"), lambda: ran.append("second")):
            sizing_child.later(problem)()
            assert ran == ["first"]
            got = parallel.run_all(nlp, calls)
    finally:
        sizing_child.stop()
    assert ran == ["first", "second"]
    _same_runs(got, in_turn)


def test_a_robust_solve_builds_its_reports_front_solver_beside_its_runs(monkeypatch, forking):
    """``robust.solve(..., ahead=True)`` (``solve`` with its report): the report's robust front solver on
    the final scenarios is built while the last round's multi-start runs, so the report finds it built;
    the answer is that of the solve without it, to the bit."""
    from codesign import robust
    from codesign.robust_front import _prebuild

    problem = load_problem("problems/quadruped_knee_toleranced.yaml")
    BUILT.clear()
    plain = robust.solve(problem)
    BUILT.clear()
    built = []
    real = CoDesignNLP._build

    def build(self):
        built.append(tuple(sorted(self.virtual)))
        return real(self)

    monkeypatch.setattr(CoDesignNLP, "_build", build)
    ahead = robust.solve(problem, ahead=True)
    fronts = [v for v in built if v]
    assert len(fronts) == 1 and all(name.startswith("objective.") for name in fronts[0])
    before = len(built)
    _prebuild(problem, ahead.robust.coords)  # what the report's fronts ask first
    assert len(built) == before  # found built
    assert ahead.status == plain.status == "optimal"
    assert ahead.analysis.design.to_dict() == plain.analysis.design.to_dict()
    assert dict(ahead.levels) == dict(plain.levels) and ahead.robust.coords == plain.robust.coords
