"""The best linear spring computed in a forked child beside the profile's solve (codesign.springs_linear, issue 17).

The reference is :func:`codesign.springs_linear.linear_comparison` of the same task computed here, in this
process: the child's value must be that one, whole; a child that died leaves it to this process, which then
computes the same; another task than the one started for is computed here.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path

import pytest

from codesign import springs_linear
from codesign.spec import load_problem

TASK = Path(__file__).resolve().parents[1] / "problems" / "springs" / "dual_rate_spring.yaml"


@pytest.fixture
def single_thread(monkeypatch):
    """Forked as from a command's own single-threaded process (an xdist worker runs threads of its own)."""
    monkeypatch.setattr(threading, "active_count", lambda: 1)


@pytest.fixture(scope="module")
def problem_and_reference():
    problem = load_problem(TASK)
    return problem, springs_linear.linear_comparison(problem)


def _finished(pid: int, patience: float = 120.0) -> bool:
    """Whether the child ``pid`` has exited (a zombie, not reaped yet) within ``patience`` seconds."""
    end = time.monotonic() + patience
    while time.monotonic() < end:
        with open(f"/proc/{pid}/stat") as stat:
            if stat.read().rsplit(")", 1)[1].split()[0] == "Z":
                return True
        time.sleep(0.02)
    return False


def test_the_child_s_linear_comparison_is_the_one_computed_here(single_thread, monkeypatch, problem_and_reference):
    problem, reference = problem_and_reference
    ahead = springs_linear.LinearAhead(problem)
    try:
        here = []  # the function as this process sees it from now on (the child has its own copy)
        real = springs_linear.linear_comparison
        monkeypatch.setattr(springs_linear, "linear_comparison", lambda p: here.append(p) or real(p))
        assert _finished(ahead._pool._pid)  # it answered (a few hundred bytes: the pipe held them)
        got = ahead.value(problem)
    finally:
        ahead.cancel()
    assert here == []  # the child's value, not one computed here
    assert got == reference
    # the task's point: no linear spring serves; the closest one's numbers are the comparison
    assert reference["status"] == "infeasible" and reference["spring_rate"] > 0
    assert "closest_smallest_log_margin" in reference


def test_a_dead_child_leaves_the_comparison_to_this_process(single_thread, problem_and_reference):
    problem, reference = problem_and_reference
    ahead = springs_linear.LinearAhead(problem)
    try:
        os.kill(ahead._pool._pid, signal.SIGKILL)
        assert ahead.value(problem) == reference
    finally:
        ahead.cancel()


def test_another_task_is_computed_here(single_thread, problem_and_reference, monkeypatch):
    problem, _ = problem_and_reference
    ahead = springs_linear.LinearAhead(problem)
    try:
        other = load_problem(TASK)  # the same file, another Problem: not the one the child solves
        monkeypatch.setattr(springs_linear, "linear_comparison", lambda p: {"here": p is other})
        assert ahead.value(other) == {"here": True}
    finally:
        ahead.cancel()


def test_no_child_where_forking_does_not_pay(monkeypatch):
    monkeypatch.setenv("CODESIGN_FORK", "0")
    assert springs_linear.linear_ahead(load_problem(TASK)) is None
