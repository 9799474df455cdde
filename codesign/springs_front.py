"""Pareto fronts over a nonlinear spring's parameters (issue 16), by the ε-constraint on the
SLSQP path of :mod:`codesign.springs_solve`.

Two objectives, each a requirement of the task (its metric at its worst operating force: the
large-force bandwidth at its ``at_force``, the impedance over its ``force_range``).  The ends
maximise one objective's log-margin with every requirement met at every operating force; between
them the first objective is maximised with the second's log-margin held at ``ε``, each point
warm-started from the last.  Every point is kept only when the exact dense check meets every
requirement; the non-dominated ones form the front.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# codesign.pareto and codesign.springs_solve are imported where used: `sweep --vary` parses its paths here.

__all__ = ["ProfileFront", "cli_pareto", "objective_of", "pareto_profile"]


@dataclass(frozen=True)
class ProfileFront:
    """A front of nonlinear-spring designs.

    Attributes
    ----------
    problem : str
    objectives : tuple of str
    senses : tuple of str
    points : tuple of ProfileAnalysis
        Non-dominated, exact dense checks, ordered along the first objective.
    values : tuple of tuple of float
        Each point's objective values (SI, the requirement's achieved at its worst force).
    solves : int
        SLSQP runs used.
    """

    problem: str
    objectives: tuple
    senses: tuple
    points: tuple
    values: tuple
    solves: int


def objective_of(analysis, name: str) -> float:
    """An objective's value (SI): its requirement's achieved metric at the worst operating force."""
    return float(analysis.margins[name].achieved)


def pareto_profile(problem, objectives=None, points: int | None = None, starts: int = 3, seed: int = 2) -> ProfileFront:
    """The ε-constraint front of two objectives (module docstring).

    Raises
    ------
    ValueError
        Not two objectives, or an objective that is not a requirement of the task.
    """
    from .pareto import OBJECTIVES, nondominated
    from .springs_solve import _Search, analyze_profile

    objectives = tuple(objectives or problem.pareto_objectives)
    points = int(points or problem.pareto_points)
    names = [r.name for r in problem.requirements]
    if len(objectives) != 2 or any(o not in names or o not in OBJECTIVES for o in objectives):
        raise ValueError(f"objectives: over a nonlinear spring, two requirements of the task among "
                         f"{', '.join(o for o in OBJECTIVES if o in names)}, got {list(objectives)}")
    senses = tuple(OBJECTIVES[o][1] for o in objectives)
    o1, o2 = objectives
    search = _Search(problem, weights={o1: 1.0, o2: 1.0})
    rng = np.random.default_rng(seed)
    starts_u = [np.full(len(search.free), 0.5)] + [rng.random(len(search.free)) for _ in range(starts - 1)]

    def best_of(cands, held, active):
        found = []
        for u0 in cands:
            res = search.run(u0, held, active)
            a = analyze_profile(problem, search.values_of(res.x[:-1]))
            if a.feasible:
                found.append((a.log_margins()[active[0]], res, a))
        return max(found, key=lambda f: f[0]) if found else None

    def end(first, second):
        # Lexicographic: the best of one objective, then the best of the other holding it.
        top = best_of(starts_u, {}, (first,))
        if top is None:
            return None
        then = best_of([top[1].x[:-1]], {first: top[0]}, (second,))
        return then or top

    end1, end2 = end(o1, o2), end(o2, o1)
    if end1 is None or end2 is None:
        return ProfileFront(problem.name, objectives, senses, (), (), search.record["runs"])
    found = [end1[2], end2[2]]
    lo, hi = end1[2].log_margins()[o2], end2[2].log_margins()[o2]
    warm = end1[1].x[:-1]
    for eps in np.linspace(lo, hi, points)[1:-1]:
        got = best_of([warm], {o2: float(eps)}, (o1,))
        if got is None:  # from the other end once before giving the point up
            got = best_of([end2[1].x[:-1]], {o2: float(eps)}, (o1,))
        if got is not None:
            found.append(got[2])
            warm = got[1].x[:-1]
    vals = [(objective_of(a, o1), objective_of(a, o2)) for a in found]
    y = np.array([[math.log(v) if s == "max" else -math.log(v) for v, s in zip(p, senses)] for p in vals])
    keep = sorted(nondominated(y, tol=1e-7), key=lambda i: y[i][0])
    return ProfileFront(problem.name, objectives, senses, tuple(found[i] for i in keep),
                        tuple(vals[i] for i in keep), search.record["runs"])


def _front_figure(front):
    # The linear front's axes: its labels and display units (Hz, kN/m), ticks as plain numbers.
    from .report.figures import _AXES, _plain_ticks, plt

    (xl, xf, _), (yl, yf, _) = _AXES[front.objectives[0]], _AXES[front.objectives[1]]
    fig, ax = plt.subplots(figsize=(5.5, 4))
    v = np.array(front.values)
    ax.plot(v[:, 0] * xf, v[:, 1] * yf, "o-")
    ax.set(xscale="log", yscale="log", xlabel=xl, ylabel=yl,
           title="front over the spring profile (every requirement at every operating force)")
    _plain_ticks(ax)
    fig.tight_layout()
    return fig


def cli_pareto(args, problem, out) -> int:
    """``codesign pareto`` on a nonlinear-spring task: pareto.csv, pareto.json, pareto.png; exit 0, or 3
    when no profile meets every requirement."""
    import csv

    from .errors import SpecError
    from .pareto import OBJECTIVES
    from .report.figures import render
    from .report.files import write_atomically, write_json
    from .springs import SPRING_KEYS
    from .units import format_quantity

    try:
        front = pareto_profile(problem, objectives=args.objectives, points=args.points)
    except ValueError as exc:
        raise SpecError(problem.source, [("pareto.objectives", str(exc).split(": ", 1)[1])]) from None
    names = [r.name for r in problem.requirements]
    keys = [k for k in (front.points[0].values if front.points else {}) if k != "spring_rate"]
    keys = [k for k in keys if k not in SPRING_KEYS] + [k for k in SPRING_KEYS if k in keys]

    def fill(tmp):
        with open(tmp / "pareto.csv", "w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            w.writerow(keys + ["rate_at_zero", *front.objectives] + [f"margin_{n}" for n in names]
                       + [f"worst_force_{n}" for n in names])
            for a, v in zip(front.points, front.values):
                w.writerow([a.values[k] for k in keys] + [a.profile.rate_at_zero, *v]
                           + [a.margins[n].margin for n in names] + [a.worst_force[n] for n in names])
        write_json(tmp / "pareto.json", {"problem": front.problem, "objectives": list(front.objectives),
                                         "senses": list(front.senses), "points": len(front.points),
                                         "values": [list(v) for v in front.values], "solves": front.solves,
                                         "method": "epsilon-constraint, SLSQP on the operating-force rows"})
        if front.points:
            (tmp / "pareto.png").write_bytes(render(_front_figure(front), svg=False)[1])

    out = write_atomically(out, fill, merge=True)
    print(f"{problem.name}: {len(front.points)} front points of {' vs '.join(front.objectives)} over the "
          f"{problem.spring['type']} spring ({front.solves} SLSQP runs)")
    for v in front.values:
        print("  " + ", ".join(f"{o} {format_quantity(x, OBJECTIVES[o][2])}" for o, x in zip(front.objectives, v)))
    print(f"\nwritten: {out / 'pareto.csv'}, {out / 'pareto.json'}" + (f", {out / 'pareto.png'}" if front.points else ""))
    return 0 if front.points else 3


#: Paths of a profile's values a sweep may vary, and their dimension and SI unit.
SPRING_PATHS = {"soft_rate": ("stiffness", "N/m"), "stiff_rate": ("stiffness", "N/m"),
                "transition_force": ("force", "N")}


def parse_spring_vary(spec: str):
    """``design.spring.KEY[.min|.max]=START:STOP:N`` into a :class:`codesign.sweep.Axis` (ValueError naming
    what is wrong); other paths go to :func:`codesign.sweep.parse_vary`."""
    from .sweep import Axis, parse_vary
    from .units import parse_quantity

    path, _, rng = spec.partition("=")
    parts = path.strip().split(".")
    if parts[:2] != ["design", "spring"]:
        return parse_vary(spec)
    if len(parts) not in (3, 4) or parts[2] not in SPRING_PATHS or (len(parts) == 4 and parts[3] not in ("min", "max")):
        raise ValueError(f"unknown path '{path.strip()}' (expected design.spring.soft_rate, stiff_rate or "
                         "transition_force, optionally .min or .max)")
    dim, unit = SPRING_PATHS[parts[2]]
    fields = rng.split(":")
    if len(fields) != 3:
        raise ValueError(f"{path.strip()}: expected START:STOP:N, got '{rng}'")
    try:
        start, stop = (parse_quantity(f, dim) for f in fields[:2])
        n = int(fields[2])
    except Exception as exc:  # noqa: BLE001 - a quantity's own message, in one line
        raise ValueError(f"{path.strip()}: {exc}") from None
    if not 1 <= n <= 1000 or not (start > 0 and stop > 0):
        raise ValueError(f"{path.strip()}: expected positive START, STOP and 1 to 1000 values")
    values = tuple(start * (stop / start) ** (k / (n - 1)) for k in range(n)) if n > 1 else (start,)
    return Axis(path.strip(), dim, values, tuple(f"{v!r} {unit}" for v in values))


def sweep_profile(task_path, axes, starts: int = 3) -> list[dict]:
    """Solve every point of the grid (one process, in order): per point the varied values, the status,
    the design and profile (SI), each requirement's margin at its worst force, and the leximin."""
    from pathlib import Path

    from .spec import load_problem, parse_problem
    from .springs_solve import solve_profile
    from .sweep import grid, resolved_task
    from .yamlfile import read_yaml

    task_path = Path(task_path)
    load_problem(task_path)
    task = read_yaml(task_path)
    rows = []
    for point in grid(axes):
        problem = parse_problem(resolved_task(task, point), base=task_path.parent,
                                source=f"{task_path} with {', '.join(f'{q}={t}' for q, _, t in point)}")
        sol = solve_profile(problem, starts=starts, compare=False)
        a = sol.analysis
        row = {path: value for path, value, _ in point}
        row.update(status=sol.status, **{k: v for k, v in a.values.items()},
                   **{f"margin_{n}": m.margin for n, m in a.margins.items()},
                   **{f"worst_force_{n}": a.worst_force[n] for n in a.margins})
        row["leximin"] = list(sol.leximin)
        rows.append(row)
    return rows


def cli_sweep(args, problem, out) -> int:
    """``codesign sweep`` on a nonlinear-spring task: sweep.csv and sweep.md; exit 0, or 3 if no point
    is feasible."""
    import csv

    from .report.files import write_atomically

    rows = sweep_profile(args.problem, args.vary)
    columns = []
    for r in rows:
        columns += [k for k in r if k not in columns]

    def cell(v):
        return ";".join(f"{x!r}" for x in v) if isinstance(v, list) else ("" if v is None else v)

    def fill(tmp):
        with open(tmp / "sweep.csv", "w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            w.writerow(columns)
            w.writerows([[cell(r.get(k)) for k in columns] for r in rows])
        ok = sum(r["status"] == "optimal" for r in rows)
        lines = [f"# Sweep: {problem.name} ({problem.spring['type']} spring)", "",
                 f"{len(rows)} points, {ok} feasible. Varied: "
                 + ", ".join(f"`{a.path}` from {a.texts[0]} to {a.texts[-1]}" for a in args.vary) + ".", "",
                 "| " + " | ".join([a.path for a in args.vary] + ["status", "k(0) (N/m)", "leximin"]) + " |",
                 "|" + "---|" * (len(args.vary) + 3)]
        for r in rows:
            lines.append("| " + " | ".join([f"{r[a.path]:.4g}" for a in args.vary] + [
                r["status"], f"{r['spring_rate']:.4g}", ", ".join(f"{v:.4f}" for v in r["leximin"])]) + " |")
        (tmp / "sweep.md").write_text("\n".join(lines) + "\n", encoding="utf-8")

    out = write_atomically(out, fill, merge=True)
    ok = sum(r["status"] == "optimal" for r in rows)
    print(f"{problem.name} — sweep of {len(rows)} point{'s' * (len(rows) != 1)} over the {problem.spring['type']} "
          f"spring: {ok} feasible, {len(rows) - ok} infeasible")
    print(f"\nwritten: {out / 'sweep.csv'}, {out / 'sweep.md'}")
    return 0 if ok else 3
