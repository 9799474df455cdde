"""The command's own process pauses the cyclic collector while it starts (codesign.cli._entry, issue 17).

Each check runs the command's real entry point (``codesign.cli._entry``, which leaves by ``os._exit``)
in a fresh interpreter that records the collector's state where the work starts:

* ``pareto`` resumes it, with what its start made frozen, before the front is computed (its own
  garbage is collected as before), also for a spring's front; the files are those of the front
  computed in this process, with the collector never paused (byte for byte);
* any other command resumes it before its handler runs;
* ``main()`` called in-process (a library caller, these tests) never touches the collector.
"""

from __future__ import annotations

import gc
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TASK = ROOT / "problems" / "mit_leglab_prototype.yaml"

_RUN = """
import gc, json, os, sys
import codesign.cli as cli
seen = {}
def record(where):
    def wrap(real):
        def inner(*a, **k):
            seen.setdefault(where, {"enabled": gc.isenabled(), "frozen": gc.get_freeze_count()})
            return real(*a, **k)
        return inner
    return wrap
import codesign.pareto, codesign.springs_front
codesign.pareto.pareto_front = record("front")(codesign.pareto.pareto_front)
codesign.springs_front.cli_pareto = record("spring front")(codesign.springs_front.cli_pareto)
cli._cmd_validate = record("validate")(cli._cmd_validate)
real_exit, record_path = os._exit, sys.argv[1]
def leave(code):
    sys.stdout.flush()
    with open(record_path, "w") as fh:
        json.dump({"code": code, "seen": seen}, fh)
    real_exit(code)
os._exit = leave
sys.argv = ["codesign"] + sys.argv[2:]
cli._entry()
"""


def _entry(tmp_path, *args):
    record = tmp_path / "seen.json"
    env = {**{k: v for k, v in os.environ.items() if k != "PYTHONPATH"}, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run([sys.executable, "-c", _RUN, str(record), *args], capture_output=True, text=True,
                          check=False, cwd=ROOT, env=env, timeout=300)
    assert record.is_file(), proc.stderr
    got = json.loads(record.read_text())
    return got["code"], got["seen"]


def test_pareto_resumes_the_collector_before_its_front(tmp_path):
    from codesign import load_problem, pareto_front
    from codesign.report import write_pareto
    from codesign.report.painter import InProcessPainter

    out = tmp_path / "cmd"
    code, seen = _entry(tmp_path, "pareto", str(TASK), "--points", "6", "-o", str(out))
    assert code == 0
    assert seen["front"]["enabled"] and seen["front"]["frozen"] > 10_000  # the start's objects, frozen
    # The independent route: the same front in this process, its collector never paused.
    assert gc.isenabled()
    problem = load_problem(TASK)
    from codesign import analyze

    here = write_pareto(pareto_front(problem, points=6), problem, tmp_path / "here", baseline=analyze(problem),
                        painter=InProcessPainter())
    for name in ("pareto.csv", "pareto.json", "pareto.png"):
        assert (out / name).read_bytes() == (here / name).read_bytes(), name


@pytest.mark.parametrize("command", ["spring", "validate"])
def test_other_routes_resume_it_before_their_work(tmp_path, command):
    if command == "spring":
        args = ("pareto", str(ROOT / "problems" / "springs" / "dual_rate_spring.yaml"), "--points", "3",
                "-o", str(tmp_path / "out"))
        where = "spring front"
    else:
        args, where = ("validate", str(TASK)), "validate"
    code, seen = _entry(tmp_path, *args)
    assert code == 0
    assert seen[where]["enabled"] and seen[where]["frozen"] > 0


def test_main_in_process_leaves_the_collector_alone(tmp_path, capsys):
    from codesign.cli import main

    before = gc.get_freeze_count()
    assert main(["validate", str(TASK)]) == 0
    assert gc.isenabled() and gc.get_freeze_count() == before
