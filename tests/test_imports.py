"""Imports only where used (issue 17), and pint's definitions cache never in the way.

Each check runs in a fresh interpreter, where ``sys.modules`` shows what a command
really imported:

* ``import codesign.cli`` and ``codesign validate`` import none of scipy.optimize,
  cvxpy, matplotlib, dask;
* ``codesign pareto`` imports matplotlib for its one figure (in the figure's child process, or in
  its own with ``CODESIGN_FORK=0``), but not scipy.optimize (the dense check's polish is
  numpy), cvxpy (no GP) nor dask;
* the task parses to the same SI values with pint's cache in a fresh folder (which
  pint creates), in a folder it cannot make, and over a cache whose files are
  garbage (then the definitions are parsed as if there were no cache).

(Unwritable: a cache folder below a file, which not even root can make.)
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TASK = ROOT / "problems" / "mit_leglab_prototype.yaml"
HEAVY = ("scipy.optimize", "cvxpy", "matplotlib", "dask")

_RUN = """
import contextlib, io, json, sys
args = json.loads(sys.argv[1])
out = io.StringIO()
if args:  # what the command runs (its entry point then leaves by os._exit, so the modules are read here)
    from codesign.cli import main
    with contextlib.redirect_stdout(out):
        try:
            code = main(args)
        except SystemExit as e:
            code = e.code
else:
    import codesign.cli
    code = 0
print(json.dumps({"code": code, "modules": sorted(m for m in sys.modules if m.split(".")[0] in
                  ("scipy", "cvxpy", "matplotlib", "dask"))}))
"""


def _env(**extra):
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PYTHONPATH"] = str(ROOT)
    env.update(extra)
    return env


def _imported(*args, **env):
    proc = subprocess.run([sys.executable, "-c", _RUN, json.dumps(list(args))], capture_output=True, text=True,
                          check=False, cwd=ROOT, env=_env(**env), timeout=300)
    assert proc.returncode == 0, proc.stderr
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    return got["code"], set(got["modules"])


def _loaded(modules, name):
    return name in modules or any(m.startswith(name + ".") for m in modules)


@pytest.mark.parametrize("args", [(), ("validate", str(TASK))], ids=["import", "validate"])
def test_cli_and_validate_import_nothing_heavy(args):
    code, modules = _imported(*args)
    assert code in (0, None)
    assert [m for m in HEAVY if _loaded(modules, m)] == []


@pytest.mark.parametrize("child", ["1", "0"], ids=["figure-process", "in-process"])
def test_pareto_imports_matplotlib_only_for_its_figure(tmp_path, child):
    # With the figure's child process (codesign.report.painter) matplotlib is imported there, not in the
    # command's own process; drawn in-process (CODESIGN_FORK=0) the command imports it itself.
    code, modules = _imported("pareto", str(TASK), "--points", "5", "-o", str(tmp_path / "out"),
                              CODESIGN_FORK=child)
    assert code in (0, None)
    assert (tmp_path / "out" / "pareto.png").is_file()
    assert _loaded(modules, "matplotlib") == (child == "0")
    assert [m for m in ("scipy.optimize", "cvxpy", "dask") if _loaded(modules, m)] == []


_PARSE = """
import json
from codesign import load_problem
p = load_problem(__import__("sys").argv[1])
print(json.dumps({"parameters": {q.name: [q.value] if q.fixed else [q.lower, q.upper] for q in p.parameters},
                  "requirements": {r.name: [r.required, r.point_force, r.band] for r in p.requirements}}))
"""


def _parsed(cache_home: Path):
    proc = subprocess.run([sys.executable, "-c", _PARSE, str(TASK)], capture_output=True, text=True, check=False,
                          cwd=ROOT, env=_env(XDG_CACHE_HOME=str(cache_home)), timeout=300)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def test_pint_cache_fresh_readonly_and_garbage(tmp_path):
    fresh = _parsed(tmp_path / "fresh")  # pint makes its folder and fills it
    written = sorted((tmp_path / "fresh" / "pint").iterdir())
    assert written, "pint wrote no cache in the user cache folder"
    assert not (ROOT / "pint").exists()
    memo = tmp_path / "fresh" / "codesign" / "units.json"  # codesign's own memo of pint's answers
    assert memo.is_file()
    memo.unlink()  # (else pint, every unit known, is not even imported: tests/test_units_memo.py)
    again = _parsed(tmp_path / "fresh")  # read back from the cache
    # A cache folder that cannot be made, even by root (who writes through a mode 555): below a file.
    blocked = tmp_path / "a_file"
    blocked.write_text("not a folder\n")
    cannot_write = _parsed(blocked)
    for path in written:  # a cache that cannot be read back
        path.write_text("garbage\n")
    memo.unlink()
    garbage = _parsed(tmp_path / "fresh")
    assert fresh == again == cannot_write == garbage
