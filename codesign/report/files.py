"""Writing results: whole or not at all.

Everything of one run is written into a fresh temporary folder beside the
destination, then renamed into place, so a failed or interrupted run never
leaves half-written results (and an earlier complete set stays until the new
one is whole).
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Callable

__all__ = ["write_atomically", "write_json"]


def write_json(path: Path, data: dict) -> None:
    """``data`` as indented JSON; non-finite numbers are refused, not written as NaN."""
    path.write_text(json.dumps(data, indent=2, allow_nan=False) + "\n", encoding="utf-8")


def write_atomically(out_dir: str | os.PathLike, fill: Callable[[Path], None], merge: bool = False) -> Path:
    """Call ``fill(tmp)`` to write into a temporary folder, then move it to ``out_dir``.

    Parameters
    ----------
    out_dir : path
        The results folder; replaced whole if it exists (unless ``merge``).
    fill : callable
        Writes every file of the run into the folder it is given.
    merge : bool
        Keep the other files of an existing ``out_dir`` and replace only the
        ones ``fill`` wrote, each by an atomic rename, after all are written.

    Returns
    -------
    Path
        ``out_dir``.
    """
    out = Path(out_dir)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent))
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o777 & ~umask)  # mkdtemp makes it private; results are not
    try:
        fill(tmp)
        if merge and out.is_dir():
            for item in sorted(tmp.iterdir()):
                os.replace(item, out / item.name)
            shutil.rmtree(tmp, ignore_errors=True)
        elif out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".old", dir=out.parent))
            old.rmdir()
            out.rename(old)
            tmp.rename(out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out
