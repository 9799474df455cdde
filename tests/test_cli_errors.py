"""The command's failure lines, now that the solvers' errors are recognised without importing them.

``codesign.cli`` used to import ``codesign.optimize`` (CasADi, numpy, the model) at start-up only to
name ``SolveError`` in an ``except`` clause, so that even ``validate`` paid for the optimizer.  The
errors are now looked up in ``sys.modules`` (issue 17); these tests pin that every kind still ends
as before: a solver's failure one line ``the solver failed`` (exit 1), a bug of ours one line
``internal error`` (exit 1), a bad task exit 2 — and that ``validate`` imports no optimizer.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

import codesign
from codesign import cli
from codesign.nlp import SolveError
from codesign.sizing import SizingError

ROOT = Path(__file__).resolve().parents[1]
TASK = ROOT / "problems" / "mit_leglab_prototype.yaml"


class _Subclassed(SolveError):
    """A solver's failure of a more particular kind: still the solver's."""


@pytest.mark.parametrize("error", [SolveError("no answer"), SizingError("not a geometric program"),
                                   _Subclassed("stalled")], ids=["solve", "sizing", "subclass"])
def test_a_solver_failure_is_one_line_exit_1(monkeypatch, capsys, tmp_path, error):
    def fail(problem):
        raise error

    monkeypatch.setattr(codesign, "solve", fail)
    code = cli.main(["solve", str(TASK), "--no-report", "-o", str(tmp_path / "out")])
    assert code == cli.EXIT_INTERNAL
    assert capsys.readouterr().err == f"codesign: the solver failed: {error}\n"


def test_a_bug_is_one_line_internal_error(monkeypatch, capsys, tmp_path):
    def fail(problem):
        raise RuntimeError("a bug")

    monkeypatch.setattr(codesign, "solve", fail)
    monkeypatch.delenv("CODESIGN_DEBUG", raising=False)
    code = cli.main(["solve", str(TASK), "--no-report", "-o", str(tmp_path / "out")])
    assert code == cli.EXIT_INTERNAL
    err = capsys.readouterr().err
    assert err == "codesign: internal error: RuntimeError: a bug (set CODESIGN_DEBUG=1 for the traceback)\n"


def test_a_solver_failure_is_recognised_even_when_debugging(monkeypatch, capsys, tmp_path):
    # As before the change: CODESIGN_DEBUG shows the traceback of bugs only.
    def fail(problem):
        raise SolveError("no answer")

    monkeypatch.setattr(codesign, "solve", fail)
    monkeypatch.setenv("CODESIGN_DEBUG", "1")
    assert cli.main(["solve", str(TASK), "--no-report", "-o", str(tmp_path / "out")]) == cli.EXIT_INTERNAL
    assert capsys.readouterr().err == "codesign: the solver failed: no answer\n"


_MODULES = """
import contextlib, io, json, sys
from codesign.cli import main
with contextlib.redirect_stdout(io.StringIO()):
    code = main(json.loads(sys.argv[1]))
print(json.dumps({"code": code, "modules": sorted(m for m in sys.modules if m.split(".")[0] in
                  ("casadi", "codesign", "matplotlib"))}))
"""


def _run(*args):
    proc = subprocess.run([sys.executable, "-c", _MODULES, json.dumps(list(args))], capture_output=True, text=True,
                          check=False, cwd=ROOT, timeout=300)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_validate_imports_no_optimizer():
    got = _run("validate", str(TASK))
    assert got["code"] == 0
    # (pint itself imports numpy and the top of scipy, when they are installed.)
    assert [m for m in got["modules"] if m.split(".")[0] in ("casadi", "matplotlib")] == []
    assert "codesign.optimize" not in got["modules"] and "codesign.nlp" not in got["modules"]


def test_validate_still_reads_a_tasks_catalogs(tmp_path):
    # The catalog module (and with it the optimizer) is imported for a task that names catalogs only.
    task = (ROOT / "problems" / "mit_leglab_parts.yaml").read_text(encoding="utf-8")
    (tmp_path / "catalogs").mkdir()
    springs = (ROOT / "problems" / "catalogs" / "die_springs_iso10243.yaml").read_text(encoding="utf-8")
    # A catalog file that exists but holds no parts: only the catalog module reads it.
    (tmp_path / "catalogs" / "die_springs_iso10243.yaml").write_text(springs, encoding="utf-8")
    (tmp_path / "catalogs" / "servo_valves.yaml").write_text("valves: []\n", encoding="utf-8")
    (tmp_path / "t.yaml").write_text(task, encoding="utf-8")
    proc = subprocess.run([sys.executable, "-m", "codesign", "validate", str(tmp_path / "t.yaml")],
                          capture_output=True, text=True, check=False, cwd=ROOT, timeout=300)
    assert proc.returncode == 2 and len(proc.stderr.splitlines()) == 1 and "servo_valves.yaml" in proc.stderr
    assert _run("validate", str(ROOT / "problems" / "mit_leglab_parts.yaml"))["code"] == 0
