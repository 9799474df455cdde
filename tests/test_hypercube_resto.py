"""The first leximin stage's Latin hypercube starts stopped when lost in restoration
(codesign.nlp._IPOPT_HYPERCUBE, issue 17), against the same starts under IPOPT's default options
(the cold solver, every iteration limit continued once): on the completed plant, where two of the
eight starts spent 200-243 successive iterations in restoration and then failed anyway,

* every start that reaches a solution by default reaches it with the cap, at the same level
  (the stage's best level is the default's to rounding) and the same design;
* every start that fails by default fails with the cap, after fewer iterations, in one run
  (a start stopped in restoration is not continued), and at least one of them is stopped so;
* with the cap, IPOPT reports such a stop as ``Maximum_Iterations_Exceeded`` before its
  iteration limit, which is what :meth:`codesign.nlp.CoDesignNLP.run` reads it by;
* on threads (the route where fork is not the platform's), each thread runs such a start on a capped
  solver of its own, to the same point as in turn.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from shared import Iterations

from codesign import load_problem, parallel, size
from codesign.nlp import _IPOPT, CoDesignNLP
from codesign.optimize import _starts
from codesign.stages import _Stager

FULL = "problems/mit_leglab_full.yaml"
# One worker runs every test of this file: the module fixture (every start twice) is computed once.
pytestmark = pytest.mark.xdist_group("test_hypercube_resto:runs")


@pytest.fixture(scope="module")
def runs():
    problem = load_problem(FULL)
    nlp = CoDesignNLP(problem)
    starts = _starts(nlp, size(problem))
    a, b = _Stager(nlp, dict(problem.weights), starts).ab({}, tuple(dict(problem.weights)))
    cold, capped = nlp.solver, nlp.hypercube_solver()
    out = {}
    try:
        for route in ("default", "capped"):
            out[route] = []
            for x0 in starts[1:]:
                counters = (Iterations(cold), Iterations(capped))
                nlp.solver, nlp._warm_solver["hypercube"] = counters
                before = nlp.solves
                ok, status, x, *_ = nlp.run(x0, a, b, hypercube=route == "capped")
                out[route].append((ok, status, x, nlp.solves - before, sum(c.iters for c in counters)))
    finally:
        nlp.solver, nlp._warm_solver["hypercube"] = cold, capped
    return nlp, out, starts[1:], (a, b)


def test_a_start_solved_by_default_is_solved_with_the_cap_at_the_same_optimum(runs):
    nlp, out, _, _ = runs
    n = nlp.n_free
    solved = [(d, c) for d, c in zip(out["default"], out["capped"]) if d[0]]
    assert len(solved) >= 4  # the comparison is about something
    for d, c in solved:
        assert c[0], c[1]
        assert math.isclose(c[2][n], d[2][n], rel_tol=1e-9, abs_tol=1e-9)
        assert np.allclose(c[2][:n], d[2][:n], rtol=1e-6, atol=1e-8)
    best = max(d[2][n] for d, _ in solved)
    assert math.isclose(max(c[2][n] for c in out["capped"] if c[0]), best, rel_tol=1e-9)


def test_a_start_lost_in_restoration_stops_early_and_is_not_continued(runs):
    _, out, _, _ = runs
    lost = [(d, c) for d, c in zip(out["default"], out["capped"]) if not d[0]]
    assert lost  # the completed plant's hypercube has starts that fail by default
    stopped = 0
    for d, c in lost:
        assert not c[0]
        assert c[4] < d[4], (d[1], d[4], c[1], c[4])
        if c[1] == "Maximum_Iterations_Exceeded":
            assert c[3] == 1 and c[4] < _IPOPT["ipopt.max_iter"]
            stopped += 1
    assert stopped >= 1
    assert sum(c[4] for _, c in lost) < 0.5 * sum(d[4] for d, _ in lost)


def test_on_threads_each_lost_start_is_capped_on_a_solver_of_its_own(runs):
    nlp, out, starts, (a, b) = runs
    lost = [k for k, d in enumerate(out["default"]) if not d[0]]
    calls = [((starts[k], a, b), {"hypercube": True}) for k in lost]
    threaded = CoDesignNLP(nlp.problem)  # the same structure: the cached build, its own counters
    done = parallel._run_threaded(threaded, calls, 2)
    for (got, _, solves), k in zip(done, lost):
        want = out["capped"][k]
        assert got[1] == want[1] and np.array_equal(got[2], want[2]) and solves == want[3]
    kept = threaded._warm_solver["threads:hypercube"]
    assert threaded.hypercube_solver() in kept and len({id(s) for s in kept}) == len(kept) <= 2
    assert not {id(s) for s in kept} & {id(s) for s in threaded._warm_solver.get("threads", [])}
