"""Presentation of results: terminal tables, files, figures and the design-review report.

Reads results and computes nothing.  Everything one command writes goes into
its results folder whole or not at all (:func:`write_atomically`).
"""

from __future__ import annotations

import csv
from pathlib import Path

from ..metrics import METRIC_KEYS, second_wave_columns
from ..spec import DESIGN_KEYS
from .files import write_atomically, write_json
from .text import analysis_table, front_summary, solution_summary

__all__ = ["analysis_table", "solution_summary", "front_summary", "write_atomically", "write_json",
           "write_solution", "write_pareto", "write_report", "write_simulation", "write_sweep", "pareto_rows"]


def pareto_rows(front, problem=None) -> tuple[list[str], list[list]]:
    """Header and rows of ``pareto.csv``: a column per design key and per metric key (SI; ``kappa`` and
    ``I``, both, once), then ``margin_<requirement>`` per requirement of ``problem`` (achieved/required
    for a floor, required/achieved for a ceiling: ≥ 1 is met) and ``recommended`` (1 on the
    recommendation's row, else 0)."""
    keys = [k for k in DESIGN_KEYS if front.points and k in front.points[0].design]
    metrics = [k for k in METRIC_KEYS if k not in keys]  # kappa and I are both; one column each
    # The completed plant's terms and metrics, a duty cycle's metrics (issues 13 and 15).
    plant_keys, extra = second_wave_columns(problem) if problem is not None else ([], [])
    keys, metrics = keys + plant_keys, metrics + extra
    names = [r.name for r in problem.requirements] if problem is not None else []
    if front.points:
        # The front's own requirements: a catalog's chosen part adds a travel row the front never had.
        names = [n for n in names if n in front.points[0].analysis.requirements]
    header = keys + metrics + [f"margin_{n}" for n in names] + ["recommended"]
    rows = []
    for i, p in enumerate(front.points):
        d, m = p.design, p.analysis.metrics
        margins = [p.analysis.requirements[n].margin for n in names]
        rows.append([d[k] for k in keys] + [m[k] if m.get(k) is not None else "" for k in metrics]
                    + ["" if v is None else v for v in margins] + [int(i == front.recommended)])
    return header, rows


def _write_front(tmp: Path, front, problem, recommended=None, baseline=None, context=None, png=None) -> None:
    """``pareto.csv``, ``pareto.json`` and ``pareto.png`` (``png``: its bytes when already rendered)."""
    _write_tables(tmp, front, problem)
    if front.points:
        if png is None:
            from .figures import front_figure, render

            _, png = render(front_figure(front, problem, recommended, baseline, context), svg=False)
        (tmp / "pareto.png").write_bytes(png)


def _write_tables(tmp: Path, front, problem) -> None:
    """``pareto.csv`` and ``pareto.json``."""
    header, rows = pareto_rows(front, problem)
    with open(tmp / "pareto.csv", "w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(header)
        writer.writerows(rows)
    write_json(tmp / "pareto.json", {
        "problem": front.problem, "objectives": list(front.objectives), "senses": list(front.senses),
        "points": len(front.points), "hypervolume": front.hypervolume, "reference": list(front.reference),
        "space": "y = +ln(metric) for objectives maximised, -ln(metric) for objectives minimised, SI units",
        "slope": front.slope(), "solves": front.solves,
    })


def write_solution(solution, out_dir):
    """Write ``design.json`` of a solve into ``out_dir``, whole or not at all."""
    return write_atomically(out_dir, lambda tmp: write_json(tmp / "design.json", solution.to_json()))


def write_pareto(front, problem, out_dir, baseline=None, painter=None):
    """Write ``pareto.csv``, ``pareto.json`` and ``pareto.png`` into ``out_dir``, whole or not at all.

    Other files already in ``out_dir`` (a solve's report) are kept.  ``painter``: where the
    figure is drawn (:func:`codesign.report.painter.front_painter`, a child process started
    before the front was computed), closed here; its failure raises and nothing is written.
    """
    def fill(tmp: Path) -> None:
        if painter is None or not front.points:
            _write_front(tmp, front, problem, baseline=baseline)
            return
        from .painter import front_plot

        # The figure drawn (in the painter's child) while the tables are written here.
        painter.start(front_plot(front, problem, None, baseline, None))
        _write_tables(tmp, front, problem)
        (tmp / "pareto.png").write_bytes(painter.finish())

    try:
        return write_atomically(out_dir, fill, merge=True)
    finally:
        if painter is not None:
            painter.close()


def write_report(review, out_dir, painter=None):
    """Write a solve's results and its design-review report into ``out_dir``, whole or not at all.

    Files: ``design.json``; ``pareto.csv``, ``pareto.json``, ``pareto.png`` (when
    a front was computed); ``report.md`` with ``figures/*.svg``; ``report.html``,
    self-contained (figures inline as SVG).  ``painter``: where the figures are drawn
    (:func:`codesign.report.report_painter.report_painter`, a child process started before the
    solve; by default this process), closed here; its failure raises and nothing is written.
    """
    from .captions import report_figures
    from .document import build, to_html, to_markdown

    if painter is None:
        from .report_painter import InProcessReportPainter

        painter = InProcessReportPainter()
    names = report_figures(review)
    paths = {name: f"figures/{name}.svg" for name in names}

    def fill(tmp: Path) -> None:
        s = review.solution
        painter.start(review, names)  # drawn there while the files that need no figure are written here
        write_json(tmp / "design.json", s.to_json())
        if s.status == "optimal" and review.simulation is not None:
            write_json(tmp / "simulation.json", review.simulation.to_json())
        doc = build(review, set(names))
        (tmp / "report.md").write_text(to_markdown(doc, paths) + "\n", encoding="utf-8")
        # Each figure drawn once: one SVG serves both documents (inline in the HTML, a file for the
        # Markdown); the front's PNG comes from the same drawing.
        drawn = painter.figures()
        if names:
            (tmp / "figures").mkdir()
        for name in names:
            (tmp / "figures" / f"{name}.svg").write_text(drawn[name][0], encoding="utf-8")
        if review.front is not None:
            front_png = drawn["pareto"][1] if "pareto" in drawn else None
            _write_front(tmp, review.front, s.problem, s.analysis, review.baseline, review.context_front, front_png)
        pv = review.provenance
        footer = f"codesign {pv.get('codesign', '')} · {s.problem.name}" if pv else s.problem.name
        svgs = {name: drawn[name][0] for name in names}
        (tmp / "report.html").write_text(to_html(doc, svgs, footer) + "\n", encoding="utf-8")

    try:
        return write_atomically(out_dir, fill)
    finally:
        painter.close()


def write_simulation(simulation, out_dir):
    """Write ``simulation.json`` and ``simulation.png`` into ``out_dir`` (kept beside other results)."""
    from .figures import render, simulation_figure

    def fill(tmp: Path) -> None:
        write_json(tmp / "simulation.json", simulation.to_json())
        (tmp / "simulation.png").write_bytes(render(simulation_figure(simulation), svg=False)[1])

    return write_atomically(out_dir, fill, merge=True)


def write_sweep(rows, axes, problem, out_dir):
    """Write ``sweep.csv``, ``sweep.png`` and ``sweep.md`` beside the sweep's ``points/`` (``problem``: the
    task swept, for its name and its columns)."""
    from ..sweep import sweep_columns
    from .figures import render, sweep_figure

    columns = sweep_columns([a.path for a in axes], problem)
    problem_name = problem.name

    def cell(row, key):
        value = row.get(key, "")
        if key == "leximin":
            return ";".join(f"{v!r}" for v in value)
        return "" if value is None else value

    def fill(tmp: Path) -> None:
        with open(tmp / "sweep.csv", "w", newline="", encoding="utf-8") as fh:
            writer = csv.writer(fh)
            writer.writerow(columns)
            for row in rows:
                writer.writerow([cell(row, k) for k in columns])
        (tmp / "sweep.png").write_bytes(render(sweep_figure(rows, axes), svg=False)[1])
        ok = sum(r["status"] == "optimal" for r in rows)
        failed = sum(r["status"] == "failed" for r in rows)  # the solve raised: the reason is the row's diagnosis
        lines = [f"# Sweep: {problem_name}", "",
                 f"{len(rows)} points ({' × '.join(str(len(a.values)) for a in axes)}), {ok} feasible, "
                 f"{len(rows) - ok - failed} infeasible" + (f", {failed} failed" if failed else "") + ". Varied: " + ", ".join(
                     f"`{a.path}` from {a.texts[0]} to {a.texts[-1]}" for a in axes) + ".", "",
                 "| " + " | ".join([a.path for a in axes] + ["status", "spring_rate (N/m)", "leximin"]) + " |",
                 "|" + "---|" * (len(axes) + 3)]
        for r in rows:
            lex = ", ".join(f"{v:.4f}" for v in r["leximin"])
            k_s = f"{r['spring_rate']:.4g}" if r.get("spring_rate") else "—"
            lines.append("| " + " | ".join([f"{r[a.path]:.4g}" for a in axes] + [r["status"], k_s, lex]) + " |")
        lines += ["", "![sweep](sweep.png)", ""]
        (tmp / "sweep.md").write_text("\n".join(lines), encoding="utf-8")

    return write_atomically(out_dir, fill, merge=True)
