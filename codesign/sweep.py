"""Trade studies: re-solve a task over a grid of changes, on dask.distributed.

``--vary PATH=START:STOP:N`` names a value of the task file by its dotted path
(``requirements.impedance.max``, ``design.valve_bandwidth``), two quantities
with units and a count; the ``N`` values are spaced geometrically, and several
``--vary`` make a full factorial.  Each point is one :func:`codesign.solve`,
submitted as a task to a ``dask.distributed`` Client: a ``LocalCluster`` of
worker processes by default, or an existing scheduler — the same code path.
With ``--workers 1`` (and no scheduler) the points are solved in this process
instead, no cluster started, each from its nearest solved neighbour's design on
the structure's one NLP (:mod:`codesign.optimize_warm`, guarded by a cold probe
and falling back to the cold solve): a point then costs a fraction of a solve.
Before any point is solved, the nearest infeasible point's closest design is
the start, under the same guard.  Where the guard refuses a start because it meets no design on
this point, the cold solve asks its feasibility phase first (``feasibility_first``: the same
verdict, without the first stage's failed multi-start).  An infeasible point's diagnosis (its
relaxations) is computed in a forked child while the next points are solved
(:mod:`codesign.sweep_local`): the same rows.

Each finished point is written at once to ``DIR/points/<key>.json`` (whole:
fsynced, then renamed), so an interrupted sweep resumes where it stopped.  The
key is the SHA-256 of the whole resolved task — the task file's mapping with the
point's values applied, as canonical JSON, the bytes of every file it refers to
(catalogs, cycles) and the codesign version — so an edited task, catalog or a
new release recomputes, and no stale point is ever reused.  A point whose solve
fails becomes a row with status ``failed`` and the reason (not kept, so a rerun
tries it again); the others finish.  Nothing here plots.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence


from .spec import DESIGN_KEYS, PLANT_KEYS, REQUIREMENTS, SpecError, parse_problem, read_yaml
from .units import DIMENSIONS, QuantityError, parse_quantity

__all__ = ["Axis", "parse_vary", "grid", "point_key", "resolved_task", "solve_point", "run_sweep", "read_points",
           "sweep_columns", "DaskMissing", "SchedulerError", "CONNECT_TIMEOUT", "MAX_POINTS", "SWEEP_FILES", "point_solution",
           "point_row", "failed_solve"]

#: The files a sweep writes beside ``points/``.
SWEEP_FILES = ("sweep.csv", "sweep.png", "sweep.md")

#: Seconds to wait for an external scheduler before giving up (exit 2).
CONNECT_TIMEOUT = 3.0

#: The most points a sweep takes (the product of its --vary counts): each is a solve of about a second
#: and its row, so a grid beyond this is a typing error sooner than a plan (a day on one machine).
MAX_POINTS = 10_000

_REQUIREMENT_LEAVES = {
    "power.force": "force", "power.speed": "speed", "impedance.max": "stiffness", "impedance.up_to": "frequency",
    "passive.up_to": "frequency", "duty_cycle.max_mean_power": "power", "duty_cycle.spring_travel": "length",
    "duty_cycle.flow_margin": "dimensionless", "duty_cycle.tracking_error": "dimensionless",
}


class DaskMissing(RuntimeError):
    """dask.distributed is not installed."""


class SchedulerError(SpecError):
    """``--scheduler`` names no scheduler that answers (bad input: exit 2)."""

    def __init__(self, message: str):
        super().__init__("codesign sweep", [("--scheduler", message)])


def _dimension(path: str) -> str | None:
    parts = path.split(".")
    if parts[0] == "requirements" and len(parts) >= 2:
        rest = ".".join(parts[1:])
        if rest in _REQUIREMENT_LEAVES:
            return _REQUIREMENT_LEAVES[rest]
        if len(parts) == 2 and parts[1] in REQUIREMENTS and parts[1] not in ("power", "impedance", "passive"):
            return REQUIREMENTS[parts[1]][2]
    if parts[0] == "design" and len(parts) in (2, 3):
        if len(parts) == 3 and parts[2] not in ("min", "max"):
            return None
        extra = {"valve_bandwidth": "frequency", "valve_rated_current": "current"}
        return DESIGN_KEYS.get(parts[1]) or PLANT_KEYS.get(parts[1]) or extra.get(parts[1])
    return None


@dataclass(frozen=True)
class Axis:
    """One varied value: its path, dimension and the values (SI) with the text written into the file."""

    path: str
    dimension: str
    values: tuple[float, ...]
    texts: tuple[str, ...]


def _text(value: float, dimension: str) -> str:
    # Always with units: the task file requires them on dimensional values (20 rad/s ≠ 20 Hz).
    if dimension == "frequency":
        return f"{value!r} rad/s"
    if dimension == "dimensionless":
        return repr(value)
    return f"{value!r} {DIMENSIONS[dimension].si}"


_BARE = re.compile(r"^\s*[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?\s*$")


def _bound(text: str, path: str, dim: str) -> float:
    text = text.strip()
    if dim != "dimensionless" and _BARE.match(text):
        unit = DIMENSIONS[dim].si
        raise ValueError(f"{path}: expected a {dim} with its unit (e.g. '{text} {unit}'), got '{text}'")
    try:
        return parse_quantity(text, dim)
    except QuantityError as exc:
        raise ValueError(f"{path}: {exc}") from None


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
        leaves = sorted(f"requirements.{k}" for k in _REQUIREMENT_LEAVES if path.startswith("requirements.")
                        and f"requirements.{k}".startswith(path + "."))
        if leaves:  # a section of the task file (power, impedance, passive, duty_cycle): its values
            raise ValueError(f"'{path}' is a section, not a value (expected one of {', '.join(leaves)})")
        raise ValueError(f"unknown path '{path}' (expected e.g. requirements.impedance.max, design.valve_bandwidth)")
    fields = rng.split(":")
    if len(fields) != 3:
        raise ValueError(f"{path}: expected START:STOP:N, got '{rng}'")
    start, stop = _bound(fields[0], path, dim), _bound(fields[1], path, dim)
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


def resolved_task(task: dict, point) -> dict:
    """The task mapping with the point's values applied (a new mapping; ``task`` is left alone)."""
    data = task
    for path, _, text in point:
        data = _assign(data, path, text)
    return data


_FILE_KEYS = ("file", "springs", "valves")


def _referenced_files(data, base: Path) -> dict[str, str]:
    """SHA-256 of every file the task refers to (catalogs, cycles, spring tables), by the path written."""
    found: dict[str, str] = {}

    def walk(node, key=None):
        if isinstance(node, dict):
            for k, v in node.items():
                walk(v, k)
        elif isinstance(node, list):
            for v in node:
                walk(v, key)
        elif isinstance(node, str) and key in _FILE_KEYS:
            f = base / node
            if f.is_file():
                found[node] = hashlib.sha256(f.read_bytes()).hexdigest()

    walk(data)
    return found


def point_key(resolved: dict, base: str | Path = ".") -> str:
    """The file name of a point: SHA-256 of the whole resolved task, the files it names and the version.

    Parameters
    ----------
    resolved : dict
        The task mapping with the point's values applied (:func:`resolved_task`).
    base : path
        The folder the task's file references are relative to.
    """
    from . import __version__

    canonical = json.dumps({"codesign": __version__, "task": resolved,
                            "files": _referenced_files(resolved, Path(base))},
                           sort_keys=True, separators=(",", ":"), ensure_ascii=False, default=str)
    return hashlib.sha256(canonical.encode("utf-8")).hexdigest()[:32]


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


def sweep_columns(paths: Sequence[str], problem) -> list[str]:
    """CSV columns: the varied paths (SI), status, every design key and metric key (``kappa`` and ``I``,
    both, once), leximin, diagnosis; the design keys and metrics of the completed plant and of a duty
    cycle go beside the first wave's where the task (``problem``, with the varied paths) has them
    (:func:`codesign.metrics.second_wave_columns`), whichever points solved: a single rod's
    ``max_force`` is the extending direction's, its ``max_force_retract`` the other's."""
    from .metrics import METRIC_KEYS, second_wave_columns

    named = lambda root: {p.split(".")[1] for p in paths if p.startswith(root + ".")}
    plant_keys, extra = second_wave_columns(problem, design_keys=named("design"), requirements=named("requirements"))
    keys = list(DESIGN_KEYS) + plant_keys + [k for k in METRIC_KEYS if k not in DESIGN_KEYS] + extra  # kappa, I once
    return list(paths) + ["status"] + keys + ["leximin", "diagnosis"]


def _failed_row(point, reason: str) -> dict:
    row: dict[str, Any] = {path: value for path, value, _ in point}
    row.update(status="failed", leximin=[], levels={}, diagnosis=" ".join(reason.split()))
    return row


def solve_point(task: dict, base_dir: str, source: str, point, *, start: dict | None = None,
                problem=None) -> dict:
    """Solve one point of a sweep and return its row (run on a worker, or in this process).

    A solve that raises becomes a row with status ``failed`` and the reason, so
    that one point cannot end the sweep.

    Parameters
    ----------
    task, base_dir, source, point
        The task mapping, the folder its file references are relative to, its name in
        messages, and the point (see :func:`grid`).
    start : dict, optional
        The design of a neighbouring solved point (or an infeasible one's closest design): the leximin starts from it
        (:func:`codesign.optimize_warm.solve_from`, guarded), and the cold
        :func:`codesign.solve` answers only when the guard rejects it.
    problem : Problem, optional
        The point's task already parsed (the in-process sweep checked every point so).
    """
    if problem is None:
        problem = parse_problem(resolved_task(task, point), source=source, base=Path(base_dir))
    try:
        sol = point_solution(problem, start)
    except Exception as exc:  # noqa: BLE001 - any failure of one point is that point's row
        return failed_solve(point, exc)
    return point_row(point, sol)


def point_solution(problem, start: dict | None = None, defer: bool = False):
    """The Solution of one point (:func:`solve_point`'s, which see), raising what the solve raises.

    ``defer``: an infeasible verdict of the cold solve comes back as a
    :class:`codesign.optimize.Deferred`, its diagnosis not yet computed (:mod:`codesign.sweep_local`).
    A ``start`` that meets no design here (:func:`codesign.optimize_warm.solve_near`) makes the cold
    solve ask its feasibility phase first.
    """
    from . import optimize

    if problem.tolerances:  # issue 14: a robust solve per point (its own cutting planes)
        from .robust import solve as solve_robust

        return solve_robust(problem)
    sol, no_design = None, False
    if start is not None:
        from .optimize_warm import solve_near

        try:
            sol, no_design = solve_near(problem, start)
        except Exception:  # noqa: BLE001 - the warm start is an accelerator: the cold solve answers
            sol, no_design = None, False
    if sol is None:
        # Where the neighbour's design met no design here, the verdict is likely infeasible: the
        # feasibility phase is asked before the first stage (the same verdict, without its runs).
        sol = optimize.solve(problem, defer=defer, feasibility_first=no_design)
    return sol


def failed_solve(point, exc: Exception) -> dict:
    """The row of a point whose solve raised ``exc``."""
    return _failed_row(point, f"the solver failed: {exc.__class__.__name__}: {exc}")


def point_row(point, sol) -> dict:
    """A point's row from its Solution: the varied values, status, design, metrics, levels, diagnosis."""
    row: dict[str, Any] = {path: value for path, value, _ in point}
    row["status"] = sol.status
    if sol.analysis is not None:
        row.update(sol.analysis.design.to_dict())
        row.update({k: (float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else v)
                    for k, v in sol.analysis.metrics.items()})
    row["leximin"] = list(sol.leximin)
    row["levels"] = dict(sol.levels)
    # design.json's sentences, the closest design's line on requirements short outside the conflict included
    row["diagnosis"] = " / ".join(sol.infeasibility.summary(sol.analysis)) if sol.infeasibility else ""
    return row


def _nearest(solved: dict[tuple[int, ...], int], at: tuple[int, ...]) -> int | None:
    """The solved point nearest to grid position ``at`` in grid steps (L1), the earliest in grid order
    on a tie; ``solved`` maps the grid position of each solved point to its number.  A grid walked in
    order nearly always has a solved neighbour one step away: those are looked at before all."""
    steps = [at[:i] + (at[i] + d,) + at[i + 1:] for i in range(len(at)) for d in (-1, 1)]
    near = [solved[q] for q in steps if q in solved]
    if near:
        return min(near)
    if not solved:
        return None
    return min(solved.items(), key=lambda item: (sum(abs(a - b) for a, b in zip(item[0], at)), item[1]))[1]


def _start_of(row: dict | None) -> dict | None:
    """A solved row's design, as a start for its neighbours (None for an infeasible or failed row)."""
    if not row or row.get("status") != "optimal":
        return None
    design = {k: row[k] for k in DESIGN_KEYS if isinstance(row.get(k), (int, float))}
    return design or None


def _closest_of(row: dict | None) -> dict | None:
    """An infeasible row's closest design (its feasibility phase's), as a start for a neighbour that
    has no solved one: the guard of :func:`codesign.optimize_warm.solve_from` judges it as any start
    (a level below zero sends the point to the cold solve), so it only saves a cold solve where it
    leads to a verified optimum (the completed plant's 5 kN/m row: feasible only at 150 Hz)."""
    if not row or row.get("status") != "infeasible":
        return None
    design = {k: row[k] for k in DESIGN_KEYS if isinstance(row.get(k), (int, float)) and math.isfinite(row[k])}
    return design or None


def _write_point(points_dir: Path, key: str, row: dict) -> None:
    from .report.files import write_file_atomically

    write_file_atomically(points_dir / f"{key}.json", json.dumps(row, allow_nan=True).encode("utf-8"))


def read_points(out_dir: Path, keys: Sequence[str], paths: Sequence[str] = ()) -> list[dict | None]:
    """The rows already computed, in grid order (None where missing, unreadable or not a whole row
    of ours: such a point is solved again).  ``paths``: the varied paths each row must hold."""
    rows = []
    for key in keys:
        f = Path(out_dir) / "points" / f"{key}.json"
        try:
            row = json.loads(f.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            row = None
        rows.append(row if _whole_row(row, paths) else None)
    return rows


def _whole_row(row, paths: Sequence[str]) -> bool:
    """Whether a point file holds a row as :func:`solve_point` writes it (an edited or truncated one
    would make the table, the figure or a neighbour's start fail)."""
    number = lambda v: isinstance(v, (int, float)) and not isinstance(v, bool)  # noqa: E731
    if not isinstance(row, dict) or row.get("status") not in ("optimal", "infeasible"):
        return False
    if not (isinstance(row.get("leximin"), list) and isinstance(row.get("levels"), dict)
            and isinstance(row.get("diagnosis"), str) and all(number(row.get(p)) for p in paths)):
        return False
    if row["status"] != "optimal":
        return True
    from .metrics import METRIC_KEYS

    return all(number(row.get(k)) for k in DESIGN_KEYS) and all(k in row for k in METRIC_KEYS)


def run_sweep(task_path: str | Path, axes: Sequence[Axis], out_dir: str | Path, workers: int | None = None,
              scheduler: str | None = None, progress: Callable[[int, int], None] | None = None) -> list[dict]:
    """Solve every point of the grid; returns the rows in grid order.

    With ``workers == 1`` and no ``scheduler`` the points are solved in this
    process, one after another, each started from its nearest solved neighbour
    (:func:`solve_point`'s ``start``; dask is not imported), or while none is solved,
    from the nearest infeasible point's closest design, an infeasible point's diagnosis
    beside the next points (:func:`codesign.sweep_local.run_local`); otherwise on
    dask.distributed, each point a cold solve.

    Parameters
    ----------
    task_path : path
        The task file (checked first: a bad file raises SpecError before anything runs).
    axes : sequence of Axis
    out_dir : path
        Receives ``points/`` (one file per finished point, kept for resuming).
    workers : int, optional
        Worker processes of the LocalCluster (default 2); 1 solves in this process.
    scheduler : str, optional
        Address of an existing scheduler (``tcp://host:port``); no cluster is started.
    progress : callable, optional

    Returns
    -------
    list of dict
        One row per point; ``status`` is ``optimal``, ``infeasible`` or ``failed`` (with the
        reason in ``diagnosis``).

    Raises
    ------
    DaskMissing
        dask.distributed is not installed (and the sweep needs it).
    SpecError
        The task file, or a point of the grid, is not a valid task; SchedulerError (a
        SpecError) when ``scheduler`` does not answer within :data:`CONNECT_TIMEOUT`.
    """
    local = workers == 1 and not scheduler
    if not local:
        from .sweep_dask import check_dask

        check_dask()
    task_path = Path(task_path)
    from .spec import load_problem

    load_problem(task_path)  # every error of the file itself, before any work
    task = read_yaml(task_path)  # the same reader, so the same mapping as the one just checked
    points = grid(axes)
    # each point must be a valid task too: check them all here, not on the workers
    resolved, problems = [], []
    for p in points:
        data = resolved_task(task, p)
        problems.append(parse_problem(data, source=f"{task_path} with {', '.join(f'{q}={t}' for q, _, t in p)}",
                                      base=task_path.parent))
        resolved.append(data)
    keys = [point_key(data, task_path.parent) for data in resolved]
    from .report.files import check_output_dir

    out = check_output_dir(out_dir, SWEEP_FILES + ("points/x",), keep=True)  # exit 2 before any work
    points_dir = out / "points"
    points_dir.mkdir(exist_ok=True)
    rows = read_points(out, keys, [a.path for a in axes])
    todo = [k for k, r in enumerate(rows) if r is None]
    total, finished = len(points), len(points) - len(todo)
    if progress:
        progress(finished, total)

    def record(k: int, row: dict) -> None:
        nonlocal finished
        if row["status"] != "failed":
            _write_point(points_dir, keys[k], row)  # failed points are tried again next time
        rows[k] = row
        finished += 1
        if progress:
            progress(finished, total)

    if todo and local:
        from .sweep_local import run_local

        run_local(axes, points, problems, rows, todo, record)
    elif todo:
        from .sweep_dask import run_on_dask

        run_on_dask(solve_point, [(k, (task, str(task_path.parent), str(task_path), points[k])) for k in todo],
                    record, lambda k, exc: _failed_row(points[k], f"the point could not be computed: "
                                                                  f"{exc.__class__.__name__}: {exc}"),
                    workers=workers, scheduler=scheduler)
    return rows
