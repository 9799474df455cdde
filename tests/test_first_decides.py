"""The first leximin stage's GP start solved beside the other starts (codesign.parallel.run_all's
``first_decides``, issue 17), against the route in turn (``CODESIGN_THREADS=1``: the GP start, then the
others only where it solved):

* where the first run says go on, the runs, the solve count and the last bound multipliers are those
  of the runs in turn, to the bit; where it says stop (or raises), the first run alone comes back,
  counted alone, its multipliers the last, and no child is left running;
* a solve whose GP start fails (the feasibility phase then decides) is the solve in turn, to the bit.
"""

from __future__ import annotations

import os
import threading

import numpy as np
import pytest
import shared

from codesign import load_problem, parallel, size, solve
from codesign.nlp import CoDesignNLP
from codesign.optimize import _starts

PROTOTYPE = "problems/mit_leglab_prototype.yaml"


@pytest.fixture
def forks(monkeypatch):
    pids = shared.fork_spy(monkeypatch)
    monkeypatch.setenv(parallel.ENV, "3")
    return pids


@pytest.fixture(scope="module")
def setup():
    problem = load_problem(PROTOTYPE)
    nlp = CoDesignNLP(problem)
    a, b = nlp.base_ab()
    a[:] = [1.0 if nlp.real(j) else 0.0 for j in range(nlp.n_req)]
    return problem, [((x0, a, b), {"lam": None}) for x0 in _starts(nlp, size(problem))]


def _same(got, want):
    assert len(got) == len(want)
    for g, w in zip(got, want):
        assert g[:2] == w[:2]
        for x, y in zip(g[2:], w[2:]):
            assert np.array_equal(np.asarray(x), np.asarray(y))


@pytest.mark.parametrize("go_on", [True, False])
def test_the_runs_and_counters_are_those_in_turn(setup, forks, go_on):
    problem, calls = setup
    fresh = CoDesignNLP(problem)
    in_turn = [fresh.run(*args, **kw) for args, kw in (calls if go_on else calls[:1])]
    nlp = CoDesignNLP(problem)
    seen = []
    got = parallel.run_all(nlp, calls, first_decides=lambda run: seen.append(run) or go_on)
    assert len(forks) == 2 and len(seen) == 1
    _same(got, in_turn)
    assert nlp.solves == fresh.solves
    assert np.array_equal(nlp.last_lam_x, fresh.last_lam_x)
    for pid in forks:  # ended and reaped, whether read or not
        with pytest.raises(ChildProcessError):
            os.waitpid(pid, os.WNOHANG)


def test_the_first_run_raising_raises_and_leaves_no_child(setup, forks, monkeypatch):
    problem, calls = setup
    target, real = calls[0][0][0], CoDesignNLP.run

    def run(self, x0, a, b, **kw):
        if np.array_equal(x0, target):
            raise RuntimeError("the GP start broke")
        return real(self, x0, a, b, **kw)

    monkeypatch.setattr(CoDesignNLP, "run", run)
    with pytest.raises(RuntimeError, match="the GP start broke"):
        parallel.run_all(CoDesignNLP(problem), calls, first_decides=lambda run: True)
    assert forks
    for pid in forks:
        with pytest.raises(ChildProcessError):
            os.waitpid(pid, os.WNOHANG)


def test_a_solve_whose_gp_start_fails_is_the_solve_in_turn(setup, monkeypatch):
    problem, calls = setup
    target, real = calls[0][0][0], CoDesignNLP.run
    failed = []

    def run(self, x0, a, b, **kw):  # the GP start of the first stage fails (as IPOPT's status says)
        out = real(self, x0, a, b, **kw)
        if kw.get("lam") is None and np.array_equal(x0, target) and not failed:
            failed.append(os.getpid())
            return (False, "Restoration_Failed", *out[2:])
        return out

    monkeypatch.setattr(CoDesignNLP, "run", run)
    monkeypatch.setenv(parallel.ENV, "1")
    in_turn = solve(problem)
    failed.clear()
    monkeypatch.setattr(threading, "active_count", lambda: 1)
    monkeypatch.setenv(parallel.ENV, "3")
    shared = solve(problem)
    assert failed  # it did fail, on this route too
    assert shared.to_json() == in_turn.to_json() and shared.solves == in_turn.solves


@pytest.mark.parametrize("go_on", [True, False])
def test_too_many_runs_to_fork_go_in_turn_as_the_first_decides(setup, forks, monkeypatch, go_on):
    from codesign import parallel_fork

    problem, calls = setup
    monkeypatch.setattr(parallel_fork, "_MAX_RUNS", 2)
    fresh = CoDesignNLP(problem)
    in_turn = [fresh.run(*args, **kw) for args, kw in (calls if go_on else calls[:1])]
    nlp = CoDesignNLP(problem)
    got = parallel.run_all(nlp, calls, first_decides=lambda run: go_on)
    assert not forks
    _same(got, in_turn)
    assert nlp.solves == fresh.solves
