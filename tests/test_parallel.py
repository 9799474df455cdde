"""The multi-start on a thread pool (codesign.parallel): the same answers, to the bit, as the starts
solved one after another (``CODESIGN_THREADS=1``), the NLP's counters as in turn, a failing start,
the guard that keeps one nlpsol instance on one thread, and Ctrl-C."""

import os
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from codesign import load_problem, parallel, parse_problem, size, solve
from codesign.nlp import CoDesignNLP
from codesign.optimize import _starts

PROTOTYPE = "problems/mit_leglab_prototype.yaml"
FULL = "problems/mit_leglab_full.yaml"
HOPPING = "problems/hopping_leg.yaml"


def _answer(solution):
    """Everything a Solution says, provenance aside (it carries no number of the solve)."""
    out = solution.to_json()
    out.pop("provenance", None)
    design = solution.analysis.design.to_dict() if solution.analysis is not None else None
    return solution.status, dict(solution.levels), solution.solves, design, repr(out)


def _solve_with(monkeypatch, threads, problem):
    monkeypatch.setenv(parallel.ENV, str(threads))
    return solve(problem)


def _pool_threads(monkeypatch):
    """The names of the pool threads that ran a start (the threaded route was taken, not in turn)."""
    names = set()
    real = parallel._view

    def spy(nlp, solver):
        names.add(threading.current_thread().name)
        return real(nlp, solver)

    monkeypatch.setattr(parallel, "_view", spy)
    return names


@pytest.mark.parametrize("path", [PROTOTYPE, FULL, HOPPING])
def test_the_threaded_solve_is_the_sequential_one_to_the_bit(monkeypatch, path):
    problem = load_problem(path)
    sequential = _solve_with(monkeypatch, 1, problem)
    names = _pool_threads(monkeypatch)
    threaded = _solve_with(monkeypatch, 3, problem)  # 3: a pool even on a machine of one core
    assert len(names) >= 2, names
    assert sequential.status == "optimal"
    assert _answer(threaded) == _answer(sequential)


def test_run_all_returns_the_runs_and_counters_of_the_runs_in_turn(monkeypatch):
    problem = load_problem(PROTOTYPE)
    nlp = CoDesignNLP(problem)
    starts = _starts(nlp, size(problem))
    a, b = nlp.base_ab()
    a[:] = [1.0 if nlp.real(j) else 0.0 for j in range(nlp.n_req)]
    calls = [((x0, a, b), {}) for x0 in starts]
    fresh = CoDesignNLP(problem)  # its own counters, the same solver (one build per structure)
    in_turn = [fresh.run(*args, **kw) for args, kw in calls]
    monkeypatch.setenv(parallel.ENV, "4")
    names = _pool_threads(monkeypatch)
    pooled = parallel.run_all(nlp, calls)
    assert len(names) >= 2
    assert len(pooled) == len(in_turn)
    for got, want in zip(pooled, in_turn):
        assert got[:2] == want[:2]  # ok, status
        for g, w in zip(got[2:], want[2:]):
            assert np.array_equal(g, w)
    assert nlp.solves == fresh.solves
    assert np.array_equal(nlp.last_lam_x, fresh.last_lam_x)
    # the threads' instances are the cold solver and kept variants, never called by two threads
    kept = nlp._warm_solver["threads"]
    assert nlp.solver in kept and len({id(s) for s in kept}) == len(kept) <= 4


def _failing_start(monkeypatch, problem, exc=None):
    """Start 3 of the first multi-start fails (IPOPT's status, or ``exc`` raised)."""
    nlp = CoDesignNLP(problem)
    target = _starts(nlp, size(problem))[3]  # the solve's own starts: the same seed, the same points
    real = CoDesignNLP.run
    hit = []

    def run(self, x0, a, b, **kw):
        if kw.get("lam") is None and np.array_equal(x0, target):
            hit.append(threading.current_thread().name)
            if exc is not None:
                raise exc
            _, _, *rest = real(self, x0, a, b, **kw)
            return False, "Restoration_Failed", *rest
        return real(self, x0, a, b, **kw)

    monkeypatch.setattr(CoDesignNLP, "run", run)
    return hit


def test_a_start_failing_in_a_thread_is_a_failed_start_as_in_turn(monkeypatch):
    problem = load_problem(PROTOTYPE)
    hit = _failing_start(monkeypatch, problem)
    sequential = _solve_with(monkeypatch, 1, problem)
    assert hit and hit[-1] == threading.main_thread().name
    threaded = _solve_with(monkeypatch, 3, problem)
    assert len(hit) == 2 and hit[-1] != threading.main_thread().name  # failed on a pool thread
    assert _answer(threaded) == _answer(sequential)


def test_a_start_raising_in_a_thread_raises_from_the_solve(monkeypatch):
    problem = load_problem(PROTOTYPE)
    hit = _failing_start(monkeypatch, problem, exc=RuntimeError("start 3 broke"))
    for threads in (1, 3):
        with pytest.raises(RuntimeError, match="start 3 broke"):
            _solve_with(monkeypatch, threads, problem)
    assert len(hit) == 2


def test_one_nlpsol_instance_is_never_run_on_two_threads():
    solver = object()
    entered, release = threading.Event(), threading.Event()
    errors = []

    def hold():
        with parallel.exclusive(solver):
            entered.set()
            release.wait(5.0)

    other = threading.Thread(target=hold)
    other.start()
    assert entered.wait(5.0)
    try:
        with pytest.raises(RuntimeError, match="two threads"), parallel.exclusive(solver):
            errors.append("entered")
    finally:
        release.set()
        other.join()
    assert not errors
    with parallel.exclusive(solver):  # free again once the other thread left
        pass


def test_the_pool_size(monkeypatch):
    monkeypatch.setenv(parallel.ENV, "1")
    assert parallel.pool_size() == 1
    monkeypatch.setenv(parallel.ENV, "64")
    assert parallel.pool_size() == parallel.MAX_THREADS
    monkeypatch.setenv(parallel.ENV, "0")
    assert parallel.pool_size() == 1
    monkeypatch.delenv(parallel.ENV)
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    assert parallel.pool_size() == max(1, min(parallel.MAX_THREADS, cores))


def test_ctrl_c_ends_a_threaded_multi_start_at_once(monkeypatch):
    """SIGINT while the pool's threads are inside IPOPT: KeyboardInterrupt in the caller at once,
    not after the remaining starts (here 48 of the completed plant's, several seconds' work)."""
    problem = load_problem(FULL)
    nlp = CoDesignNLP(problem)
    starts = _starts(nlp, size(problem), n=47)
    a, b = nlp.base_ab()
    a[:] = [1.0 if nlp.real(j) else 0.0 for j in range(nlp.n_req)]
    monkeypatch.setenv(parallel.ENV, "2")
    previous = signal.getsignal(signal.SIGINT)
    signal.signal(signal.SIGINT, signal.default_int_handler)  # as in any Python program
    timer = threading.Timer(0.5, os.kill, (os.getpid(), signal.SIGINT))
    try:
        start = time.monotonic()
        timer.start()
        with pytest.raises(KeyboardInterrupt):
            parallel.run_all(nlp, [((x0, a, b), {}) for x0 in starts])
        took = time.monotonic() - start
    finally:
        timer.cancel()
        signal.signal(signal.SIGINT, previous)
    assert took < 1.5, took
    # the threads inside IPOPT finish their start and stop; the next run may use the solvers
    deadline = time.monotonic() + 30.0
    while any(t.name.startswith("codesign-start") for t in threading.enumerate()) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not any(t.name.startswith("codesign-start") for t in threading.enumerate())
    assert nlp.run(starts[0], a, b)[1]


def test_an_infeasible_task_threaded_is_the_sequential_one_to_the_bit(monkeypatch):
    """The feasibility phase's starts on the pool too: its certificate and the diagnosis unchanged."""
    from codesign import optimize

    data = yaml.safe_load(Path(PROTOTYPE).read_text())
    data["requirements"].update(phase_margin="89.9 deg", force_bandwidth="100 Hz")  # past the GP, not the NLP
    problem = parse_problem(data, source="variant.yaml")
    sequential = _solve_with(monkeypatch, 1, problem)
    pooled = []
    real = optimize.run_all

    def spy(nlp, calls, lam_x=False):
        pooled.append(lam_x)
        return real(nlp, calls, lam_x=lam_x)

    monkeypatch.setattr(optimize, "run_all", spy)
    names = _pool_threads(monkeypatch)
    threaded = _solve_with(monkeypatch, 3, problem)
    assert sequential.status == "infeasible" and sequential.infeasibility.level < 0.0
    assert True in pooled and names  # the feasibility phase ran, on the pool
    assert _answer(threaded) == _answer(sequential)
