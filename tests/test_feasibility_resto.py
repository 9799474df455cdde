"""The feasibility phase's Latin hypercube starts stopped when lost in restoration, as the first
leximin stage's are (codesign.stages._feasibility with ``hypercube``, issue 17), against the same
phase under IPOPT's default options (every start on the cold solver, an iteration limit continued
once).  On an infeasible variant of the completed plant (a 5 kN/m impedance ceiling with a 121.64 Hz
valve, a point of the benchmarks' sweep), where hypercube starts wander through restoration for
hundreds of iterations:

* the verdict, the best level and the closest design are the default phase's (to rounding);
* the distinct end points the diagnosis asks its questions from are the default phase's, in order;
* every start that converges with the cap converges by default to the same point, and a start the
  cap loses is either lost by default too or ends where another start ends;
* the capped phase spends fewer IPOPT iterations (1577 against 1894 when written), and at least one
  start ends otherwise than by default.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from shared import Iterations

from codesign import parse_problem, size
from codesign.diagnosis_screen import distinct
from codesign.nlp import CoDesignNLP
from codesign.optimize import _starts
from codesign.stages import _feasibility

FULL = Path("problems/mit_leglab_full.yaml")
# One worker runs every test of this file: the module fixture (both phases, ~9 s) is computed once.
pytestmark = pytest.mark.xdist_group("test_feasibility_resto:phases")


@pytest.fixture(scope="module")
def phases():
    task = yaml.safe_load(FULL.read_text())
    task["requirements"]["impedance"]["max"] = "5 kN/m"
    task["design"]["valve_bandwidth"] = "121.64 Hz"
    problem = parse_problem(task, str(FULL), "variant", base=FULL.parent)
    nlp = CoDesignNLP(problem)
    starts = _starts(nlp, size(problem))
    capped_flags = [k > 0 for k in range(len(starts))]  # as codesign.optimize._optimise asks
    cold, capped = nlp.solver, nlp.hypercube_solver()
    out = {}
    run = nlp.run
    try:
        for route, flags in (("default", ()), ("capped", capped_flags)):
            counters = (Iterations(cold), Iterations(capped))
            nlp.solver, nlp._warm_solver["hypercube"] = counters
            runs = []

            def recorded(*args, **kwargs):  # each start's run, in start order (in turn here)
                runs.append(run(*args, **kwargs))
                return runs[-1]

            nlp.run = recorded
            found = _feasibility(nlp, starts, hypercube=flags)
            out[route] = (found, sum(c.iters for c in counters), runs)
    finally:
        nlp.solver, nlp._warm_solver["hypercube"] = cold, capped
        del nlp.run
    return nlp, out


def test_the_verdict_level_and_closest_design_are_the_defaults(phases):
    nlp, out = phases
    (d, _, _), (c, _, _) = out["default"], out["capped"]
    n = nlp.n_free
    assert d[0] < 0.0 and c[0] < 0.0  # infeasible either way
    assert math.isclose(c[0], d[0], rel_tol=1e-9, abs_tol=1e-9)
    assert np.allclose(c[1][:n], d[1][:n], rtol=1e-6, atol=1e-8)


def test_the_diagnosis_asks_from_the_same_ends(phases):
    nlp, out = phases
    d_ends, c_ends = distinct(list(out["default"][0][5])), distinct(list(out["capped"][0][5]))
    assert len(d_ends) >= 2  # more than one local end: the comparison is about something
    assert len(c_ends) == len(d_ends)
    for x, y in zip(c_ends, d_ends):
        assert np.allclose(x, y, rtol=0.0, atol=1e-6)


def test_each_start_converges_as_by_default_or_is_lost_where_nothing_is_lost(phases):
    nlp, out = phases
    d_runs, c_runs = out["default"][2], out["capped"][2]
    d_solved = [r[2] for r in d_runs if r[0]]
    for d, c in zip(d_runs, c_runs):
        if c[0]:
            assert d[0] and np.allclose(c[2], d[2], rtol=0.0, atol=1e-6)
        elif d[0]:  # lost by the cap only: its end is another start's
            others = [x for x in d_solved if x is not d[2]]
            assert any(np.allclose(d[2], x, rtol=0.0, atol=1e-6) for x in others)


def test_the_cap_stops_a_start_and_saves_iterations(phases):
    _, out = phases
    d_runs, c_runs = out["default"][2], out["capped"][2]
    assert any(c[1] != d[1] or not np.array_equal(c[2], d[2]) for d, c in zip(d_runs, c_runs))
    assert out["capped"][1] < out["default"][1], (out["capped"][1], out["default"][1])
