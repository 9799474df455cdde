"""pint's answers for the units tasks use, kept between runs so that a command need not import pint.

Importing pint and loading its registry (from pint's own cache) costs 0.15–0.25 s of CPU, on every
command, to read a dozen unit names (``MPa``, ``L/min``, ``kN/m``) that are the same from one run to
the next.  :mod:`codesign.units` asks pint once per unit text and dimension and keeps the answer here:
the factor ``f`` with ``pint's value = number * f`` (for a frequency, also whether the unit is
angular).  A later run that meets only known units never imports pint; any other unit is asked of pint
as before, so every unit pint knows is still accepted, and an error is always pint's (errors are not
kept).

Only what pint computes as one multiplication is kept: :mod:`codesign.units` checks, when it asks
pint, that the number it converted gives ``number * f`` bit for bit and that zero stays zero (an
offset or logarithmic unit does not), and keeps nothing otherwise.

The memo is one JSON file in the user's cache folder (platformdirs' ``user_cache_path("codesign")``,
e.g. ``~/.cache/codesign/units.json``), stamped with pint's installation (the size and time of its
``__init__.py`` and definition files): another pint, or a file that cannot be read back (missing,
garbage, foreign, another format), is ignored and written anew.  Each entry carries a digest of its
key, its value and the stamp: an entry edited by hand, or damaged into another well-formed value, no
longer matches its digest and is asked of pint again, so the file can make a run slower, never wrong.  A folder that cannot be written
leaves the memo in memory only.  It is written once, at exit, merged with what other processes wrote
meanwhile, replaced atomically.
"""

from __future__ import annotations

import atexit
import contextlib
import hashlib
import json
import math
import os
import tempfile
from pathlib import Path

__all__ = ["FORMAT", "MAX_ENTRIES", "get", "memo_path", "put", "save"]

#: Version of the file's layout (and of what an entry means); another one is ignored.
FORMAT = 2

#: Entries kept at most (a task names a few dozen units); beyond, the memo starts afresh.
MAX_ENTRIES = 2000

_FILE = "units.json"
_entries: dict[str, list] | None = None  # None: not read yet
_new: dict[str, list] = {}  # entries this process added, written at exit
_registered = False


def _stamp() -> list | None:
    """pint's installation: its folder and each definition file's size and time; None without pint."""
    from importlib.util import find_spec

    try:
        spec = find_spec("pint")
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.origin:
        return None
    root = Path(spec.origin).parent
    out: list = [FORMAT, str(root)]
    for name in ("__init__.py", "default_en.txt", "constants_en.txt"):
        try:
            st = (root / name).stat()
        except OSError:
            return None
        out += [name, st.st_size, st.st_mtime_ns]
    return out


def memo_path() -> Path | None:
    """The memo's file in the user's cache folder (None where there is none)."""
    try:
        import platformdirs

        return Path(platformdirs.user_cache_path(appname="codesign", appauthor=False)) / _FILE
    except Exception:  # noqa: BLE001 - no cache folder: the memo lives in memory only
        return None


def _valid(value) -> bool:
    return (isinstance(value, list) and len(value) == 2 and type(value[0]) is float and math.isfinite(value[0])
            and value[0] != 0.0 and type(value[1]) is bool)


def _digest(key: str, value: list, stamp) -> str:
    """What an entry's value must hash to with its key and the stamp (the factor's exact repr)."""
    text = json.dumps([key, repr(value[0]), value[1], stamp], ensure_ascii=True)
    return hashlib.sha256(text.encode("ascii")).hexdigest()[:20]


def _kept(key, stored, stamp) -> list | None:
    """The ``[factor, angular]`` of a stored ``[factor, angular, digest]`` whose digest matches; else None."""
    if not (isinstance(key, str) and isinstance(stored, list) and len(stored) == 3):
        return None
    value = stored[:2]
    if not _valid(value) or stored[2] != _digest(key, value, stamp):
        return None
    return value


def _read(path: Path | None, stamp) -> dict[str, list]:
    """The entries of the file at ``path`` if it is ours, of this pint; else none."""
    if path is None or stamp is None:
        return {}
    try:
        with open(path, encoding="utf-8") as fh:
            data = json.load(fh)
    except (OSError, ValueError, UnicodeError):
        return {}
    if not isinstance(data, dict) or data.get("stamp") != stamp or not isinstance(data.get("entries"), dict):
        return {}
    entries = data["entries"]
    if len(entries) > MAX_ENTRIES:
        return {}
    out = {}
    for k, stored in entries.items():
        value = _kept(k, stored, stamp)
        if value is not None:
            out[k] = value
    return out


def _load() -> dict[str, list]:
    global _entries
    if _entries is None:
        _entries = _read(memo_path(), _stamp())
    return _entries


def get(key: str) -> tuple[float, bool] | None:
    """``(factor, angular)`` kept for ``key`` (``"dimension|unit"`` or ``"show|dimension|unit"``), or None."""
    value = _load().get(key)
    return (value[0], value[1]) if value is not None else None


def put(key: str, factor: float, angular: bool) -> None:
    """Keep pint's answer for ``key``; the file is written at exit."""
    global _registered
    factor = float(factor)
    if not (math.isfinite(factor) and factor != 0.0):
        return
    value = [factor, bool(angular)]
    _load()[key] = value
    _new[key] = value
    if not _registered:
        atexit.register(save)
        _registered = True


def save() -> None:
    """Write this process's new entries into the file, merged with the file's own (never raises)."""
    if not _new:
        return
    try:
        path, stamp = memo_path(), _stamp()
        if path is None or stamp is None:
            return
        entries = _read(path, stamp)
        entries.update(_new)
        if len(entries) > MAX_ENTRIES:
            entries = dict(_new)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".units-", suffix=".tmp", dir=path.parent)
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as fh:
                json.dump({"stamp": stamp, "entries": {k: [*v, _digest(k, v, stamp)] for k, v in entries.items()}}, fh)
            os.replace(tmp, path)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise
        _new.clear()
    except Exception:  # noqa: BLE001, S110 - the memo is an optimisation only: an unwritable cache changes nothing
        pass
