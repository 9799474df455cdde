"""The static sizing's GPs in the command's sizing child (codesign.sizing_child, issue 17).

* the child's :class:`~codesign.sizing.Sizing` is the one computed in this process, field by field
  and to the bit (both computed here, from the same compiled GPs' history: the child is forked
  before this process computes its own), with and without windows and start, and so is its
  static relaxation; :func:`~codesign.sizing_child.later_each`'s answers, asked in one request, are
  the catalog variants' sizings computed one at a time here;
* a child that raises, dies or hangs leaves the answer to this process: the same answer, and the
  command goes on (after a death or a hang without the child);
* a forked ``solve`` never imports cvxpy in the command's process and writes the design.json of
  the one-process route (a solve in the test's process, no child serving it), byte for byte.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
import shared

from codesign import load_problem, sizing, sizing_child
from codesign.sizing import Sizing

ROOT = Path(__file__).resolve().parents[1]
TASK = ROOT / "problems" / "mit_leglab_prototype.yaml"
ASKED = ({}, {"windows": False}, {"start": False})

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the child is forked (Linux)")


@pytest.fixture(autouse=True)
def one_thread(monkeypatch):
    """Fork as from a command's own single-threaded process: an xdist worker runs threads of its own
    (and :func:`codesign.sizing_child.start` forks nothing beside other threads)."""
    import threading

    monkeypatch.setattr(threading, "active_count", lambda: 1)


@pytest.fixture(scope="module")
def problem():
    return load_problem(TASK)


@pytest.fixture
def serving():
    """A sizing child for the test (whatever the load), ended after it."""
    with shared.sizing_served() as server:
        yield server


def _same(got, want):
    assert type(got) is Sizing
    for f in dataclasses.fields(Sizing):
        assert getattr(got, f.name) == getattr(want, f.name), f.name  # exact: the same code ran
    assert got == want


def _here(name, *args, **kwargs):
    """``sizing.<name>`` computed in this process, whatever child serves (the reference)."""
    return sizing_child._here(name, args, kwargs)


@pytest.mark.parametrize("task", ["mit_leglab_prototype", "hopping_leg"])
def test_the_childs_sizing_is_the_in_process_one_field_by_field(task):
    problem = load_problem(ROOT / "problems" / f"{task}.yaml")
    server = sizing_child.SizingServer()  # forked first: its GP history is the one below
    try:
        asked = [server.send("size", (problem,), kw) for kw in ASKED]
        relaxed = server.send("relax_static", (problem, ("force", "design.piston_area.max")), {})
        got = [server.answer(n) for n in asked]
        got_relaxed = server.answer(relaxed)
    finally:
        server.close()
    assert server._proc is None
    for g, kw in zip(got, ASKED):
        _same(g, sizing.size(problem, **kw))
    assert got_relaxed == sizing.relax_static(problem, ("force", "design.piston_area.max"))


def test_the_hook_and_later_read_the_childs_answer(problem, serving, monkeypatch):
    calls = []
    real = serving.send
    monkeypatch.setattr(serving, "send", lambda *a: calls.append(a[0]) or real(*a))
    read = sizing_child.later(problem)  # sent now, read below
    assert calls == ["size"]
    got = read()
    _same(got, _here("size", problem))
    _same(sizing.size(problem, windows=False), _here("size", problem, windows=False))
    assert calls == ["size", "size"]
    assert sizing_child.active()


def test_later_each_asks_once_and_answers_each_as_this_process_would(monkeypatch):
    from codesign.catalog import Candidate, _variant, load_catalogs

    problem = load_problem(ROOT / "problems" / "mit_leglab_parts.yaml")  # the catalog's variants, as it asks
    springs, valves = load_catalogs(problem)
    variants = [_variant(problem, Candidate(s, n, v)) for s in springs[:4] for n in (1, 2) for v in valves[:2]]
    assert sizing_child.start(fork=True)  # forked before the reference below is computed here
    try:
        sent = []
        real = sizing_child._SERVER.send
        monkeypatch.setattr(sizing_child._SERVER, "send", lambda *a: sent.append(a[0]) or real(*a))
        read = sizing_child.later_each(variants, windows=False)
        assert sent == ["size_each"]  # one request for them all, out before anything is read
        got = read()
        assert sent == ["size_each"]
    finally:
        sizing_child.stop()
    assert len(got) == len(variants)
    for g, v in zip(got, variants):
        _same(g, sizing.size(v, windows=False))


def _fail_in_child(monkeypatch, how):
    """``sizing._Static`` made to fail in any process but this one (the child inherits it)."""
    here, real = os.getpid(), sizing._Static

    def static(problem):
        if os.getpid() != here:
            how()
        return real(problem)

    monkeypatch.setattr(sizing, "_Static", static)


def _raise():
    raise RuntimeError("a failure in the sizing child")


def test_a_child_that_raises_leaves_that_answer_to_this_process(problem, monkeypatch):
    want = _here("size", problem)
    _fail_in_child(monkeypatch, _raise)
    assert sizing_child.start(fork=True)
    try:
        server = sizing_child._SERVER
        assert server.answer(server.send("size", (problem,), {})) is sizing_child._FAILED  # it did raise
        _same(sizing.size(problem), want)  # through the hook: the child raises, this process computes
        _same(sizing_child.later(problem)(), want)
        assert sizing_child.active()  # a raise is one answer's failure: the child serves on
    finally:
        sizing_child.stop()


@pytest.mark.parametrize("how", ["dies", "hangs"])
def test_a_child_that_dies_or_hangs_leaves_every_answer_to_this_process(problem, monkeypatch, how):
    want = _here("size", problem)
    _fail_in_child(monkeypatch, (lambda: os._exit(3)) if how == "dies" else (lambda: time.sleep(60)))
    monkeypatch.setattr(sizing_child, "WAIT", 1.0)
    assert sizing_child.start(fork=True)
    try:
        proc = sizing_child._SERVER._proc
        _same(sizing_child.later(problem)(), want)
        assert not sizing_child.active()  # ended (a hung one killed) and reaped
        assert not proc.is_alive()
        _same(sizing.size(problem), want)  # later calls: here
    finally:
        sizing_child.stop()


_RUN = """
import json, sys
from codesign.cli import main
code = main(sys.argv[1:])
print(json.dumps({"code": code, "cvxpy": sorted(m for m in sys.modules if m.split(".")[0] == "cvxpy")[:1]}))
"""


def test_a_forked_solve_never_imports_cvxpy_and_writes_the_in_process_design(tmp_path, problem):
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env.update(PYTHONPATH=str(ROOT), CODESIGN_FORK="1")
    out = tmp_path / "forked"
    proc = subprocess.run([sys.executable, "-c", _RUN, "solve", str(TASK), "--no-report", "-o", str(out)],
                          capture_output=True, text=True, check=False, cwd=ROOT, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    assert got == {"code": 0, "cvxpy": []}
    # The one-process route, here (no child serves this process): the same file, byte for byte.
    from codesign import solve
    from codesign.report import write_solution

    assert not sizing_child.active()
    alone = write_solution(solve(problem), tmp_path / "alone")
    assert (out / "design.json").read_bytes() == (alone / "design.json").read_bytes()
