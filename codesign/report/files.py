"""Writing results into a folder the user may share with their own files.

codesign writes only the files it owns, and knows which those are from a
manifest, ``DIR/.codesign-manifest.json``: the relative path and SHA-256 of
every file the last runs wrote there.  A run

1. checks the folder first (:func:`check_output_dir`: a folder, writable, no
   file of the user's where one of ours would go) — before any work;
2. writes all its files into a hidden staging folder inside ``DIR``
   (``.codesign-staging-<pid>-…``), each fsynced;
3. commits: a journal (``.codesign-journal.json``) records the plan, then the
   previous versions are moved aside, the new files renamed into place
   (``os.replace``, atomic per file), the manifest replaced, the journal
   removed.  Ctrl-C is held back during these few renames.

A file is replaced or removed only when the manifest lists it and its bytes
still have the recorded hash: anything else in ``DIR`` — the user's files,
a file named like one of ours that we did not write, a file of ours the user
has since edited, a subfolder we do not own (a sweep's ``points/``, a
``catalogs/`` folder) — is never touched, moved or deleted.  A run that is
not a merge (``solve``) removes the files of the previous manifest it does not
write again, so a report never mixes two runs; a merge (``pareto``,
``simulate``, ``sweep``) replaces only its own files.

If the commit fails (an exception), it is rolled back: the old complete set
is restored.  If the process is killed during the commit, the journal is left
and the next codesign run into ``DIR`` rolls it forward (every new file was
complete and fsynced before the journal was written), so the folder holds
the old complete set or the new complete set, never a mix that lasts.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import os
import re
import shutil
import signal
import tempfile
import threading
from pathlib import Path, PurePosixPath
from typing import Callable, Iterable

from ..spec import SpecError

__all__ = ["write_atomically", "write_json", "check_output_dir", "read_manifest", "OutputError",
           "InterruptedAfterWrite", "MANIFEST", "JOURNAL", "write_file_atomically"]

MANIFEST = ".codesign-manifest.json"
JOURNAL = ".codesign-journal.json"
_STAGING = ".codesign-staging-"
_STAGING_RE = re.compile(r"^\.codesign-staging-(\d+)-[A-Za-z0-9_]+$")
_FORMAT = 1


class OutputError(SpecError):
    """The results folder cannot be used (exit 2, one line naming it)."""

    def __init__(self, path: str | os.PathLike, message: str):
        super().__init__(str(path), [("", message)])


class InterruptedAfterWrite(KeyboardInterrupt):
    """Ctrl-C arrived while results were being committed; they were committed whole first."""

    def __init__(self, out_dir: Path):
        super().__init__(str(out_dir))
        self.out_dir = out_dir


def write_json(path: Path, data: dict) -> None:
    """``data`` as indented JSON; non-finite numbers are refused, not written as NaN."""
    path.write_text(json.dumps(data, indent=2, allow_nan=False) + "\n", encoding="utf-8")


# -- small helpers ------------------------------------------------------------
def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:  # some filesystems cannot fsync a folder; the rename is still atomic
        pass
    finally:
        os.close(fd)


def write_file_atomically(path: Path, data: bytes) -> None:
    """``data`` into ``path`` whole or not at all: written to a temporary file beside it, fsynced,
    renamed over it, the folder fsynced; the file gets the mode ``open`` would give it."""
    # The temporary name is a staging name: a run killed here leaves nothing the next run keeps.
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f"{_STAGING}{os.getpid()}-")
    try:
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes it private; results are not
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    _fsync_dir(path.parent)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _safe_rel(rel: str) -> bool:
    p = PurePosixPath(rel)
    return bool(rel) and not p.is_absolute() and ".." not in p.parts and p.parts[0] not in (MANIFEST, JOURNAL)


def read_manifest(out_dir: str | os.PathLike) -> dict:
    """The manifest of ``out_dir``: ``{"files": {rel: {"sha256", "bytes"}}, "dirs": [rel, …]}`` (empty if none)."""
    path = Path(out_dir) / MANIFEST
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {"files": {}, "dirs": []}
    files = data.get("files") if isinstance(data, dict) else None
    if not isinstance(files, dict):
        return {"files": {}, "dirs": []}
    files = {k: v for k, v in files.items()
             if isinstance(k, str) and _safe_rel(k) and isinstance(v, dict) and isinstance(v.get("sha256"), str)}
    dirs = [d for d in data.get("dirs", []) if isinstance(d, str) and _safe_rel(d)]
    return {"files": files, "dirs": dirs}


def _manifest_bytes(files: dict, dirs: Iterable[str]) -> bytes:
    from .. import __version__

    data = {"format": _FORMAT, "written_by": f"codesign {__version__}",
            "note": "files codesign wrote here; it replaces or removes only these (and only while unchanged)",
            "files": {k: files[k] for k in sorted(files)}, "dirs": sorted(set(dirs))}
    return (json.dumps(data, indent=2) + "\n").encode("utf-8")


def _owned(out: Path, rel: str, manifest: dict) -> bool:
    """True when ``rel`` is ours: listed, a regular file, and its bytes unchanged since we wrote it."""
    entry = manifest["files"].get(rel)
    path = out / rel
    if entry is None or path.is_symlink() or not path.is_file():
        return False
    try:
        return _sha256(path) == entry["sha256"]
    except OSError:
        return False


@contextlib.contextmanager
def _locked(out: Path):
    """An exclusive lock on the folder itself (no lock file in the user's folder), where flock exists."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        yield
        return
    fd = os.open(out, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # releases the lock


@contextlib.contextmanager
def _sigint_held():
    """Hold Ctrl-C back for the few renames of a commit; ``pending`` tells whether one came."""
    pending: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield pending
        return
    previous = signal.getsignal(signal.SIGINT)
    signal.signal(signal.SIGINT, lambda signum, frame: pending.append(signum))
    try:
        yield pending
    finally:
        signal.signal(signal.SIGINT, previous)


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:
        return True
    return True


# -- recovery -------------------------------------------------------------------
def _recover(out: Path) -> None:
    """Roll forward a commit that was killed half-way; drop staging folders of dead runs."""
    journal = out / JOURNAL
    if journal.is_file() and not journal.is_symlink():
        try:
            plan = json.loads(journal.read_text(encoding="utf-8"))
            staging = out / plan["staging"]
            install, remove, old = list(plan["install"]), list(plan["remove"]), dict(plan["old"])
            manifest = plan["manifest"]
        except (OSError, ValueError, KeyError, TypeError):
            plan = None
        if plan is not None and _STAGING_RE.match(plan["staging"]) and all(map(_safe_rel, install + remove)):
            backup = staging / "old"
            for rel in remove + install:
                path = out / rel
                if rel in old and path.is_file() and not path.is_symlink() and _sha256(path) == old[rel]:
                    (backup / rel).parent.mkdir(parents=True, exist_ok=True)
                    os.replace(path, backup / rel)
            for rel in install:
                src, path = staging / "new" / rel, out / rel
                if not src.is_file():
                    continue
                if path.exists() or path.is_symlink():  # something the user put there since: theirs
                    manifest["files"].pop(rel, None)
                    continue
                path.parent.mkdir(parents=True, exist_ok=True)
                os.replace(src, path)
            write_file_atomically(out / MANIFEST, _manifest_bytes(manifest["files"], manifest["dirs"]))
            shutil.rmtree(staging, ignore_errors=True)
        journal.unlink()
        _fsync_dir(out)
    for item in out.iterdir():
        m = _STAGING_RE.match(item.name)
        if m and not item.is_symlink() and not _pid_alive(int(m.group(1))):
            if item.is_dir():
                shutil.rmtree(item, ignore_errors=True)
            else:
                with contextlib.suppress(OSError):
                    item.unlink()


# -- checking the folder ------------------------------------------------------
def _missing_parents(out: Path) -> list[Path]:
    """The folders of ``out``'s path that do not exist yet, deepest first."""
    missing = []
    p = out
    while not p.exists() and not p.is_symlink() and p != p.parent:
        missing.append(p)
        p = p.parent
    return missing


def _remove_empty(folders: list[Path]) -> None:
    for d in folders:  # deepest first; only folders this run created, only when empty
        try:
            d.rmdir()
        except OSError:
            break


def check_output_dir(out_dir: str | os.PathLike, names: Iterable[str] = (), keep: bool = False) -> Path:
    """Make sure codesign can write its results into ``out_dir`` — before any work.

    Creates the folder to prove it can (and removes it again unless ``keep``: a
    run that fails later leaves nothing behind), proves it writable with a probe
    file (created and removed), finishes a commit a killed run left half-done,
    and refuses a folder where one of ``names`` (relative paths) is a file or
    folder codesign did not write.

    Raises
    ------
    OutputError
        One line: ``DIR: what is wrong``.
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise OutputError(out, "-o expected a folder, but this is a file (choose another folder)")
    created = _missing_parents(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise OutputError(out, "cannot create the results folder: a part of the path is a file") from None
    except OSError as exc:
        raise OutputError(out, f"cannot create the results folder ({exc.strerror or exc.__class__.__name__})") from None
    try:
        try:
            fd, probe = tempfile.mkstemp(dir=out, prefix=f"{_STAGING}{os.getpid()}-probe")
            os.close(fd)
            os.unlink(probe)
        except OSError as exc:
            raise OutputError(out, "the results folder is not writable "
                                   f"({exc.strerror or exc.__class__.__name__})") from None
        with _locked(out):
            _recover(out)
        manifest = read_manifest(out)
        for rel in names:
            conflict = _conflict(out, rel, manifest)
            if conflict:
                raise OutputError(out, conflict)
    except BaseException:
        _remove_empty(created)
        raise
    if not keep:
        _remove_empty(created)
    return out


def _conflict(out: Path, rel: str, manifest: dict) -> str | None:
    """Why codesign may not write ``rel`` in ``out`` (None when it may)."""
    parts = PurePosixPath(rel).parts
    for k in range(1, len(parts)):  # every folder on the way must be a real folder
        sub = out.joinpath(*parts[:k])
        if sub.is_symlink() or (sub.exists() and not sub.is_dir()):
            return f"'{'/'.join(parts[:k])}' is not a folder codesign can write into (move it or choose another -o)"
    path = out / rel
    if not (path.exists() or path.is_symlink()):
        return None
    if _owned(out, rel, manifest):
        return None
    why = "was changed since codesign wrote it" if rel in manifest["files"] else "was not written by codesign"
    return f"'{rel}' {why}; codesign will not overwrite it (move it away or choose another -o)"


# -- writing ------------------------------------------------------------------
def _staged_files(root: Path) -> list[str]:
    out = []
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames.sort()
        for name in sorted(filenames):
            path = Path(dirpath) / name
            if path.is_symlink():
                raise ValueError(f"a results writer made a symbolic link: {path}")
            out.append(path.relative_to(root).as_posix())
    return out


def write_atomically(out_dir: str | os.PathLike, fill: Callable[[Path], None], merge: bool = False) -> Path:
    """Call ``fill(tmp)`` to write a run's files into a staging folder, then commit them into ``out_dir``.

    Parameters
    ----------
    out_dir : path
        The results folder; may hold anything else (see the module docstring).
    fill : callable
        Writes every file of the run into the (empty) folder it is given.
    merge : bool
        Keep the files of earlier runs that this run does not write; otherwise
        those listed in the manifest (and unchanged) are removed.

    Returns
    -------
    Path
        ``out_dir``.

    Raises
    ------
    OutputError
        The folder cannot be used, or holds a file of the user's where one of
        ours would go; nothing is written.
    InterruptedAfterWrite
        Ctrl-C came during the commit: the results were committed whole first.
    """
    created = _missing_parents(Path(out_dir))
    out = check_output_dir(out_dir, keep=True)
    staging = Path(tempfile.mkdtemp(prefix=f"{_STAGING}{os.getpid()}-", dir=out))
    committed = False
    keep: list[Path] = []  # the staging folder, when a failed commit could not be undone
    umask = _umask()
    try:
        new_root = staging / "new"
        new_root.mkdir()
        fill(new_root)
        rels = _staged_files(new_root)
        files = {}
        for rel in rels:
            path = new_root / rel
            os.chmod(path, 0o666 & ~umask)  # results are as readable as any file the user makes
            with open(path, "rb") as fh:
                os.fsync(fh.fileno())
            files[rel] = {"sha256": _sha256(path), "bytes": path.stat().st_size}
        for dirpath, _, _ in os.walk(new_root):
            _fsync_dir(Path(dirpath))
        with _locked(out):
            _recover(out)
            _commit(out, staging, files, merge, keep)
        committed = True
    except OSError as exc:
        if exc.errno in _FULL:  # the folder's disk, not our code: one line naming it (exit 2), as for a read-only one
            raise OutputError(out, f"cannot write the results ({exc.strerror})") from None
        raise
    finally:
        if not keep:
            shutil.rmtree(staging, ignore_errors=True)
        if not committed and not keep:
            _remove_empty(created)  # a folder this run made for results it never wrote
    return out


#: The errors of a results folder whose disk is full or over its quota.
_FULL = {errno.ENOSPC, errno.EDQUOT}


def _commit(out: Path, staging: Path, files: dict, merge: bool, keep: list) -> None:
    old = read_manifest(out)
    for rel in files:
        conflict = _conflict(out, rel, old)
        if conflict:
            raise OutputError(out, conflict)
    old_owned = {rel: e["sha256"] for rel, e in old["files"].items() if _owned(out, rel, old)}
    remove = [] if merge else [rel for rel in old_owned if rel not in files]
    kept = {rel: old["files"][rel] for rel in old_owned if merge and rel not in files}
    new_dirs = {PurePosixPath(rel).parent.as_posix() for rel in files} - {"."}
    new_dirs = {d for d in new_dirs if not (out / d).exists()}
    dirs = set(old["dirs"]) | new_dirs
    manifest = {"files": {**kept, **files}, "dirs": sorted(dirs)}
    plan = {"staging": staging.name, "install": sorted(files), "remove": sorted(remove),
            "old": {rel: old_owned[rel] for rel in old_owned if rel in files or rel in remove},
            "manifest": manifest}
    backup = staging / "old"
    moved: list[str] = []  # old files moved aside
    placed: list[str] = []  # new files in place
    with _sigint_held() as pending:
        write_file_atomically(out / JOURNAL, (json.dumps(plan) + "\n").encode("utf-8"))
        try:
            for rel in sorted(remove) + sorted(r for r in files if r in old_owned):
                (backup / rel).parent.mkdir(parents=True, exist_ok=True)
                os.replace(out / rel, backup / rel)
                moved.append(rel)
            for rel in sorted(files):
                (out / rel).parent.mkdir(parents=True, exist_ok=True)
                os.replace(staging / "new" / rel, out / rel)
                placed.append(rel)
            write_file_atomically(out / MANIFEST, _manifest_bytes(manifest["files"], manifest["dirs"]))
        except BaseException:
            if not _rollback(out, staging, moved, placed):
                keep.append(staging)
            raise
        (out / JOURNAL).unlink()
        # Folders we created and no longer need go, but only when empty.
        for d in sorted(dirs, key=lambda d: -d.count("/")):
            if not any(PurePosixPath(rel).parent.as_posix() == d for rel in manifest["files"]):
                with contextlib.suppress(OSError):
                    (out / d).rmdir()
        _fsync_dir(out)
    if pending:
        raise InterruptedAfterWrite(out)


def _rollback(out: Path, staging: Path, moved: list[str], placed: list[str]) -> bool:
    """Undo a commit that failed half-way: the new files out, the old ones back.

    Returns False when that failed too: the journal then stays, and so must the
    staging folder, so that the next run rolls the commit forward.
    """
    ok = True
    for rel in reversed(placed):
        try:
            os.replace(out / rel, staging / "new" / rel)
        except OSError:
            ok = False
    for rel in reversed(moved):
        try:
            os.replace(staging / "old" / rel, out / rel)
        except OSError:
            ok = False
    if ok:
        with contextlib.suppress(OSError):
            (out / JOURNAL).unlink()
    return ok
