"""A multi-start's runs shared out (codesign.parallel, codesign.parallel_fork): the same answers, to
the bit, as the starts solved one after another (``CODESIGN_THREADS=1``), the NLP's counters as in
turn, a failing, raising or dying worker, the thread route, the guard that keeps one nlpsol
instance on one thread, and Ctrl-C."""

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import shared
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


def _forks(monkeypatch):
    """The children forked to share runs out (the route taken was not in turn)."""
    return shared.fork_spy(monkeypatch)


@pytest.mark.parametrize("path", [PROTOTYPE, FULL, HOPPING])
def test_the_shared_out_solve_is_the_sequential_one_to_the_bit(monkeypatch, path):
    problem = load_problem(path)
    sequential = _solve_with(monkeypatch, 1, problem)
    forks = _forks(monkeypatch)
    threaded = _solve_with(monkeypatch, 3, problem)  # asked for: shared out whatever the load
    assert forks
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
    forks = _forks(monkeypatch)
    pooled = parallel.run_all(nlp, calls)
    assert len(forks) == 3
    assert len(pooled) == len(in_turn)
    for got, want in zip(pooled, in_turn):
        assert got[:2] == want[:2]  # ok, status
        for g, w in zip(got[2:], want[2:]):
            assert np.array_equal(g, w)
    assert nlp.solves == fresh.solves
    assert np.array_equal(nlp.last_lam_x, fresh.last_lam_x)
    # the thread route (where fork is not the platform's way): the same runs, each thread on its
    # own solver (the cold one or a kept variant), none called by two threads at once
    threaded = CoDesignNLP(problem)
    done = parallel._run_threaded(threaded, calls, 3)
    for (got, _, _), want in zip(done, in_turn):
        assert got[1] == want[1] and np.array_equal(got[2], want[2])
    kept = threaded._warm_solver["threads"]
    assert threaded.solver in kept and len({id(s) for s in kept}) == len(kept) <= 3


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


def test_a_start_failing_in_a_worker_is_a_failed_start_as_in_turn(monkeypatch):
    problem = load_problem(PROTOTYPE)
    hit = _failing_start(monkeypatch, problem)
    sequential = _solve_with(monkeypatch, 1, problem)
    assert hit
    forks = _forks(monkeypatch)
    shared = _solve_with(monkeypatch, 3, problem)
    assert forks
    assert _answer(shared) == _answer(sequential)


def test_the_runs_of_a_child_that_dies_are_solved_in_the_parent(monkeypatch):
    problem = load_problem(PROTOTYPE)
    sequential = _solve_with(monkeypatch, 1, problem)
    parent = os.getpid()
    real = CoDesignNLP.run

    def run(self, x0, a, b, **kw):
        if os.getpid() != parent:
            os._exit(3)  # every child dies at its first run
        return real(self, x0, a, b, **kw)

    monkeypatch.setattr(CoDesignNLP, "run", run)
    forks = _forks(monkeypatch)
    shared = _solve_with(monkeypatch, 3, problem)
    assert forks
    assert _answer(shared) == _answer(sequential)


def test_a_start_raising_in_a_worker_raises_from_the_solve(monkeypatch):
    problem = load_problem(PROTOTYPE)
    hit = _failing_start(monkeypatch, problem, exc=RuntimeError("start 3 broke"))
    for threads in (1, 3):
        with pytest.raises(RuntimeError, match="start 3 broke"):
            _solve_with(monkeypatch, threads, problem)
    assert hit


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


def test_ctrl_c_ends_a_shared_multi_start_at_once(monkeypatch):
    """SIGINT while the parent and its children are inside IPOPT: KeyboardInterrupt in the caller at
    once, not after the remaining starts (here 48 of the completed plant's, seconds of work), and
    no child left behind."""
    problem = load_problem(FULL)
    nlp = CoDesignNLP(problem)
    starts = _starts(nlp, size(problem), n=47)
    a, b = nlp.base_ab()
    a[:] = [1.0 if nlp.real(j) else 0.0 for j in range(nlp.n_req)]
    monkeypatch.setenv(parallel.ENV, "2")
    forks = _forks(monkeypatch)
    previous = signal.getsignal(signal.SIGINT)
    signal.signal(signal.SIGINT, signal.default_int_handler)  # as in any Python program
    # sent from another process: a thread here would keep this one from forking
    sender = subprocess.Popen(["sh", "-c", f"sleep 0.5; kill -INT {os.getpid()}"])
    try:
        start = time.monotonic()
        with pytest.raises(KeyboardInterrupt):
            parallel.run_all(nlp, [((x0, a, b), {}) for x0 in starts])
        took = time.monotonic() - start
    finally:
        sender.wait()
        signal.signal(signal.SIGINT, previous)
    assert took < 1.5, took
    assert forks
    for pid in forks:  # killed and reaped
        with pytest.raises(ChildProcessError):
            os.waitpid(pid, os.WNOHANG)
    assert nlp.run(starts[0], a, b)[1]


def test_an_infeasible_task_shared_out_is_the_sequential_one_to_the_bit(monkeypatch):
    """An infeasible task past the GP (the first stage fails, the feasibility phase decides, the
    diagnosis relaxes): its certificate, closest design and relaxations unchanged."""
    data = yaml.safe_load(Path(PROTOTYPE).read_text())
    data["requirements"].update(phase_margin="89.9 deg", force_bandwidth="100 Hz")  # past the GP, not the NLP
    problem = parse_problem(data, source="variant.yaml")
    sequential = _solve_with(monkeypatch, 1, problem)
    shared = _solve_with(monkeypatch, 3, problem)
    assert sequential.status == "infeasible" and sequential.infeasibility.level < 0.0
    assert _answer(shared) == _answer(sequential)


@pytest.mark.parametrize("name, value", [("CODESIGN_FORK", "maybe"), ("CODESIGN_THREADS", "two"),
                                         ("CODESIGN_THREADS", "-1")])
def test_a_bad_setting_of_the_cores_is_one_line_and_exit_2(name, value):
    env = {**os.environ, name: value}
    proc = subprocess.run([sys.executable, "-m", "codesign", "validate", PROTOTYPE], capture_output=True,
                          text=True, env=env)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and name in proc.stderr and "Traceback" not in proc.stderr


def test_codesign_fork_1_forks_a_multi_start_whatever_the_load(monkeypatch):
    """README: ``CODESIGN_FORK=1`` forks the starts' children "even when no core is free"; unset, a
    load average at the core count forks none; ``CODESIGN_FORK=0`` never."""
    from codesign import pareto_ends

    problem = load_problem(PROTOTYPE)
    nlp = CoDesignNLP(problem)
    starts = _starts(nlp, size(problem))[:3]
    a, b = nlp.base_ab()
    a[:] = [1.0 if nlp.real(j) else 0.0 for j in range(nlp.n_req)]
    calls = [((x0, a, b), {}) for x0 in starts]
    monkeypatch.delenv(parallel.ENV, raising=False)
    monkeypatch.setattr(os, "getloadavg", lambda: (64.0, 64.0, 64.0))  # every core busy
    monkeypatch.setattr(parallel, "pool_size", lambda: 2)  # two cores, whatever this machine has
    in_turn = [nlp.run(*args) for args, _ in calls]
    for setting, forked in (("1", True), (None, False), ("0", False)):
        if setting is None:
            monkeypatch.delenv(pareto_ends.ENV, raising=False)
        else:
            monkeypatch.setenv(pareto_ends.ENV, setting)
        forks = _forks(monkeypatch)
        got = parallel.run_all(nlp, calls)
        assert bool(forks) == forked, setting
        for (ok, status, x, *_), want in zip(got, in_turn):
            assert status == want[1] and np.array_equal(x, want[2])


def test_the_fork_setting_reads_the_usual_words(monkeypatch):
    from codesign import pareto_ends

    for words, meaning in ((("0", "off", "No", "false"), "0"), (("1", "on", "YES", "true"), "1"), (("", " "), None)):
        for word in words:
            monkeypatch.setenv(pareto_ends.ENV, word)
            assert pareto_ends.fork_setting() == meaning, word
