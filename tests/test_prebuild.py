"""Builds made in the solve's wait for its GP (codesign.prebuild, issue 17): the NLPs the report asks for later.

The reference is the NLP the report builds itself, afresh (the structure cache emptied): the one made
ahead must be the very solver the report's front and window then use (a cache hit), built from the same
expressions as the fresh one; where no sizing child serves (no wait) nothing is made ahead, a build
registered for another task is left alone, and a build that raises is dropped (made, and raising, where
it is needed).  The command's files with the builds made ahead are byte-identical to main's (checked by
hand on the hopping leg, CODESIGN_FORK=0 and 1; tests/test_duty*.py check the report's numbers).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from codesign import duty_review, nlp_structure, prebuild, sizing_child
from codesign.nlp import CoDesignNLP
from codesign.nlp_structure import front_rows, window_rows
from codesign.spec import load_problem

ROOT = Path(__file__).resolve().parents[1]
HOP = ROOT / "problems" / "hopping_leg.yaml"


@pytest.fixture
def waiting(monkeypatch):
    """As in a command whose sizing child has not answered yet."""
    monkeypatch.setattr(sizing_child, "active", lambda: True)
    monkeypatch.setattr(prebuild, "_answered", lambda: False)
    prebuild.clear()
    yield
    prebuild.clear()


def _graph(nlp):
    return str(nlp._nlp["g"]), nlp.solver.get_function("nlp_hess_l").n_nodes(), tuple(nlp.lbg), tuple(nlp.ubg)


def test_the_front_and_window_built_ahead_are_those_the_report_uses(waiting):
    problem = load_problem(HOP)
    nlp_structure.BUILT.clear()
    assert duty_review.front_prebuild(problem)
    assert prebuild.pending() == 2 and prebuild.run(problem) == 2 and prebuild.pending() == 0
    objectives = tuple(problem.pareto_objectives)
    ahead_front = CoDesignNLP(problem, front_rows(problem, objectives, [3.0, 7.0]))  # other references: values
    ahead_window = CoDesignNLP(problem, window_rows(problem, (1e4, 1e6)))
    assert ahead_front.solver is CoDesignNLP(problem, front_rows(problem, objectives)).solver
    assert ahead_front._warm_solver  # the warm-start variant the front's points solve on, made too
    nlp_structure.BUILT.clear()
    fresh_front = CoDesignNLP(problem, front_rows(problem, objectives, [3.0, 7.0]))
    fresh_window = CoDesignNLP(problem, window_rows(problem, (1e4, 1e6)))
    nlp_structure.BUILT.clear()
    assert fresh_front.solver is not ahead_front.solver
    assert _graph(ahead_front) == _graph(fresh_front)
    assert _graph(ahead_window) == _graph(fresh_window)
    assert {k: list(v) for k, v in ahead_front.extra.items()} == {k: list(v) for k, v in fresh_front.extra.items()}


def test_nothing_is_made_without_a_wait_nor_for_another_task(monkeypatch):
    problem = load_problem(HOP)
    prebuild.clear()
    made = []
    prebuild.later(problem, lambda: made.append(1))
    assert prebuild.run(load_problem(HOP)) == 0 and prebuild.pending() == 1  # another Problem: left
    monkeypatch.setattr(sizing_child, "active", lambda: False)
    assert prebuild.run(problem) == 0 and prebuild.pending() == 0 and made == []  # no sizing child: dropped


def test_a_build_that_raises_is_dropped_and_the_wait_ends_the_rest(waiting, monkeypatch):
    problem = load_problem(HOP)
    made = []
    prebuild.later(problem, lambda: 1 / 0)
    prebuild.later(problem, lambda: made.append("second"))
    prebuild.later(problem, lambda: made.append("third"))
    answered = iter([False, True])
    monkeypatch.setattr(prebuild, "_answered", lambda: next(answered))
    assert prebuild.run(problem) == 1  # the first raised (dropped), the second made, then the answer came
    assert made == ["second"] and prebuild.pending() == 0


def test_only_a_duty_cycle_front_of_its_own_is_built_ahead():
    prebuild.clear()
    assert not duty_review.front_prebuild(load_problem(ROOT / "problems" / "mit_leglab_prototype.yaml"))
    assert prebuild.pending() == 0
