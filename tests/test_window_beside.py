"""design.json's spring window with its two ends on both cores (codesign.review_fork.window, issue 17),
against the window computed in this process (codesign.window.spring_window, the cache emptied)."""

from __future__ import annotations

import sys

import pytest
import shared

from codesign import load_problem, review_fork, solve, window

PROTOTYPE = "problems/mit_leglab_prototype.yaml"

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the child is forked (Linux)")


@pytest.fixture
def forks(monkeypatch):
    return shared.fork_spy(monkeypatch, "codesign.review_fork")


@pytest.fixture(scope="module")
def solution():
    return solve(load_problem(PROTOTYPE))


def test_the_window_with_an_end_in_a_child_is_the_one_computed_here(solution, forks):
    window._WINDOW_CACHE.clear()
    review_fork.window(solution, fork=True)
    assert len(forks) == 1
    got = window.cached(solution.problem, solution.analysis, solution.sizing)
    assert got is not None  # kept: design.json reads it, not computing it again
    window._WINDOW_CACHE.clear()
    here = window.spring_window(solution.problem, solution.analysis, solution.sizing)
    assert got == here
    assert solution.to_json()["window"]["spring_rate"] == here.to_json()


def test_nothing_is_forked_where_the_window_is_kept_already_or_forking_is_off(solution, forks):
    window.spring_window(solution.problem, solution.analysis, solution.sizing)
    review_fork.window(solution, fork=True)
    window._WINDOW_CACHE.clear()
    review_fork.window(solution, fork=False)
    assert forks == []
    assert window.cached(solution.problem, solution.analysis, solution.sizing) is None
