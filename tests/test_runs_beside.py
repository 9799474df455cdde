"""Runs started beside the one that decides whether they are needed (:func:`codesign.parallel.run_all`'s
``first_decides``, forked by :func:`codesign.parallel_fork.run_forked`), against
the one-process route that runs them only when it needs them (``CODESIGN_THREADS=1``).

The cold first leximin stage runs the hypercube's starts beside the GP's; a sweep point's warm first
stage runs the cold probe beside its neighbour's start.  Every answer, and the NLP's counters, must be
those of the runs in turn — also where the first run fails (the later runs were not needed) — and the
speculative route must have been the one taken.
"""

import os
import threading
from pathlib import Path

import numpy as np
import pytest
import yaml

from codesign import load_problem, nlp_structure, parallel, parallel_fork, parse_problem
from codesign.nlp import CoDesignNLP
from codesign.optimize import _starts, solve
from codesign.optimize_warm import solve_from
from codesign.sizing import size

PROTOTYPE = "problems/mit_leglab_prototype.yaml"


def _answer(solution):
    """Everything a Solution says, provenance aside, and its solve count."""
    out = solution.to_json()
    out.pop("provenance", None)
    return solution.status, dict(solution.levels), solution.solves, repr(out)


@pytest.fixture
def spied(monkeypatch):
    """Forked batches whose first run decides (how many runs were started, how many came back), forking
    as from a command's single-threaded process."""
    sizes = []
    real = parallel_fork.run_forked

    def run_forked(nlp, calls, workers, first_decides=None):
        done = real(nlp, calls, workers, first_decides)
        if done is not None and first_decides is not None:
            sizes.append((len(calls), len(done)))
        return done

    monkeypatch.setattr(parallel_fork, "run_forked", run_forked)
    monkeypatch.setattr(threading, "active_count", lambda: 1)
    return sizes


def _with(monkeypatch, threads, compute):
    monkeypatch.setenv(parallel.ENV, str(threads))
    nlp_structure.BUILT.clear()
    return compute()


def _gp_start_fails(monkeypatch, problem):
    """The first leximin stage fails from the GP's start (IPOPT's status): the feasibility phase decides."""
    nlp = CoDesignNLP(problem)
    target = _starts(nlp, size(problem))[0]
    real = CoDesignNLP.run
    hit = []

    def run(self, x0, a, b, **kw):
        if "lam" in kw and kw["lam"] is None and np.array_equal(x0, target):
            hit.append(os.getpid())
            _, _, *rest = real(self, x0, a, b, **kw)
            return False, "Restoration_Failed", *rest
        return real(self, x0, a, b, **kw)

    monkeypatch.setattr(CoDesignNLP, "run", run)
    return hit


def test_the_first_stage_beside_the_gp_start_is_the_one_in_turn(monkeypatch, spied):
    problem = load_problem(PROTOTYPE)
    in_turn = _with(monkeypatch, 1, lambda: solve(problem))
    assert not spied
    shared = _with(monkeypatch, 3, lambda: solve(problem))
    assert spied and spied[0] == (9, 9)  # the GP's start and the hypercube's eight, at once
    assert _answer(shared) == _answer(in_turn)


def test_where_the_gp_start_fails_the_runs_beside_it_are_not_taken(monkeypatch, spied):
    problem = load_problem(PROTOTYPE)
    hit = _gp_start_fails(monkeypatch, problem)
    in_turn = _with(monkeypatch, 1, lambda: solve(problem))
    assert hit and in_turn.status == "optimal"  # restarted from the feasibility phase's point
    shared = _with(monkeypatch, 3, lambda: solve(problem))
    assert spied[0] == (9, 1)  # the eight beside the failed GP start ended, never taken
    assert _answer(shared) == _answer(in_turn)  # the solve count too


@pytest.mark.parametrize("impedance", ["8 kN/m", "300 N/m"])
def test_the_probe_beside_the_warm_start_is_the_one_in_turn(monkeypatch, spied, impedance):
    """At 8 kN/m the start (that task's own optimum) is kept; at 300 N/m (infeasible) it meets no
    design and the warm solve is refused, the probe beside it unused."""
    base = Path(PROTOTYPE)

    def task(ceiling):
        data = yaml.safe_load(base.read_text(encoding="utf-8"))
        data["requirements"]["impedance"] = {"max": ceiling, "up_to": "3 Hz"}
        return parse_problem(data, source="probe.yaml", base=base.parent)

    start = solve(task("8 kN/m")).analysis.design.to_dict()  # its own optimum: kept at 8 kN/m
    problem = task(impedance)
    in_turn = _with(monkeypatch, 1, lambda: solve_from(problem, start))
    spied.clear()
    shared = _with(monkeypatch, 3, lambda: solve_from(problem, start))
    if impedance == "8 kN/m":
        assert spied[0] == (2, 2)
        assert in_turn is not None and _answer(shared) == _answer(in_turn)
    else:
        assert spied[0] == (2, 1)  # the probe beside it ended, never taken
        assert in_turn is None and shared is None


def test_on_one_core_nothing_is_run_ahead(monkeypatch, spied):
    problem = load_problem(PROTOTYPE)
    in_turn = _with(monkeypatch, 1, lambda: solve(problem))
    assert not spied and in_turn.status == "optimal"
