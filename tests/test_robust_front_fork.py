"""The worst-case front's cut routes against the uncut ones, to the bit (issue 17).

With its later ends and upper half in a forked child:

``codesign pareto`` on a toleranced task solves each round's front with ``parallel_ends``
(:func:`codesign.robust_front.robust_front`): the child solves end 1 and walks the upper half of
the ε-chain (:mod:`codesign.pareto_ends`, :mod:`codesign.pareto_chain`).  The check is against the
same front solved in one process (``parallel_ends=False``): every point's worst-case values, its
design, its metrics, the solve count and the hypervolume are equal to the bit, and the child's
half was the one taken.

From a known design (the report's fronts, from the recommendation) with its solver's multi-start
starts deferred until read (:data:`codesign.robust_front.DEFER_STARTS`): against the solver built
as :func:`codesign.pareto.pareto_front` builds it, equal to the bit, whether the starts are never
read (the feasibility phase skipped) or read after a solve from the design failed.
"""

from __future__ import annotations

from pathlib import Path

import shared

from codesign import load_problem, pareto, pareto_ends
from codesign import robust_front as rf
from codesign.robust_front import robust_front

ROOT = Path(__file__).resolve().parents[1]

#: The scenarios the knee's robust solve imposes (box coordinates), so that no robust solve runs here.
SCENARIOS = (
    {"spring_rate": 0.5, "valve_rated_flow": 0.5, "supply_pressure": 1.0, "valve_time_constant": 4 / 15},
    {"spring_rate": 0.0, "valve_rated_flow": 0.0, "supply_pressure": 0.0, "valve_time_constant": 0.0},
    {"spring_rate": 0.0, "valve_rated_flow": 0.0, "supply_pressure": 1.0, "valve_time_constant": 0.0},
    {"spring_rate": 0.0, "valve_rated_flow": 0.0, "supply_pressure": 1.0, "valve_time_constant": 1.0},
    {"spring_rate": 1.0, "valve_rated_flow": 0.0, "supply_pressure": 0.0, "valve_time_constant": 0.0},
    {"spring_rate": 1.0, "valve_rated_flow": 1.0, "supply_pressure": 0.0, "valve_time_constant": 1.0},
)


#: The knee's robust design (the recommendation its report's fronts start from).
DESIGN = {"spring_rate": 909089.9991751078, "piston_area": 0.0001736112847080773, "supply_pressure": 16e6,
          "valve_rated_flow": 0.00013333333335950544, "valve_time_constant": 0.0006366197723675814,
          "kappa": 3.2523401722845295, "I": 0.6653898863841319, "sensor_resolution": 2e-06}


def _numbers(front):
    return ([p.values for p in front.points], [tuple(p.design.items()) for p in front.points],
            [tuple(p.analysis.metrics.items()) for p in front.points], front.solves, front.hypervolume)


def test_forked_worst_case_front_is_the_one_process_front_to_the_bit(monkeypatch):
    problem = load_problem(ROOT / "problems" / "quadruped_knee_toleranced.yaml")
    alone = robust_front(problem, points=8, scenarios=SCENARIOS, samples=20)
    monkeypatch.setenv(pareto_ends.ENV, "1")  # fork whatever the load
    walked = shared.watch_walked(monkeypatch)
    forked = robust_front(problem, points=8, scenarios=SCENARIOS, samples=20, parallel_ends=True)
    assert len(alone.points) >= 3
    assert _numbers(forked) == _numbers(alone)
    assert walked and all(walked)  # the child's half taken, not walked again here


def _from_design(problem, monkeypatch, defer):
    monkeypatch.setattr(rf, "DEFER_STARTS", defer)
    found = []
    real = pareto._nlp_start

    def spy(*args):
        found.append(1)
        return real(*args)

    monkeypatch.setattr(pareto, "_nlp_start", spy)
    front = robust_front(problem, points=8, scenarios=SCENARIOS, samples=20, start=DESIGN)
    return _numbers(front), len(found)


def test_deferred_starts_are_the_built_solvers_front_to_the_bit(monkeypatch):
    problem = load_problem(ROOT / "problems" / "quadruped_knee_toleranced.yaml")
    built, ran = _from_design(problem, monkeypatch, False)
    deferred, ran_deferred = _from_design(problem, monkeypatch, True)
    assert len(built[0]) >= 3
    assert deferred == built
    assert ran == 1 and ran_deferred == 0  # the feasibility phase skipped: nothing read the starts


def test_deferred_starts_read_after_a_failed_start_are_the_constructors(monkeypatch):
    """End 0's solve from the design fails (made to): its multi-start reads the starts, found then on
    the slots the solver was built with, the NLP's state put back, so the front is the built solver's."""
    problem = load_problem(ROOT / "problems" / "quadruped_knee_toleranced.yaml")
    real = pareto._FrontSolver.maximise
    calls = []

    def first_fails(self, k, holds, x0s, warm=False, guess=None):
        calls.append(k)
        if len(calls) == 1:  # end 0 from the design
            return None
        return real(self, k, holds, x0s, warm, guess)

    monkeypatch.setattr(pareto._FrontSolver, "maximise", first_fails)
    built, ran = _from_design(problem, monkeypatch, False)
    calls.clear()
    deferred, ran_deferred = _from_design(problem, monkeypatch, True)
    assert len(built[0]) >= 3
    assert deferred == built
    assert ran == ran_deferred == 1
