"""Trade studies: re-solve a task over a grid of changes, on dask.distributed.

``--vary PATH=START:STOP:N`` names a value of the task file by its dotted path
(``requirements.impedance.max``, ``design.valve_bandwidth``), two quantities
with units and a count; the ``N`` values are spaced geometrically, and several
``--vary`` make a full factorial.  Each point is one :func:`codesign.solve`,
submitted as a task to a ``dask.distributed`` Client: a ``LocalCluster`` of
worker processes by default, or an existing scheduler — the same code path.

Each finished point is written at once to ``DIR/points/<key>.json`` (whole, by
rename), so an interrupted sweep resumes where it stopped: points already there
are not recomputed.  Nothing here plots.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

from .spec import DESIGN_KEYS, REQUIREMENTS, parse_problem, read_yaml
from .units import DIMENSIONS, QuantityError, parse_quantity

__all__ = ["Axis", "parse_vary", "grid", "point_key", "solve_point", "run_sweep", "read_points", "sweep_columns",
           "DaskMissing"]

_REQUIREMENT_LEAVES = {
    "power.force": "force", "power.speed": "speed", "impedance.max": "stiffness", "impedance.up_to": "frequency",
}


class DaskMissing(RuntimeError):
    """dask.distributed is not installed."""


def _dimension(path: str) -> str | None:
    parts = path.split(".")
    if parts[0] == "requirements" and len(parts) >= 2:
        rest = ".".join(parts[1:])
        if rest in _REQUIREMENT_LEAVES:
            return _REQUIREMENT_LEAVES[rest]
        if len(parts) == 2 and parts[1] in REQUIREMENTS and parts[1] not in ("power", "impedance"):
            return REQUIREMENTS[parts[1]][2]
    if parts[0] == "design" and len(parts) in (2, 3):
        if len(parts) == 3 and parts[2] not in ("min", "max"):
            return None
        extra = {"valve_bandwidth": "frequency", "valve_rated_current": "current"}
        return DESIGN_KEYS.get(parts[1]) or extra.get(parts[1])
    return None


@dataclass(frozen=True)
class Axis:
    """One varied value: its path, dimension and the values (SI) with the text written into the file."""

    path: str
    dimension: str
    values: tuple[float, ...]
    texts: tuple[str, ...]


def _text(value: float, dimension: str) -> str:
    # Written with SI units: a task file refuses a bare number for a dimensional value.
    if dimension == "frequency":
        return f"{value!r} rad/s"
    if dimension == "dimensionless":
        return repr(value)
    return f"{value!r} {DIMENSIONS[dimension].si}"


def parse_vary(spec: str) -> Axis:
    """``PATH=START:STOP:N`` into an :class:`Axis`.

    Raises
    ------
    ValueError
        With a message naming what is wrong.
    """
    if "=" not in spec:
        raise ValueError(f"expected PATH=START:STOP:N, got '{spec}'")
    path, _, rng = spec.partition("=")
    path = path.strip()
    dim = _dimension(path)
    if dim is None:
        raise ValueError(f"unknown path '{path}' (expected e.g. requirements.impedance.max, design.valve_bandwidth)")
    fields = rng.split(":")
    if len(fields) != 3:
        raise ValueError(f"{path}: expected START:STOP:N, got '{rng}'")
    try:
        start, stop = parse_quantity(fields[0].strip(), dim), parse_quantity(fields[1].strip(), dim)
    except QuantityError as exc:
        raise ValueError(f"{path}: {exc}") from None
    try:
        n = int(fields[2])
    except ValueError:
        raise ValueError(f"{path}: expected a whole number of values, got '{fields[2]}'") from None
    if n < 1 or n > 1000:
        raise ValueError(f"{path}: expected 1 to 1000 values, got {n}")
    if not (start > 0 and stop > 0 and math.isfinite(start) and math.isfinite(stop)):
        raise ValueError(f"{path}: geometric spacing needs positive, finite START and STOP")
    values = tuple(start * (stop / start) ** (k / (n - 1)) for k in range(n)) if n > 1 else (start,)
    return Axis(path, dim, values, tuple(_text(v, dim) for v in values))


def grid(axes: Sequence[Axis]) -> list[tuple[tuple[str, float, str], ...]]:
    """The full factorial: each point a tuple of (path, SI value, text)."""
    return [tuple((a.path, a.values[i], a.texts[i]) for a, i in zip(axes, idx))
            for idx in itertools.product(*(range(len(a.values)) for a in axes))]


def point_key(point) -> str:
    """A stable file name for a point."""
    text = ";".join(f"{p}={t}" for p, _, t in point)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _assign(task: dict, path: str, text: str) -> dict:
    data = json.loads(json.dumps(task))  # a deep copy of plain YAML data
    node = data
    keys = path.split(".")
    for key in keys[:-1]:
        if not isinstance(node.get(key), dict):
            node[key] = {}
        node = node[key]
    node[keys[-1]] = text
    return data


def sweep_columns(paths: Sequence[str]) -> list[str]:
    """CSV columns: the varied paths (SI), status, every design key and metric key (``kappa`` and ``I``,
    both, once), leximin, diagnosis."""
    from .metrics import METRIC_KEYS

    keys = list(DESIGN_KEYS) + [k for k in METRIC_KEYS if k not in DESIGN_KEYS]  # kappa, I once
    return list(paths) + ["status"] + keys + ["leximin", "diagnosis"]


def solve_point(task: dict, base_dir: str, source: str, point) -> dict:
    """Solve one point of a sweep and return its row (run on a worker)."""
    from .optimize import solve

    data = task
    for path, _, text in point:
        data = _assign(data, path, text)
    problem = parse_problem(data, source=source, base=Path(base_dir))
    sol = solve(problem)
    row: dict[str, Any] = {path: value for path, value, _ in point}
    row["status"] = sol.status
    if sol.analysis is not None:
        row.update(sol.analysis.design.to_dict())
        row.update({k: (float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else v)
                    for k, v in sol.analysis.metrics.items()})
    row["leximin"] = list(sol.leximin)
    row["levels"] = dict(sol.levels)
    row["diagnosis"] = " / ".join(sol.infeasibility.sentences()) if sol.infeasibility else ""
    return row


def _write_point(points_dir: Path, key: str, row: dict) -> None:
    fd, tmp = tempfile.mkstemp(dir=points_dir, prefix=f".{key}.", suffix=".tmp")
    with os.fdopen(fd, "w", encoding="utf-8") as fh:
        json.dump(row, fh, allow_nan=True)
    os.replace(tmp, points_dir / f"{key}.json")


def read_points(out_dir: Path, points) -> list[dict | None]:
    """The rows already computed, in grid order (None where missing)."""
    rows = []
    for p in points:
        f = Path(out_dir) / "points" / f"{point_key(p)}.json"
        rows.append(json.loads(f.read_text(encoding="utf-8")) if f.exists() else None)
    return rows


def run_sweep(task_path: str | Path, axes: Sequence[Axis], out_dir: str | Path, workers: int | None = None,
              scheduler: str | None = None, progress: Callable[[int, int], None] | None = None) -> list[dict]:
    """Solve every point of the grid on dask.distributed; returns the rows in grid order.

    Parameters
    ----------
    task_path : path
        The task file (checked first: a bad file raises SpecError before anything runs).
    axes : sequence of Axis
    out_dir : path
        Receives ``points/`` (one file per finished point, kept for resuming).
    workers : int, optional
        Worker processes of the LocalCluster (default 2).
    scheduler : str, optional
        Address of an existing scheduler (``tcp://host:port``); no cluster is started.
    progress : callable, optional

    Raises
    ------
    DaskMissing
        dask.distributed is not installed.
    SpecError
        The task file, or a point of the grid, is not a valid task.
    """
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise DaskMissing("codesign sweep runs on dask.distributed: pip install 'codesign[distributed]'") from None
    task_path = Path(task_path)
    from .spec import load_problem

    load_problem(task_path)  # every error of the file itself, before any work
    task = read_yaml(task_path)  # the same reader as load_problem's: YAML 1.2 numbers, limits
    points = grid(axes)
    # each point must be a valid task too: check them all here, not on the workers
    for p in points:
        data = task
        for path, _, t in p:
            data = _assign(data, path, t)
        parse_problem(data, source=f"{task_path} with {', '.join(f'{q}={t}' for q, _, t in p)}",
                      base=task_path.parent)
    out = Path(out_dir)
    points_dir = out / "points"
    points_dir.mkdir(parents=True, exist_ok=True)
    done = read_points(out, points)
    todo = [p for p, r in zip(points, done) if r is None]
    total, finished = len(points), len(points) - len(todo)
    if progress:
        progress(finished, total)
    if todo:
        cluster = None
        if scheduler:
            client = Client(scheduler)
        else:
            cluster = LocalCluster(n_workers=workers or 2, threads_per_worker=1, processes=True,
                                   dashboard_address=None)
            client = Client(cluster)
        try:
            futures = {client.submit(solve_point, task, str(task_path.parent), str(task_path), p, pure=False): p
                       for p in todo}
            for future in as_completed(futures):
                p = futures[future]
                _write_point(points_dir, point_key(p), future.result())
                finished += 1
                if progress:
                    progress(finished, total)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    return [r for r in read_points(out, points)]


