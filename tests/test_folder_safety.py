"""A project folder full of the user's files survives every command; results are whole or not at all.

Each check compares the user's files byte for byte with what the test itself wrote before the
command, and the results with the set of files the command documents (DESIGN.md, README).
"""

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import codesign
from codesign.cli import main
from codesign.report.files import write_atomically

MANIFEST = ".codesign-manifest.json"  # README: what codesign wrote in a folder

ROOT = Path(__file__).resolve().parent.parent
PROTOTYPE = ROOT / "problems" / "mit_leglab_prototype.yaml"
CATALOG = ROOT / "problems" / "catalogs" / "die_springs_iso10243.yaml"

FRONT = {"pareto.csv", "pareto.json", "pareto.png"}


def _project(root: Path) -> dict[str, bytes]:
    """A folder as a user keeps it: task files, catalogs, notes, a sweep's points, figures of their own."""
    files = {
        "tasks/leg.yaml": PROTOTYPE.read_bytes(),
        "tasks/leg_notes.txt": b"why 10 kN/m: the knee must feel soft\n",
        "tasks/figures/sketch.svg": b"<svg>the user's sketch</svg>\n",
        "catalogs/springs.yaml": CATALOG.read_bytes(),
        "notes.md": b"# lab notes\n",
        "design.json.orig": b"{\"mine\": true}\n",
        "points/0123456789abcdef.json": b"{\"a sweep point of another study\": 1}\n",
        "figures/sketch.svg": b"<svg>another sketch</svg>\n",
        "figures/bode_force.svg.keep": b"kept\n",
        "results.txt": b"measured 312 kN/m\n",
    }
    for rel, data in files.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_bytes(data)
    return files


def _intact(root: Path, files: dict[str, bytes]) -> None:
    for rel, data in files.items():
        assert (root / rel).is_file(), f"{rel} was removed"
        assert (root / rel).read_bytes() == data, f"{rel} was changed"


def _ours(root: Path) -> set[str]:
    return set(json.loads((root / MANIFEST).read_text())["files"])


@pytest.fixture()
def project(tmp_path, monkeypatch):
    root = tmp_path / "project"
    root.mkdir()
    files = _project(root)
    monkeypatch.chdir(root)
    return root, files


@pytest.mark.parametrize("where", ["absolute", "dot", "task folder"])
def test_solve_and_pareto_leave_the_users_files(project, where, capsys):
    root, files = project
    out = {"absolute": str(root), "dot": ".", "task folder": "tasks"}[where]
    out_path = root if where != "task folder" else root / "tasks"
    assert main(["solve", "tasks/leg.yaml", "--no-report", "-o", out]) == 0
    _intact(root, files)
    assert _ours(out_path) == {"design.json"}
    assert main(["pareto", "tasks/leg.yaml", "--points", "3", "-o", out]) == 0
    _intact(root, files)
    assert _ours(out_path) == {"design.json"} | FRONT  # pareto merges: design.json stays
    # A new solve replaces its own files and removes the other files of ours, so no
    # folder mixes two runs; the user's files stay.
    assert main(["solve", "tasks/leg.yaml", "--no-report", "-o", out]) == 0
    _intact(root, files)
    assert _ours(out_path) == {"design.json"}
    assert not any((out_path / f).exists() for f in FRONT)


def test_full_solve_simulate_and_sweep_leave_the_users_files(project):
    root, files = project
    assert main(["solve", "tasks/leg.yaml", "-o", "."]) == 0
    _intact(root, files)
    ours = _ours(root)
    assert {"design.json", "report.html", "report.md"} | FRONT <= ours
    figures = {f for f in ours if f.startswith("figures/")}
    assert figures and all((root / f).is_file() for f in figures)
    assert main(["simulate", "tasks/leg.yaml", "-o", "."]) == 0
    _intact(root, files)
    assert _ours(root) == ours | {"simulation.json", "simulation.png"}
    # Back to design.json alone: our figures go, the user's figures/ and its files stay.
    assert main(["solve", "tasks/leg.yaml", "--no-report", "-o", str(root)]) == 0
    _intact(root, files)
    assert _ours(root) == {"design.json"}
    assert not any((root / f).exists() for f in figures)
    assert sorted(p.name for p in (root / "figures").iterdir()) == ["bode_force.svg.keep", "sketch.svg"]
    assert not (root / "report.md").exists()


def test_sweep_into_the_project_folder_leaves_the_users_files(project):
    pytest.importorskip("distributed")
    root, files = project
    proc = subprocess.run([sys.executable, "-m", "codesign", "sweep", "tasks/leg.yaml", "--vary",
                           "requirements.impedance.max=12 kN/m:12 kN/m:1", "--workers", "1", "-o", "tasks"],
                          capture_output=True, text=True, timeout=300, cwd=root,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert proc.returncode == 0, proc.stderr
    _intact(root, files)
    assert _ours(root / "tasks") == {"sweep.csv", "sweep.png", "sweep.md"}
    assert len(list((root / "tasks" / "points").glob("*.json"))) == 1


def _no_work(monkeypatch):
    def refuse(*a, **k):
        raise AssertionError("the command started its work before checking -o")

    import codesign.simulate as simulate_module

    for name in ("solve", "pareto_front"):
        monkeypatch.setattr(codesign, name, refuse)
    monkeypatch.setattr(simulate_module, "simulate", refuse)


@pytest.mark.parametrize("command", [["solve", "--no-report"], ["solve"], ["pareto"], ["simulate"]])
def test_a_file_named_like_ours_is_refused_before_any_work(project, command, monkeypatch, capsys):
    root, files = project
    name = {"pareto": "pareto.csv", "simulate": "simulation.json"}.get(command[0], "design.json")
    (root / name).write_bytes(b"the user's own file\n")
    _no_work(monkeypatch)
    assert main([command[0], "tasks/leg.yaml", *command[1:], "-o", "."]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and name in err
    assert (root / name).read_bytes() == b"the user's own file\n"
    _intact(root, files)
    assert not (root / MANIFEST).exists()


def test_a_file_of_ours_the_user_edited_is_theirs(project, capsys):
    root, files = project
    assert main(["solve", "tasks/leg.yaml", "--no-report", "-o", "."]) == 0
    (root / "design.json").write_text("edited by hand\n")
    assert main(["solve", "tasks/leg.yaml", "--no-report", "-o", "."]) == 2
    assert (root / "design.json").read_text() == "edited by hand\n"
    assert "design.json" in capsys.readouterr().err


@pytest.mark.parametrize("command", [["solve", "--no-report"], ["pareto"], ["simulate"]])
def test_o_a_file_is_exit_2_before_any_work_and_the_file_intact(project, command, monkeypatch, capsys):
    root, files = project
    _no_work(monkeypatch)
    for target in ("notes.md", "notes.md/sub"):
        assert main([command[0], "tasks/leg.yaml", *command[1:], "-o", target]) == 2
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and "notes.md" in err
    _intact(root, files)


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_o_a_read_only_folder_is_exit_2_before_any_work(project, monkeypatch, capsys):
    root, files = project
    ro = root / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    _no_work(monkeypatch)
    try:
        assert main(["solve", "tasks/leg.yaml", "-o", str(ro)]) == 2
    finally:
        ro.chmod(0o700)
    assert "not writable" in capsys.readouterr().err


def _fill(version: str):
    def fill(tmp: Path) -> None:
        (tmp / "a.json").write_text(f"a {version}\n")
        (tmp / "b.csv").write_text(f"b {version}\n")
        (tmp / "figures").mkdir()
        (tmp / "figures" / "c.svg").write_text(f"c {version}\n")
        if version == "old":
            (tmp / "only_old.md").write_text("old\n")
    return fill


def _state(root: Path) -> dict[str, str]:
    return {p.relative_to(root).as_posix(): p.read_text() for p in root.rglob("*")
            if p.is_file() and not p.name.startswith(".codesign")}


OLD = {"a.json": "a old\n", "b.csv": "b old\n", "figures/c.svg": "c old\n", "only_old.md": "old\n"}
NEW = {"a.json": "a new\n", "b.csv": "b new\n", "figures/c.svg": "c new\n"}


def _fail_at_rename(monkeypatch, n: int, error: OSError) -> None:
    """Make the ``n``-th ``os.replace``/``os.rename`` from now on (counted together) raise ``error``."""
    calls = {"n": 0}

    def failing(real):
        def op(src, dst, *a, **kw):
            calls["n"] += 1
            if calls["n"] == n:
                raise error
            return real(src, dst, *a, **kw)
        return op

    monkeypatch.setattr(os, "replace", failing(os.replace))
    monkeypatch.setattr(os, "rename", failing(os.rename))


def test_a_failure_between_renames_leaves_the_old_complete_set(tmp_path, monkeypatch):
    user = {"notes.md": "mine\n", "figures/sketch.svg": "mine too\n"}
    for k in range(12):  # every rename of the commit in turn
        root = tmp_path / f"run{k}"
        root.mkdir()
        for rel, text in user.items():
            (root / rel).parent.mkdir(exist_ok=True)
            (root / rel).write_text(text)
        write_atomically(root, _fill("old"))
        real_replace, real_rename = os.replace, os.rename
        _fail_at_rename(monkeypatch, k + 1, OSError("injected failure"))
        try:
            write_atomically(root, _fill("new"))
            failed = False
        except OSError:
            failed = True
        finally:
            monkeypatch.setattr(os, "replace", real_replace)
            monkeypatch.setattr(os, "rename", real_rename)
        state = _state(root)
        assert state == {**user, **(NEW if not failed else OLD)}, (k, state)
        from codesign.report.files import check_output_dir

        check_output_dir(root)  # the next run finds nothing to finish
        assert _state(root) == state
        assert not [p for p in root.iterdir() if p.name.startswith(".codesign-staging")]


def test_a_full_disk_is_one_line_naming_the_folder_and_leaves_the_old_set(tmp_path, monkeypatch, capsys):
    """ENOSPC while the files are written or at any rename of the commit: an OutputError naming the
    folder (the command's exit 2, one line), the earlier complete set and the user's files as they were."""
    import errno

    from codesign.report.files import OutputError

    user = {"notes.md": "mine\n"}
    full = OSError(errno.ENOSPC, "No space left on device")

    def filling(tmp):
        _fill("new")(tmp)
        raise full

    for k in range(-1, 6):  # -1: while the files are written; k >= 0: at the commit's k-th rename
        root = tmp_path / f"run{k + 1}"
        root.mkdir()
        (root / "notes.md").write_text(user["notes.md"])
        write_atomically(root, _fill("old"))
        real_replace, real_rename = os.replace, os.rename
        if k >= 0:
            _fail_at_rename(monkeypatch, k + 1, full)
        try:
            with pytest.raises(OutputError) as got:
                write_atomically(root, filling if k < 0 else _fill("new"))
        finally:
            monkeypatch.setattr(os, "replace", real_replace)
            monkeypatch.setattr(os, "rename", real_rename)
        assert "No space left on device" in str(got.value) and str(root) in str(got.value)
        assert _state(root) == {**user, **OLD}, k
        assert not [p for p in root.iterdir() if p.name.startswith(".codesign-staging")]


KILLER = textwrap.dedent("""
    import os, signal, sys
    from pathlib import Path
    sys.path.insert(0, {tests!r})
    from test_folder_safety import _fill
    from codesign.report import files
    root, k = Path(sys.argv[1]), int(sys.argv[2])
    n = [0]
    real = os.replace
    def replace(src, dst):
        n[0] += 1
        if n[0] == k:
            os.kill(os.getpid(), signal.SIGKILL)
        return real(src, dst)
    files.os.replace = replace
    files.write_atomically(root, _fill("new"))
""")


def test_a_kill_during_the_commit_leaves_one_complete_set(tmp_path):
    script = tmp_path / "killer.py"
    script.write_text(KILLER.format(tests=str(ROOT / "tests")))
    for k in (1, 3, 5, 7, 9):  # the journal, moving aside, placing, the manifest
        root = tmp_path / f"run{k}"
        root.mkdir()
        (root / "notes.md").write_text("mine\n")
        write_atomically(root, _fill("old"))
        proc = subprocess.run([sys.executable, str(script), str(root), str(k)], capture_output=True, text=True,
                              env=dict(os.environ, PYTHONPATH=str(ROOT)), timeout=60)
        assert proc.returncode in (0, -signal.SIGKILL), proc.stderr
        from codesign.report.files import check_output_dir

        check_output_dir(root)  # what the next codesign run does first
        state = _state(root)
        assert state in ({"notes.md": "mine\n", **OLD}, {"notes.md": "mine\n", **NEW}), (k, state)
        if proc.returncode == -signal.SIGKILL and k > 1:
            assert state == {"notes.md": "mine\n", **NEW}  # rolled forward from the journal
        assert not [p for p in root.iterdir() if p.name.startswith(".codesign-staging")]


def test_the_working_directory_as_output_keeps_the_task(tmp_path, monkeypatch):
    shutil.copy(PROTOTYPE, tmp_path / "task.yaml")
    monkeypatch.chdir(tmp_path)
    assert main(["solve", "task.yaml", "--no-report", "-o", str(tmp_path)]) == 0
    assert (tmp_path / "task.yaml").read_bytes() == PROTOTYPE.read_bytes()
