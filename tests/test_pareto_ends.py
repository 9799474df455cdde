"""A front's later ends solved in a forked child (codesign.pareto_ends, issue 17).

Every check compares against the sequential route of the same front (``parallel_ends=False``,
each end after the last in this process): the points' objective values, their metrics and
the solve count are equal to the bit

* when the child's answers are used (the common case: end 0 refines no grid);
* when end 0 did refine a grid (simulated: the child's answers are dropped, the later ends
  solved here);
* when the child dies without a word (its answers missing: the same fallback);

and the command's files are those of its one-process route (``CODESIGN_FORK=0``), byte for byte.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import shared

from codesign import load_problem, pareto_ends, pareto_front

ROOT = Path(__file__).resolve().parents[1]


def _numbers(front):
    return ([p.values for p in front.points], [tuple(p.analysis.metrics.items()) for p in front.points],
            front.solves, front.hypervolume)


@pytest.fixture(scope="module")
def problem():
    return load_problem(ROOT / "problems" / "mit_leglab_prototype.yaml")


@pytest.fixture(scope="module")
def sequential(problem):
    return _numbers(pareto_front(problem, points=25))


def test_child_answers_are_the_sequential_ones(problem, sequential, monkeypatch):
    used = shared.watch_walked(monkeypatch, "result")
    assert _numbers(pareto_front(problem, points=25, parallel_ends=True)) == sequential
    assert used == [True]


def test_dropped_when_end_zero_refined(problem, sequential, monkeypatch):
    real = pareto_ends.LaterEnds.__init__

    def init(self, fs, n, solve_end, **kwargs):
        real(self, fs, n, solve_end, **kwargs)
        key = next(iter(self._before))
        self._before[key] = self._before[key] * 1.5  # as if end 0 had moved that grid's slots

    monkeypatch.setattr(pareto_ends.LaterEnds, "__init__", init)
    assert _numbers(pareto_front(problem, points=25, parallel_ends=True)) == sequential


def test_a_dead_child_falls_back(problem, sequential, monkeypatch):
    monkeypatch.setattr(pareto_ends, "_work", lambda *args: os._exit(3))
    assert _numbers(pareto_front(problem, points=25, parallel_ends=True)) == sequential


def test_other_task_same_numbers():
    problem = load_problem(ROOT / "problems" / "quadruped_knee.yaml")
    assert _numbers(pareto_front(problem, points=15, parallel_ends=True)) == _numbers(
        pareto_front(problem, points=15))


def test_three_objectives_two_ends_in_the_child(problem):
    objectives = ("large_force_bandwidth", "impedance", "hydraulic_power")
    assert _numbers(pareto_front(problem, objectives, points=9, parallel_ends=True)) == _numbers(
        pareto_front(problem, objectives, points=9))


def test_command_files_equal_the_one_process_route(tmp_path):
    """``codesign pareto`` with its two children (figure, later ends) writes the bytes the
    one-process route (``CODESIGN_FORK=0``) writes."""
    import subprocess
    import sys

    got = {}
    for fork in ("1", "0"):
        out = tmp_path / f"fork{fork}"
        env = {**os.environ, "PYTHONPATH": str(ROOT), pareto_ends.ENV: fork}
        proc = subprocess.run([sys.executable, "-m", "codesign", "pareto", str(ROOT / "problems" / "quadruped_knee.yaml"),
                               "--points", "30", "-o", str(out)], capture_output=True, text=True, env=env, cwd=ROOT,
                              timeout=300, check=False)
        assert proc.returncode == 0, proc.stderr
        got[fork] = {name: (out / name).read_bytes() for name in ("pareto.csv", "pareto.json", "pareto.png")}
    assert got["1"] == got["0"]


# -- the ε-chain's upper half walked in the same child (codesign.pareto_chain) -----------------

def test_child_walks_the_upper_half_to_the_bit(problem, sequential, monkeypatch):
    used = shared.watch_walked(monkeypatch)
    monkeypatch.setattr(pareto_ends.LaterEnds, "ready", lambda self: True)  # wait for the child's half
    assert _numbers(pareto_front(problem, points=25, parallel_ends=True)) == sequential
    assert used == [True]


def test_a_child_behind_is_overtaken_here(problem, sequential, monkeypatch):
    """A child slow in its half (a busy core): this process walks that half too and, done first,
    answers with its own points, the same to the bit; the child is ended."""
    import time

    used = shared.watch_walked(monkeypatch)
    real = pareto_ends._walk_upper

    def slow(*args):
        time.sleep(60.0)
        real(*args)

    monkeypatch.setattr(pareto_ends, "_walk_upper", slow)
    start = time.perf_counter()
    assert _numbers(pareto_front(problem, points=25, parallel_ends=True)) == sequential
    assert used == [] and time.perf_counter() - start < 30.0


def test_a_child_answering_midway_is_taken(problem, sequential, monkeypatch):
    """The child's answer coming while this process walks its half too: this process stops
    and takes the child's points, with the sequential solve count."""
    used = shared.watch_walked(monkeypatch)
    calls = []

    def ready(self):  # behind at first, then (three points walked here) its answer is awaited
        calls.append(1)
        return len(calls) > 4

    monkeypatch.setattr(pareto_ends.LaterEnds, "ready", ready)
    assert _numbers(pareto_front(problem, points=25, parallel_ends=True)) == sequential
    assert used == [True] and len(calls) == 5


def test_halves_are_the_one_chain_front_to_solver_tolerance(problem, sequential, monkeypatch):
    """Walked from both ends, the front is the one a single chain from end 0 finds (the route before
    the split), point by point within IPOPT's tolerance, with the same number of solves."""
    from codesign import pareto_chain

    monkeypatch.setattr(pareto_chain, "halves", lambda grid: (grid, grid[:0]))
    one = pareto_front(problem, points=25)
    values, _, solves, hv = sequential
    assert len(one.points) == len(values) and one.solves == solves
    for p, v in zip(one.points, values):
        assert p.values == pytest.approx(v, rel=1e-8)
    assert one.hypervolume == pytest.approx(hv, rel=1e-8)


def test_a_child_dead_in_its_half_falls_back(problem, sequential, monkeypatch):
    used = shared.watch_walked(monkeypatch)
    monkeypatch.setattr(pareto_ends, "_walk_upper", lambda *args: os._exit(3))
    assert _numbers(pareto_front(problem, points=25, parallel_ends=True)) == sequential
    # Dead before the half was sent (the send fails: walked here at once) or after (no answer).
    assert used in ([], [False])


def test_a_child_failing_in_its_half_falls_back(problem, sequential, monkeypatch):
    from codesign import parallel_fork

    used = shared.watch_walked(monkeypatch)

    def dumps(obj):  # only the child pickles its half this way: it fails after every solve
        raise RuntimeError("cannot pickle")

    monkeypatch.setattr(parallel_fork, "dumps", dumps)
    monkeypatch.setattr(pareto_ends.LaterEnds, "ready", lambda self: True)  # its failure is awaited
    assert _numbers(pareto_front(problem, points=25, parallel_ends=True)) == sequential
    assert used == [False]


def test_packed_analysis_is_the_same(problem):
    import pickle

    from codesign import analyze
    from codesign.parallel_fork import dumps

    a = analyze(problem)
    b = pickle.loads(dumps(a))
    assert b == a and dict(b.metrics) == dict(a.metrics) and type(b.metrics) is type(a.metrics)
