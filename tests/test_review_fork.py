"""The solve's report computed beside a forked child (codesign.review_fork, issue 17).

Every check compares against the one-process route of the same computation (``fork=False``, or the
parts computed in turn here):

* the forked review of the prototype — its plain front and spring window solved in the child —
  equals the one-process review to the bit (fronts' values and metrics, solve counts, window);
* a part the child raises in, dies in, whose value does not pickle, or whose value is no longer
  valid, is computed in the parent: the same values as in turn; a part that raises in the parent
  too raises from the review, and the command then writes nothing;
* the command whose child dies writes every file, with the window of the one-process route.
"""

from __future__ import annotations

import json
import os
import time
from types import MappingProxyType

import pytest
import shared

from codesign import review_fork

PROTOTYPE = "problems/mit_leglab_prototype.yaml"
on_prototype = pytest.mark.xdist_group(f"solved:{PROTOTYPE}")  # tests/test_solve.py's group: one solve


@pytest.fixture
def forks(monkeypatch):
    """The report's children forked (the route was the forked one), from this process as from a
    command's own single-threaded one (an xdist worker runs threads of its own).  Only the forks of
    :mod:`codesign.review_fork` count: a command also forks its sizing child and its figures' child."""
    return shared.fork_spy(monkeypatch, "codesign.review_fork")


def _front(front):
    if front is None:
        return None
    return ([p.values for p in front.points], [tuple(p.analysis.metrics.items()) for p in front.points],
            front.solves, front.hypervolume, front.recommended, front.held)


def _numbers(review):
    return (_front(review.front), _front(review.context_front), review.window, review.binding, review.checks,
            review.front_slope, review.front_ends, review.plant, review.duty)


@on_prototype
def test_forked_review_is_the_one_process_review(forks, monkeypatch):
    solution = shared.solved(PROTOTYPE)
    answered = []
    real = review_fork._read_answers

    def read(fd):
        got = real(fd)
        answered.extend((i, kind) for i, kind, _ in got)
        return got

    monkeypatch.setattr(review_fork, "_read_answers", read)
    forked = review_fork.review(solution, fork=True)
    assert len(forks) == 1
    assert answered and all(kind == "ok" for _, kind in answered)  # the child's parts were its own
    alone = review_fork.review(solution, fork=False)
    assert len(forks) == 1
    assert forked.context_front is not None and forked.window is not None
    assert _numbers(forked) == _numbers(alone)


def _pid_part(value, parent, in_child):
    """A part computing ``value``; in a forked child (another pid than ``parent``) ``in_child()`` first."""
    def compute():
        if os.getpid() != parent:
            in_child()
        return value
    return compute


def _raise():
    raise RuntimeError("broke in the child")


def _die():
    os._exit(3)


def _pass():
    pass


@pytest.mark.parametrize("in_child", [_raise, _die], ids=["raises", "dies"])
def test_a_part_the_child_fails_is_computed_in_the_parent(forks, in_child):
    parent = os.getpid()
    parts = [(f"p{k}", _pid_part({"k": k, "view": MappingProxyType({"a": float(k)})}, parent, in_child))
             for k in range(4)]
    with review_fork.Beside(parts) as pool:
        time.sleep(0.3)  # the child takes the first part (and fails in it) before the parent asks
        got = pool.results()
    assert len(forks) == 1
    assert got == {name: compute() for name, compute in parts}  # the values in turn


def test_values_come_back_whole_or_are_computed_here(forks, monkeypatch):
    parent = os.getpid()
    seen = []
    parts = [("proxy", _pid_part(MappingProxyType({"x": 0.1 + 0.2}), parent, _pass)),
             ("unpicklable", _pid_part(lambda: 1, parent, _pass)),
             ("stale", _pid_part(7, parent, _pass), lambda: seen.append("asked") or False)]
    answered = []
    real = review_fork._read_answers
    monkeypatch.setattr(review_fork, "_read_answers", lambda fd: answered.extend(real(fd)) or list(answered))
    with review_fork.Beside(parts) as pool:
        time.sleep(0.5)  # the child takes every part before the parent asks
        got = pool.results()
    assert len(forks) == 1
    assert [(i, kind) for i, kind, _ in answered] == [(0, "ok"), (1, "error"), (2, "ok")]
    assert got["proxy"] == MappingProxyType({"x": 0.1 + 0.2}) and type(got["proxy"]) is MappingProxyType
    assert callable(got["unpicklable"]) and got["unpicklable"]() == 1  # computed here
    assert got["stale"] == 7 and seen == ["asked"]  # the child's refused, computed here


def test_a_part_raising_in_the_parent_too_raises_and_leaves_no_child(forks):
    def broken():
        raise RuntimeError("the window broke")

    with pytest.raises(RuntimeError, match="the window broke"), \
            review_fork.Beside([("a", lambda: 1), ("window", broken)]) as pool:
        pool.results()
    assert len(forks) == 1
    with pytest.raises(ChildProcessError):
        os.waitpid(forks[0], os.WNOHANG)  # reaped


@on_prototype
def test_the_command_whose_child_fails_writes_whole_results_or_none(forks, monkeypatch, tmp_path, capsys):
    """With the solve's window failing in the child only, every file is written, design.json with the
    one-process window; failing everywhere, the command fails in one line and writes nothing."""
    import codesign
    from codesign import window
    from codesign.cli import main

    solution = shared.solved(PROTOTYPE)
    monkeypatch.setattr(codesign, "solve", lambda problem: solution)
    monkeypatch.setenv("CODESIGN_FORK", "1")
    expected = window.spring_window(solution.problem, solution.analysis, solution.sizing).to_json()
    window._WINDOW_CACHE.clear()  # computed again, its ends by the parent after the child dies
    parent, real = os.getpid(), window.window_end

    def dying(*args):
        if os.getpid() != parent:
            os._exit(3)
        return real(*args)

    monkeypatch.setattr(window, "window_end", dying)
    out = tmp_path / "out"
    assert main(["solve", PROTOTYPE, "-o", str(out)]) == 0
    assert len(forks) == 1
    assert {"design.json", "report.md", "report.html", "pareto.csv"} <= {p.name for p in out.iterdir()}
    assert json.loads((out / "design.json").read_text())["window"]["spring_rate"] == expected

    def broken(*args):
        raise RuntimeError("the window broke")

    monkeypatch.setattr(window, "window_end", broken)
    window._WINDOW_CACHE.clear()
    again = tmp_path / "again"
    capsys.readouterr()
    assert main(["solve", PROTOTYPE, "-o", str(again)]) != 0
    assert "RuntimeError: the window broke" in capsys.readouterr().err
    assert len(forks) == 2
    assert not again.exists() or not any(again.iterdir())


def test_the_task_parts_started_ahead_are_those_computed_here(forks, monkeypatch):
    """The completed plant's ideal-model solve, started beside the solve in a child, against the
    same part computed in this process."""
    from codesign import load_problem
    from codesign.review import task_parts

    monkeypatch.setenv("CODESIGN_FORK", "1")
    problem = load_problem("problems/mit_leglab_full.yaml")
    pool = review_fork.early(problem)
    assert pool is not None and len(forks) == 1
    assert [name for name, _ in pool.parts] == ["plant_ideal"]
    got = pool.results()
    here = {name: compute() for name, compute in task_parts(problem)}
    assert got == here and got["plant_ideal"][0] is not None


def test_a_pool_dropped_unread_ends_its_child(forks):
    import gc

    pool = review_fork.Beside([("slow", lambda: time.sleep(60))])
    del pool
    gc.collect()
    with pytest.raises(ChildProcessError):
        os.waitpid(forks[0], os.WNOHANG)  # killed and reaped, not left to run on
