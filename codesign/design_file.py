"""A solve's ``design.json`` read back, for ``simulate --design``: checked, and refused when it
belongs to another task (another name, another task file's SHA-256, or other fixed values)."""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

from .metrics import Design
from .spec import DESIGN_KEYS, SpecError

__all__ = ["read_design"]


def _task_sha256(path: str) -> str | None:
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError:
        return None


def read_design(path: str, problem=None, task_path: str | None = None):
    """The design of a solve's design.json; SpecError naming the field when it is not one, or when it
    was solved for another task than ``problem`` (another name, another task file's SHA-256, or a
    fixed parameter of the task it does not have)."""
    path_obj = Path(path)
    if path_obj.exists() and not path_obj.is_file():
        raise SpecError(path, [("", "not a regular file (expected a solve's design.json)")])
    try:
        data = json.loads(path_obj.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise SpecError(path, [("", "no such file")]) from None
    except json.JSONDecodeError as exc:
        raise SpecError(path, [("", f"not a JSON file: {exc.msg} at line {exc.lineno}, column {exc.colno} "
                                    "(expected a solve's design.json)")]) from None
    except UnicodeDecodeError:
        raise SpecError(path, [("", "not a JSON file: not UTF-8 text (expected a solve's design.json)")]) from None
    except OSError as exc:
        raise SpecError(path, [("", f"cannot be read: {exc.strerror or exc}")]) from None
    design = data.get("design") if isinstance(data, dict) else None
    if not isinstance(design, dict):
        raise SpecError(path, [("design", "missing (expected the design object of a solve's design.json)")])
    errors = []
    for key in DESIGN_KEYS:
        value = design.get(key)
        if key == "sensor_resolution" and value is None:
            continue
        if value is None:
            errors.append((f"design.{key}", "missing (expected a positive number in SI units)"))
        elif not isinstance(value, (int, float)) or isinstance(value, bool) or not value > 0:
            errors.append((f"design.{key}", f"expected a positive number in SI units, got '{value}'"))
    if errors:
        raise SpecError(path, errors)
    if problem is not None:
        _same_task(path, data, design, problem, task_path)
    return Design.from_mapping(design)


def _same_task(path: str, data: dict, design: dict, problem, task_path: str | None) -> None:
    name = data.get("problem")
    if not isinstance(name, str):
        raise SpecError(path, [("problem", "missing (expected the name of the task the design was solved for)")])
    if name != problem.name:
        raise SpecError(path, [("problem", f"the design was solved for another task ('{name}'), not for "
                                           f"'{problem.name}' of {task_path} (simulate it with its own task file)")])
    recorded = data.get("task_sha256") or (data.get("provenance") or {}).get("task_sha256") \
        if isinstance(data.get("provenance", {}), dict) else data.get("task_sha256")
    if isinstance(recorded, str) and task_path is not None:
        actual = _task_sha256(task_path)
        if actual is not None and recorded.lower() != actual:
            raise SpecError(path, [("task_sha256", f"the design was solved for another version of the task file "
                                                   f"(sha256 {recorded[:12]}…, {task_path} is {actual[:12]}…); "
                                                   "solve it again")])
    for p in problem.parameters:  # the task's fixed values must be the design's
        value = design.get(p.name)
        if p.fixed and isinstance(value, (int, float)) and not math.isclose(value, p.value, rel_tol=1e-9):
            raise SpecError(path, [(f"design.{p.name}", f"{value!r} differs from the task's fixed value "
                                                         f"{p.value!r} (SI): the design is of another task")])
