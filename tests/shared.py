"""Results that several test files compute identically, made once per test process.

The hopping leg's solve (a few CPU seconds: its duty-cycle rows) is read by ``tests/test_solve.py``,
``tests/test_report.py`` and ``tests/test_duty.py``; each had its own cache, so a worker that ran
tests of all three solved it three times.  Here one cache serves them, and :func:`on_hop` puts
every test that reads it into one pytest-xdist group, so one worker solves it once.  The same
input gives the same output (``tests/test_solve.py::test_same_input_same_output``), so a test
reading the shared solve sees what its own solve would have given; none of them changes it.
"""

from __future__ import annotations

from functools import cache

import pytest

__all__ = ["HOP", "on_hop", "solved"]

HOP = "problems/hopping_leg.yaml"


@cache
def solved(path: str):
    """``codesign.solve`` of the task file at ``path`` (relative to the repository, as the tests run)."""
    from codesign import load_problem, solve

    return solve(load_problem(path))


def on_hop():
    """The xdist group of every test that reads the hopping leg's shared solve."""
    return pytest.mark.xdist_group(f"solved:{HOP}")
