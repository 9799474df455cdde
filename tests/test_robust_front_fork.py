"""The worst-case front with its later ends and upper half in a forked child (issue 17).

``codesign pareto`` on a toleranced task solves each round's front with ``parallel_ends``
(:func:`codesign.robust_front.robust_front`): the child solves end 1 and walks the upper half of
the ε-chain (:mod:`codesign.pareto_ends`, :mod:`codesign.pareto_chain`).  The check is against the
same front solved in one process (``parallel_ends=False``): every point's worst-case values, its
design, its metrics, the solve count and the hypervolume are equal to the bit, and the child's
half was the one taken.
"""

from __future__ import annotations

from pathlib import Path

from codesign import load_problem, pareto_ends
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


def _numbers(front):
    return ([p.values for p in front.points], [tuple(p.design.items()) for p in front.points],
            [tuple(p.analysis.metrics.items()) for p in front.points], front.solves, front.hypervolume)


def test_forked_worst_case_front_is_the_one_process_front_to_the_bit(monkeypatch):
    problem = load_problem(ROOT / "problems" / "quadruped_knee_toleranced.yaml")
    alone = robust_front(problem, points=8, scenarios=SCENARIOS, samples=20)
    monkeypatch.setenv(pareto_ends.ENV, "1")  # fork whatever the load
    walked = []
    real = pareto_ends.LaterEnds.walked

    def spy(self, fs):
        got = real(self, fs)
        walked.append(got is not None)
        return got

    monkeypatch.setattr(pareto_ends.LaterEnds, "walked", spy)
    forked = robust_front(problem, points=8, scenarios=SCENARIOS, samples=20, parallel_ends=True)
    assert len(alone.points) >= 3
    assert _numbers(forked) == _numbers(alone)
    assert walked and all(walked)  # the child's half taken, not walked again here
