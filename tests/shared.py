"""Results that several test files compute identically, made once per test process.

The hopping leg's solve (a few CPU seconds: its duty-cycle rows) is read by ``tests/test_solve.py``,
``tests/test_report.py`` and ``tests/test_duty.py``; each had its own cache, so a worker that ran
tests of all three solved it three times.  Here one cache serves them, and :func:`on_hop` puts
every test that reads it into one pytest-xdist group, so one worker solves it once.  The same
input gives the same output (``tests/test_solve.py::test_same_input_same_output``), so a test
reading the shared solve sees what its own solve would have given; none of them changes it.
"""

from __future__ import annotations

import contextlib
from functools import cache

import pytest

__all__ = ["HOP", "Iterations", "fork_spy", "on_hop", "sizing_served", "solved", "watch_walked"]

HOP = "problems/hopping_leg.yaml"


@cache
def solved(path: str):
    """``codesign.solve`` of the task file at ``path`` (relative to the repository, as the tests run)."""
    from codesign import load_problem, solve

    return solve(load_problem(path))


def on_hop():
    """The xdist group of every test that reads the hopping leg's shared solve."""
    return pytest.mark.xdist_group(f"solved:{HOP}")


def fork_spy(monkeypatch, module: str | None = None) -> list[int]:
    """The pids of the children forked from here on (only those forked by ``module``'s code, when
    given), this process choosing its route as a command's own single-threaded one does (an xdist
    worker runs threads of its own, and an earlier test may have left an idle one behind)."""
    import os
    import sys
    import threading

    pids: list[int] = []
    real = os.fork

    def spy():
        caller = sys._getframe(1).f_globals.get("__name__")
        pid = real()
        if pid and (module is None or caller == module):
            pids.append(pid)
        return pid

    monkeypatch.setattr(os, "fork", spy)
    monkeypatch.setattr(threading, "active_count", lambda: 1)
    return pids


@contextlib.contextmanager
def sizing_served():
    """A sizing child (:mod:`codesign.sizing_child`) whatever the load, its server yielded, ended after."""
    from codesign import sizing, sizing_child

    assert sizing_child.start(fork=True)
    try:
        yield sizing_child._SERVER
    finally:
        sizing_child.stop()
    assert sizing._REMOTE is None


def watch_walked(monkeypatch, method: str = "walked") -> list[bool]:
    """Whether each front's later ends' child answer was used (True) or the work done here instead
    (False), as ``LaterEnds.<method>`` returns it: the child's half walked (``walked``) or the ends
    it solved (``result``)."""
    from codesign import pareto_ends

    used: list[bool] = []
    real = getattr(pareto_ends.LaterEnds, method)

    def watched(self, fs):
        got = real(self, fs)
        used.append(got is not None)
        return got

    monkeypatch.setattr(pareto_ends.LaterEnds, method, watched)
    return used


class Iterations:
    """A CasADi solver that sums its runs' IPOPT iterations in ``iters`` (its ``stats()`` are the last
    run's); every other attribute is the solver's."""

    def __init__(self, solver):
        self.solver, self.iters = solver, 0

    def __call__(self, **kwargs):
        out = self.solver(**kwargs)
        self.iters += self.solver.stats()["iter_count"]
        return out

    def __getattr__(self, name):
        return getattr(self.solver, name)
