"""A forked helper's GPs asked of the command's sizing child through a channel of its own
(codesign.sizing_child.channel / adopt, issue 17: the report's early child imports no cvxpy).

Every check compares against the one-process route:

* a helper that adopted a channel gets, for its GPs, the sizings computed in this process (field by
  field, to the bit), and computes none itself;
* a helper killed with a request out leaves the sizing child serving the command: its answers are
  still this process's;
* the completed plant's ideal-model solve started ahead (review_fork.early) through the channel is the
  part computed in this process, and its child solved no GP of its own.
"""

from __future__ import annotations

import os
import signal
import sys
import time
from pathlib import Path

import pytest
import shared

from codesign import load_problem, review_fork, sizing, sizing_child
from codesign.sizing import Sizing

ROOT = Path(__file__).resolve().parents[1]
PROTOTYPE = ROOT / "problems" / "mit_leglab_prototype.yaml"
FULL = ROOT / "problems" / "mit_leglab_full.yaml"

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the children are forked (Linux)")


@pytest.fixture(autouse=True)
def one_thread(monkeypatch):
    """Fork as from a command's own single-threaded process (an xdist worker runs threads of its own)."""
    import threading

    monkeypatch.setattr(threading, "active_count", lambda: 1)


@pytest.fixture
def serving():
    """A sizing child for the test (whatever the load), ended after it."""
    with shared.sizing_served() as server:
        yield server


@pytest.fixture
def counted(monkeypatch):
    """``sizing._Static`` counted per process: in a helper, a count above 0 is a GP solved there."""
    calls = []
    real = sizing._Static
    monkeypatch.setattr(sizing, "_Static", lambda problem: calls.append(os.getpid()) or real(problem))
    return calls


def _here(problem, **kwargs) -> Sizing:
    return sizing_child._here("size", (problem,), kwargs)


def _helper(parts, conn):
    pool = review_fork.Beside(parts, setup=lambda: sizing_child.adopt(conn))
    conn.close()  # the helper alone holds that end
    _claimed(pool)
    return pool


def _claimed(pool):
    """Wait until the child has claimed every part (else :meth:`Beside.results` computes it here)."""
    for _ in range(200):
        if _unclaimed(pool) == 0:
            return
        time.sleep(0.05)
    raise AssertionError("the child claimed no part")


def _unclaimed(pool) -> int:
    import array
    import fcntl
    import termios

    buf = array.array("i", [0])
    fcntl.ioctl(pool._claims, termios.FIONREAD, buf)
    return buf[0]


def test_a_helpers_gps_come_from_the_sizing_child_as_computed_here(serving, counted):
    problems = [load_problem(PROTOTYPE), load_problem(FULL)]
    conn = sizing_child.channel()
    assert conn is not None

    def asked():
        got = [sizing.size(p) for p in problems] + [sizing.size(problems[0], windows=False)]
        return got, len(counted), sizing_child.active(), os.getpid()

    with _helper([("asked", asked)], conn) as pool:
        got, solved_there, served, pid = pool.results()["asked"]
    assert pid != os.getpid()  # computed in the helper
    assert served and solved_there == 0  # every GP answered by the sizing child
    want = [_here(p) for p in problems] + [_here(problems[0], windows=False)]
    assert got == want
    assert sizing_child.active()  # the command's pipe still serves
    assert sizing.size(problems[1]) == want[1]


def test_a_helper_killed_with_a_request_out_leaves_the_child_serving_the_command(serving, monkeypatch):
    problem = load_problem(PROTOTYPE)
    real = sizing_child._Channel.answer

    def hang(self, n):  # the request is out: the helper is killed before it reads its answer
        time.sleep(60)
        return real(self, n)

    monkeypatch.setattr(sizing_child._Channel, "answer", hang)
    conn = sizing_child.channel()
    pool = _helper([("size", lambda: sizing.size(problem))], conn)
    time.sleep(1.0)
    os.kill(pool._pid, signal.SIGKILL)
    pool.cancel()
    for _ in range(2):  # a second channel too: the child dropped the dead one and serves on
        assert sizing_child.later(problem)() == _here(problem)
    assert sizing_child.active()
    conn = sizing_child.channel()
    monkeypatch.setattr(sizing_child._Channel, "answer", real)
    with _helper([("size", lambda: sizing.size(problem))], conn) as pool:
        assert pool.results()["size"] == _here(problem)


def test_the_early_ideal_solve_asks_the_sizing_child_and_is_the_part_computed_here(serving, counted, monkeypatch):
    from codesign import review
    from codesign.review import task_parts

    monkeypatch.setenv("CODESIGN_FORK", "1")
    problem = load_problem(FULL)
    real = review.task_parts

    def parts(p):  # each part's value with the number of GPs its process solved itself
        return [(name, lambda c=c: (c(), len(counted), os.getpid())) for name, c in real(p)]

    monkeypatch.setattr(review, "task_parts", parts)
    pool = review_fork.early(problem)
    assert pool is not None
    _claimed(pool)
    (value, solved_there, pid), = pool.results().values()
    assert pid != os.getpid()  # computed in the early child
    monkeypatch.setattr(review, "task_parts", real)
    sizing_child.stop()  # the reference: computed in this process alone
    here = {name: compute() for name, compute in task_parts(problem)}
    assert solved_there == 0
    assert {"plant_ideal": value} == here and value[0] is not None
