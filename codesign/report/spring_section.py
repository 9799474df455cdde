"""The report of a nonlinear-spring solve (issue 16): the profile, the margins against
operating force, and the best linear spring's leximin beside the profile's.

The same report as a linear solve's — one list of sections rendered by
:func:`codesign.report.document.to_markdown` and :func:`~codesign.report.document.to_html`,
figures drawn once by :func:`codesign.report.figures.render` (an SVG file for the Markdown,
inline in the HTML), everything written by :func:`codesign.report.files.write_atomically`
under its manifest.  Drawing only; the numbers come from
:class:`codesign.springs_solve.ProfileSolution`.
"""

from __future__ import annotations

import math

import numpy as np

from ..units import format_quantity
from .text import stack_text

__all__ = [
    "FIGURES",
    "eased_by",
    "linear_leximin_text",
    "margins_figure",
    "profile_figure",
    "report_files",
    "spring_document",
    "stages_text",
    "write_spring_report",
]

#: Each figure's subplot margins, as ``tight_layout`` finds them for problems/springs/dual_rate_spring.yaml's
#: design: fixed, because that layout pass (a draw of every tick label) cost as much as drawing the figure
#: (about 0.25 s of a report's 0.55 s of drawing, issue 17), as for the other report figures.  A wider label
#: goes past the canvas edge and is kept: the saved figure is cropped to what is drawn (codesign.report.canvas).
_MARGINS = {"spring_profile": {"left": 0.08278664465838946, "right": 0.985, "bottom": 0.15077974295910493,
                               "top": 0.906523569023569, "wspace": 0.17897570395857518},
            "spring_margins": {"left": 0.1214471867108586, "right": 0.9807142857142858,
                               "bottom": 0.14284396701388888, "top": 0.9114433811802234}}

#: Figure name → caption.
FIGURES = {
    "spring_profile": "The spring: force against deflection, and the local stiffness k(F) = dF/dδ the force "
                      "loop sees at each operating force (the exact piecewise profile).",
    "spring_margins": "Each requirement's margin against operating force on the exact profile (≥ 1: met; the "
                      "dotted line is the transition force).",
}


def report_files(simulation: bool = True) -> list[str]:
    """Every file a profile solve may write, for the output check before any work."""
    out = ["design.json", "report.md", "report.html"] + [f"figures/{n}.svg" for n in FIGURES]
    return out + (["simulation.json", "figures/simulation.svg"] if simulation else [])


def _closest_miss(lin) -> float | None:
    closest = lin.get("closest_smallest_log_margin")
    return None if closest is None else 100.0 * (1.0 - math.exp(closest))


def linear_leximin_text(lin) -> str:
    """The best linear spring's leximin, or ``infeasible, closest misses by N %``."""
    if lin["status"] == "optimal":
        return ", ".join(f"{x:.4g}" for x in lin["leximin"])
    miss = _closest_miss(lin)
    return "infeasible" + (f", closest misses by {miss:.3g} %" if miss is not None else "")


def eased_by(sol) -> str:
    """One sentence: how much the profile eased the trade against the best linear spring."""
    lin = sol.linear
    if sol.parts is not None and not sol.parts.get("chosen", True):  # a catalog without a stack that serves
        mine = min(sol.levels.values()) if sol.levels else None
        cont = (f"the continuous profile (any rates in the task's ranges) meets every requirement, smallest margin "
                f"×{math.exp(mine):.4g}, and is shown as the closest design" if sol.parts.get("continuous_status")
                == "optimal" and mine is not None else "nor does the continuous profile")
        return f"No stack of the catalog's parts meets every requirement; {cont}."
    if lin is None:
        return "The best linear spring was not solved for comparison."
    kind = sol.analysis.profile.type.replace("_", "-")
    mine = min(sol.levels.values()) if sol.levels else None
    if lin["status"] != "optimal":
        miss = _closest_miss(lin)
        worst = (f" (the closest linear design misses its worst requirement by {miss:.3g} %)"
                 if miss is not None else "")
        if sol.status == "optimal":
            text = (f"No linear spring meets every requirement{worst}; this {kind} profile meets them all, its "
                    f"smallest margin ×{math.exp(mine):.4g}")
            if miss is not None:
                factor = math.exp(mine - lin["closest_smallest_log_margin"])
                text += (f": the {kind} profile eased the trade by a factor {factor:.4g} on the smallest margin "
                         f"(from ×{math.exp(lin['closest_smallest_log_margin']):.4g} to ×{math.exp(mine):.4g})")
            return text + "."
        return f"Neither a linear spring nor this profile meets every requirement{worst}."
    theirs = lin["leximin"][0]
    if sol.status != "optimal":
        return (f"The best linear spring meets every requirement (smallest margin ×{math.exp(theirs):.4g}); "
                "this profile does not.")
    verdict = (f"the {kind} profile eased the trade by a factor {math.exp(mine - theirs):.4g}" if mine > theirs
               else f"the {kind} profile does not ease the trade (a factor {math.exp(mine - theirs):.4g})")
    return (f"Smallest weighted margin: ×{math.exp(mine):.4g} with this profile, ×{math.exp(theirs):.4g} with the "
            f"best linear spring ({lin.get('spring_rate', float('nan')) / 1e3:.4g} kN/m): {verdict}.")


def _k(v):
    return format_quantity(v, "stiffness")


def _task(doc, sol, provenance):
    problem = sol.problem
    blocks = doc.section("1. The task")
    if provenance:
        date = f", {provenance['date']}" if provenance.get("date") else ""
        blocks.append(("p", f"codesign {provenance.get('codesign')}{date}; task file SHA-256 "
                            f"`{provenance.get('task_sha256') or 'not a file'}`."))
    blocks.append(("p", f"Task file `{problem.source}`. Each requirement holds at every operating force of its "
                        "range (`force_range`), at its force (`at_force`), or, for the loop shape and the force "
                        "resolution, over |F| ≤ the stall force; the weighted ones "
                        f"({', '.join(f'{n} ×{w:g}' for n, w in problem.weights)}) are balanced by the "
                        "lexicographic max–min of ln(margin)/weight, each margin the worst over its forces."))
    from .text import required_text

    rows = []
    for r in problem.requirements:
        forces = getattr(r, "forces", None)
        where = ("every force" if forces is None and r.metric in ("phase_margin_deg", "resonance_peak_db")
                 else "—" if forces is None else
                 f"{forces[0]:.4g} N" if len(forces) == 1 else f"{forces[0]:.4g} … {forces[1]:.4g} N")
        rows.append([r.name, required_text(r), where])
    blocks.append(("table", ["requirement", "bound", "operating forces"], rows))
    spring = problem.spring
    rows = [[p.name, "fixed" if p.fixed else "chosen", p.text] for p in problem.parameters if p.name != "spring_rate"]
    if spring["type"] == "dual_rate":
        rows += [[f"spring.{key}", "fixed" if spring[key][0] == spring[key][1] else "chosen", spring[key][2]]
                 for key in ("soft_rate", "stiff_rate", "transition_force")]
    else:
        rows.append(["spring", "fixed", f"table of {len(spring['forces'])} force–deflection points"])
    blocks.append(("table", ["design parameter", "", "as written"], rows))


def _recommendation(doc, sol):
    from ..springs_solve import worst_force_text

    a, prof = sol.analysis, sol.analysis.profile
    F_max = a.values["supply_pressure"] * a.values["piston_area"]
    blocks = doc.section("2. The recommendation" if sol.status == "optimal" else "2. The closest design")
    if sol.parts is not None and not sol.parts.get("chosen", True):
        blocks.append(("p", "**No stack of the catalog's parts meets every requirement.** The continuous profile "
                            "(any rates in the task's ranges) for reference:"))
    elif sol.status != "optimal":
        blocks.append(("p", "**No profile meets every requirement.** The closest design found (the largest "
                            "smallest margin on the exact check) for reference:"))
    rows = []
    if prof.type == "dual_rate":
        rows += [["soft stage rate", _k(prof.soft_rate)], ["stiff stage rate", _k(prof.stiff_rate)],
                 ["transition force (soft stage solid)", format_quantity(prof.transition_force, "force")]]
    for name, st in (("soft stage", (sol.parts or {}).get("soft_stage")), ("stiff stage", (sol.parts or {}).get(
            "stiff_stage"))):
        if st is not None:  # a stack of catalog parts
            rows.append([f"{name} parts", f"{stack_text(st['count'], st['part'])}, usable travel "
                                          f"{format_quantity(st['usable_travel'], 'length')}"])
    rows += [["k(0), series rate below the transition", _k(prof.rate_at_zero)],
             ["largest k(F) for |F| ≤ stall force", _k(prof.rate_max(F_max))],
             ["spring travel at stall force", format_quantity(abs(prof.deflection(F_max)), "length")],
             ["energy stored at stall force", f"{prof.energy(F_max):.4g} J"]]
    for key, dim in (("piston_area", "area"), ("supply_pressure", "pressure"), ("valve_rated_flow", "flow")):
        rows.append([key.replace("_", " "), format_quantity(a.values[key], dim)])
    rows += [["κ at zero force (eq 12)", f"{a.values['kappa']:.4g}"],
             ["I at zero force (eq 12)", f"{a.values['I']:.4g}"]]
    blocks.append(("p", "The spring a supplier needs, and the rest of the design. κ and I are referred to k(0); "
                        "the physical PI gains are fixed, so at an operating force F the loop sees κ unchanged, "
                        "I(F) = I·k(0)/k(F) and ω_o ∝ k(F)."))
    blocks.append(("table", ["", "value"], rows))
    rows = []
    for r in sol.problem.requirements:
        m = a.margins[r.name]
        from .text import required_text

        rows.append([r.name, required_text(r),
                     format_quantity(m.achieved, r.dimension, r.unit) if m.achieved is not None else "—",
                     "—" if m.margin is None else f"{m.margin:.3f}",
                     worst_force_text(sol.problem, r.name, a.worst_force[r.name]).removeprefix("at "),
                     "met" if m.met else "**NOT MET**"])
    blocks.append(("p", "Margins on the exact profile, each at its worst operating force (a dense check of "
                        "201 forces per range, both sides of the transition):"))
    blocks.append(("table", ["requirement", "required", "achieved (worst)", "margin", "worst at force", ""], rows))
    from ..springs_review import warnings_of

    warnings = warnings_of(sol)
    if warnings:
        blocks.append(("p", "**Design-review warnings** (rules of thumb, not requirements):"))
        blocks.append(("list", warnings))


def _comparison(doc, sol, number):
    blocks = doc.section(f"{number}. Against the best linear spring")
    blocks.append(("p", "The paper's closing conjecture — \"nonlinear stiffening springs may ease the design "
                        "tradeoffs\" — answered on this task: the best linear spring (any rate in the profile's "
                        "span, every other parameter free, the same requirements at zero force) against this "
                        "profile."))
    blocks.append(("p", eased_by(sol)))
    if sol.linear is not None:
        mine = ", ".join(f"{x:.4g}" for x in sol.leximin) if sol.status == "optimal" else "infeasible"
        rate = sol.linear.get("spring_rate")
        blocks.append(("table", ["spring", "leximin (ln margin/weight, smallest first)"], [
            [f"this {sol.analysis.profile.type.replace('_', '-')} profile", mine],
            ["best linear spring" + (f" ({_k(rate)})" if rate else ""), linear_leximin_text(sol.linear)]]))
    text = stages_text(sol)
    if text:
        blocks.append(("p", text))


def stages_text(sol) -> str | None:
    """The leximin's stages as run: what each fixed, at what level, and whether its design was kept."""
    stages = (sol.solver or {}).get("stages")
    if not stages:
        return None
    parts = []
    for i, st in enumerate(stages, 1):
        how = "" if st["kept"] else (" (its solve did not hold the earlier levels on the exact check, so the "
                                     "previous design stands and these keep their levels there)")
        parts.append(f"stage {i} fixed {', '.join(st['fixed'])} at {st['level']:.4g}{how}")
    final = ", ".join(f"{n} {v:.4g}" for n, v in sorted(sol.levels.items(), key=lambda kv: kv[1]))
    return (f"The leximin took {len(stages)} stage(s), each holding the requirements that blocked the one before "
            f"and raising the rest: {'; '.join(parts)}.  The levels of the design reported, on the exact dense "
            f"check (the leximin above): {final}.")


def _assumptions(doc, number):
    blocks = doc.section(f"{number}. Model assumptions and software")
    from ..review import _versions

    blocks.append(("list", [
        "Robinson & Pratt (ICRA 2000), section III, at each operating force: every linear metric is the "
        "paper's with the local stiffness k(F) and the physical PI gains, which software sets and which do not "
        "change with force.",
        "A dual-rate spring is a soft and a stiff spring in series, the soft one solid above the transition "
        "force; the optimizer sees the transition smoothed over 1.5 % of it, every check uses the exact step.",
        "Margins: achieved/required for a floor, required/achieved for a ceiling (ratio of linear magnitudes "
        "for decibels), the worst over the requirement's operating forces.",
    ]))
    blocks.append(("table", ["software", "version"], [[k, v] for k, v in _versions().items()]))


def spring_document(sol, available, provenance=None, simulation_section=None):
    """The report as :class:`codesign.report.document.Document` sections."""
    from .document import Document

    doc = Document(f"Design review: {sol.problem.name}")
    _task(doc, sol, provenance)
    _recommendation(doc, sol)
    blocks = doc.section("3. Figures")
    blocks += [("figure", n, c) for n, c in FIGURES.items() if n in available]
    _comparison(doc, sol, 4)
    number = 5
    if simulation_section is not None:
        simulation_section(doc, number)
        number += 1
    _assumptions(doc, number)
    return doc


def profile_figure(sol):
    """Force–deflection curve and the local stiffness k(F), up to the stall force."""
    # the report's matplotlib set-up (backend, reproducible SVG): where a figure is drawn
    from .figures import plt

    a, prof = sol.analysis, sol.analysis.profile
    F_max = a.values["supply_pressure"] * a.values["piston_area"]
    F = np.linspace(0.0, F_max, 600)
    if prof.type == "dual_rate" and prof.transition_force < F_max:
        F = np.sort(np.concatenate([F, [prof.transition_force * (1 - 1e-9), prof.transition_force]]))
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.6))
    ax[0].plot([1e3 * prof.deflection(f) for f in F], F, color="#1f77b4")
    ax[0].set(xlabel="deflection (mm)", ylabel="force (N)", title="force–deflection")
    ax[1].plot(F, [prof.stiffness(f) / 1e3 for f in F], color="#2ca02c")
    ax[1].set(xlabel="force (N)", ylabel="k(F) (kN/m)", title="local stiffness", yscale="log")
    fig.subplots_adjust(**_MARGINS["spring_profile"])
    return fig


def margins_figure(sol):
    """Each requirement's margin against operating force (log axis, 1 = just met)."""
    # the report's matplotlib set-up (backend, reproducible SVG): where a figure is drawn
    from .figures import plt

    a, prof = sol.analysis, sol.analysis.profile
    fig, ax = plt.subplots(figsize=(7, 3.8))
    for n, pairs in a.per_force.items():
        pts = [(f, m.margin) for f, m in pairs if m.margin and m.margin > 0 and math.isfinite(m.margin)]
        if len(pts) > 1:
            ax.plot(*zip(*pts), label=n)
        elif pts:
            ax.plot(*zip(*pts), "o", label=n)
    ax.axhline(1.0, color="k", lw=0.8)
    if prof.type == "dual_rate":
        ax.axvline(prof.transition_force, color="0.4", ls=":", lw=0.8)
    ax.set(xlabel="operating force (N)", ylabel="margin (≥ 1: met)", title="margins against operating force",
           yscale="log")
    ax.legend(fontsize=7)
    fig.subplots_adjust(**_MARGINS["spring_margins"])
    return fig


def write_spring_report(sol, out_dir, no_report=False, simulation=None, painter=None):
    """design.json, and unless ``no_report`` report.md, report.html and the figures, whole or not at all.

    ``simulation``: ``(json, figure, section)`` of ``--simulate`` — its data, a matplotlib figure and a
    callable adding its section — or None.  ``painter``: where the profile's two figures are drawn
    (:func:`codesign.report.report_painter.report_painter`, a child started before the solve; by default
    this process), closed here; its failure raises and nothing is written.
    """
    from ..review import provenance as _provenance
    from .document import to_html, to_markdown
    from .files import write_atomically, write_json

    if painter is None:
        from .report_painter import InProcessReportPainter

        painter = InProcessReportPainter()
    pv = _provenance(sol.problem)
    data = sol.to_json() | {"provenance": pv}  # simulate --design checks the task's SHA-256 against it

    def fill(tmp):
        write_json(tmp / "design.json", data)
        if no_report:
            return
        painter.start(sol, list(FIGURES))  # drawn there while this process writes the rest
        (tmp / "figures").mkdir()
        svgs, paths = {}, {}
        if simulation is not None:
            write_json(tmp / "simulation.json", simulation[0])
        drawn = {name: svg for name, (svg, _) in painter.figures().items()}
        if simulation is not None:  # drawn by the simulation's own module, in this process
            from .figures import render

            drawn["simulation"] = render(simulation[1], png=False)[0]
        for name, svg in drawn.items():
            (tmp / "figures" / f"{name}.svg").write_text(svg, encoding="utf-8")
            svgs[name], paths[name] = svg, f"figures/{name}.svg"
        doc = spring_document(sol, set(svgs), pv, simulation[2] if simulation is not None else None)
        (tmp / "report.md").write_text(to_markdown(doc, paths) + "\n", encoding="utf-8")
        footer = f"codesign {pv.get('codesign', '')} · {sol.problem.name}"
        (tmp / "report.html").write_text(to_html(doc, svgs, footer) + "\n", encoding="utf-8")

    try:
        return write_atomically(out_dir, fill)
    finally:
        painter.close()
