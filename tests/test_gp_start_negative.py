"""A cold first leximin stage whose GP start meets no design (IPOPT solves it, at a negative level)
hands the task to the feasibility phase at once (codesign.stages._Stager, issue 17), as it does where
that start fails outright; the hypercube's eight starts are not spent on the stage.

* On the paper's model at 300 N/m with the 80 Hz valve (a dynamic conflict): the GP start's first stage
  is negative, and so is every one of the other eight starts' (each run here on its own): they could
  not have met a design, so the verdict is the feasibility phase's as before.  The solve is infeasible,
  with the stage run from the GP's start alone; forked, the eight started beside it are never taken,
  and the answer, the solve count included, is the one in turn.
* Where the GP start is made to meet no design on a feasible task (its first-stage run reported at a
  negative level), the leximin restarts from the feasibility phase's point with every start, and
  reaches the optimum of the plain solve.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from codesign import load_problem, nlp_structure, parallel, parse_problem
from codesign.nlp import CoDesignNLP
from codesign.optimize import _starts, solve
from codesign.sizing import size
from codesign.stages import _Stager
from test_runs_beside import _answer, spied  # noqa: F401 - the fixture

PROTOTYPE = Path("problems/mit_leglab_prototype.yaml")


def _conflict():
    data = yaml.safe_load(PROTOTYPE.read_text(encoding="utf-8"))
    data["requirements"]["impedance"] = {"max": "300 N/m", "up_to": "3 Hz"}
    data["design"]["valve_bandwidth"] = "80 Hz"
    return parse_problem(data, source="conflict.yaml", base=PROTOTYPE.parent)


def _first_stage_runs(monkeypatch):
    """The starts of every cold first-stage run (``lam`` None, the GP's or a hypercube's), in order."""
    real = CoDesignNLP.run
    seen = []

    def run(self, x0, a, b, **kw):
        if "lam" in kw and kw["lam"] is None:
            seen.append(x0)
        return real(self, x0, a, b, **kw)

    monkeypatch.setattr(CoDesignNLP, "run", run)
    return seen


def test_every_start_of_the_conflict_meets_no_design():
    problem = _conflict()
    sizing = size(problem)
    assert sizing.feasible  # not a static conflict: the NLP decides
    nlp = CoDesignNLP(problem)
    starts = _starts(nlp, sizing)
    stager = _Stager(nlp, dict(problem.weights), starts)
    levels = []
    for x0 in starts:
        got = stager.first_level(x0)
        levels.append(-math.inf if got is None else float(got[0][nlp.n_free]))
    assert len(levels) == 9 and max(levels) < 0.0, levels
    assert levels[0] > -math.inf  # the GP start is solved, at a negative level: not a failed run


def test_the_conflict_spends_only_the_gp_start_on_the_first_stage(monkeypatch, spied):  # noqa: F811
    problem = _conflict()
    seen = _first_stage_runs(monkeypatch)
    monkeypatch.setenv(parallel.ENV, "1")
    nlp_structure.BUILT.clear()
    in_turn = solve(problem)
    assert in_turn.status == "infeasible" and in_turn.infeasibility.sentences()
    starts = _starts(CoDesignNLP(problem), size(problem))
    assert len(seen) == 1 and np.array_equal(seen[0], starts[0])
    monkeypatch.setenv(parallel.ENV, "3")
    nlp_structure.BUILT.clear()
    shared = solve(problem)
    assert spied[0] == (9, 1)  # the eight beside the GP start ended, never taken
    assert _answer(shared) == _answer(in_turn)


def test_a_feasible_task_restarts_from_the_feasibility_phase_to_the_same_optimum(monkeypatch):
    problem = load_problem(PROTOTYPE)
    monkeypatch.setenv(parallel.ENV, "1")
    plain = solve(problem)
    target = _starts(CoDesignNLP(problem), size(problem))[0]
    real = CoDesignNLP.run
    hit = []

    def run(self, x0, a, b, **kw):
        ok, status, x, *rest = real(self, x0, a, b, **kw)
        if "lam" in kw and kw["lam"] is None and np.array_equal(x0, target) and ok:
            hit.append(x[self.n_free])
            x = x.copy()
            x[self.n_free] = -0.05  # reported as meeting no design
        return ok, status, x, *rest

    monkeypatch.setattr(CoDesignNLP, "run", run)
    nlp_structure.BUILT.clear()
    got = solve(problem)
    assert hit and hit[0] > 0.0  # the GP start did meet a design: the restart is the test's doing
    assert got.status == plain.status == "optimal"
    for name, value in plain.analysis.design.to_dict().items():
        assert math.isclose(got.analysis.design.to_dict()[name], value, rel_tol=1e-5), name
    for name, level in plain.levels.items():
        assert math.isclose(got.levels[name], level, rel_tol=1e-6, abs_tol=1e-8), name
