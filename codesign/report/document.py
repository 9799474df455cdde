"""The design-review report: ``report.md`` and a self-contained ``report.html``.

Both come from one list of sections (paragraphs, tables, lists, figures), in
review order: the task, the recommendation, the figures, what the front says,
the design-review checks, the model's assumptions and the software.  The HTML
inlines every figure as SVG and loads nothing from outside; it prints well.
Reads the :class:`codesign.review.Review`; computes nothing.
"""

from __future__ import annotations

import html
import math
from dataclasses import dataclass, field

from ..spec import DESIGN_KEYS as _DIMS
from ..units import format_quantity
from . import duty_section, plant_section, tolerance_section
from .captions import CAPTIONS, SIMULATION
from .text import achieved_cells, required_text, stack_text

__all__ = ["Document", "build", "to_markdown", "to_html"]


@dataclass
class Document:
    title: str
    sections: list = field(default_factory=list)  # (title, [blocks])

    def section(self, title):
        blocks = []
        self.sections.append((title, blocks))
        return blocks


def _p(text):
    return ("p", text)


def _table(header, rows):
    return ("table", header, rows)


def _list(items):
    return ("list", items)


def _figure(name, caption):
    return ("figure", name, caption)


def _hz(w):
    return f"{w / (2 * math.pi):.4g} Hz"


def _task(doc, review):
    problem = review.solution.problem
    blocks = doc.section("1. The task")
    pv = review.provenance
    if pv:
        date = f", {pv['date']}" if pv.get("date") else ""
        sha = pv.get("task_sha256")
        blocks.append(_p(f"codesign {pv.get('codesign')}{date}; task file SHA-256 "
                         f"`{sha if sha else 'not a file'}`."))
    blocks.append(_p(f"Task file `{problem.source}`. Requirements as written; each is a constraint, and the "
                     f"weighted ones ({', '.join(f'{n} ×{w:g}' for n, w in problem.weights)}) are balanced by "
                     "the lexicographic max–min of ln(margin)/weight."))
    rows = []
    for r in problem.requirements:
        bound = "at least" if r.sense == "min" else "at most"
        rows.append([r.name, f"{r.metric} {bound}", r.text + (" (default)" if r.default else "")])
    blocks.append(_table(["requirement", "metric bounded", "as written"], rows))
    # valve_time_constant is stored; the engineer may have written a bandwidth in Hz.
    written = {"valve_time_constant": "valve_bandwidth"} if "Hz" in (problem.parameter(
        "valve_time_constant").text or "") else {}
    rows = [[written.get(p.name, p.name), "fixed" if p.fixed else "chosen", p.text] for p in problem.parameters]
    blocks.append(_table(["design parameter", "", "as written"], rows))


def _recommendation(doc, review):
    s = review.solution
    a = s.analysis
    blocks = doc.section("2. The recommendation")
    if s.status != "optimal":
        blocks.append(_p("**No design meets every requirement.** " + " ".join(
            x[0].upper() + x[1:] + "." for x in s.infeasibility.sentences())))
        if a is not None:
            blocks.append(_p("The closest design (the largest smallest margin over all requirements) for reference:"))
            blocks.append(_margins(review))
            note = s.infeasibility.also_short(a)
            if note:
                blocks.append(_p(note[0].upper() + note[1:] + "."))
        return
    d = a.design
    sp = review.spring
    nom = " (nominal plant)" if getattr(s, "robust", None) is not None else ""  # issue 14: margins are worst-case
    rows = [
        ["spring rate", format_quantity(sp["rate"], "stiffness")],
        ["spring travel at stall force" + nom, format_quantity(sp["travel_at_stall"], "length")],
        ["spring force at that travel" + nom, format_quantity(sp["force_at_travel"], "force")],
        ["piston area", format_quantity(d.piston_area, "area")],
        ["bore diameter", f"{review.bore_diameter * 1e3:.2f} mm"],
        ["supply pressure", format_quantity(d.supply_pressure, "pressure")],
        ["valve rated flow at supply", format_quantity(d.valve_rated_flow, "flow")],
        ["valve bandwidth", _hz(1.0 / d.valve_time_constant)],
        ["κ (loop gain, eq 12)", f"{d.kappa:.4g}"],
        ["I (integral zero over ω_o, eq 12)", f"{d.I:.4g}"],
        ["ω_o (large-force bandwidth, eq 11)" + nom, f"{a.metrics['omega_o']:.4g} rad/s ({_hz(a.metrics['omega_o'])})"],
    ]
    if s.gains:
        rows.append(["PI gain K (eq 3)", f"{s.gains['K'] * 1e3:.4g} mA/N"])
        rows.append(["PI integral gain K_i (eq 3)", f"{s.gains['K_i']:.4g} rad/s"])
    else:
        rows.append(["physical PI gains", "need the valve's rated current (design.valve_rated_current)"])
    blocks.append(_p("The spring a supplier needs: its rate, a usable travel of at least the travel at stall "
                     "force, and the force at that travel."))
    blocks.append(_table(["", "value"], rows))
    blocks.append(_margins(review))
    if s.parts is not None:
        _parts(blocks, s.parts)
    if s.sensitivities:
        items = []
        for name, v in sorted(s.sensitivities.items(), key=lambda kv: (kv[1].stage, -kv[1].level_gain)):
            req = s.problem.requirement(name)
            looser = "lower" if req.sense == "min" else "higher"
            field = {"power": "power.speed", "impedance": "impedance.max"}.get(name, name)
            items.append(f"1 % {looser} {field} buys {v.margin_gain_percent:.3g} % more margin on "
                         f"{', '.join(v.holds)} (leximin level {v.stage}).")
        blocks.append(_p("Sensitivities (from the optimizer's multipliers):"))
        blocks.append(_list(items))


def _parts(blocks, choice):
    c = choice.best.candidate
    blocks.append(_p("Parts chosen from the catalogs (every combination solved in full or skipped for a stated "
                     "reason). Check that the catalogs hold your supplier's data."))
    rows = []
    if c.spring is not None:
        sp = c.spring
        rows.append(["springs", stack_text(c.count, sp.part) + (f" ({sp.standard})" if sp.standard else "")])
        rows.append(["rate", f"{c.count} × {format_quantity(sp.rate, 'stiffness')} = "
                             f"{format_quantity(c.rate, 'stiffness')}"])
        rows.append(["part's usable travel", format_quantity(sp.max_travel, "length")])
        if sp.outer_diameter:
            rows.append(["outer diameter, free length", f"{format_quantity(sp.outer_diameter, 'length')}, "
                                                        f"{format_quantity(sp.free_length, 'length')}"])
    if c.valve is not None:
        v = c.valve
        rows.append(["servo valve", v.part])
        rows.append(["rated flow", f"{format_quantity(v.rated_flow, 'flow')} at "
                                   f"{format_quantity(v.rated_pressure_drop, 'pressure')}"])
        rows.append(["valve bandwidth", _hz(v.bandwidth)])
    blocks.append(_table(["part", ""], rows))
    ranked = [o for o in choice.outcomes if o.feasible]
    cont = choice.continuous
    rows = [[o.candidate.label(), ", ".join(f"{x:.4f}" for x in o.solution.leximin)] for o in ranked[:6]]
    # The runners-up the screen skipped: their first level only (one local NLP stage), so that a review
    # still sees how close the alternatives came.
    screened = sorted((o for o in choice.outcomes if o.screen is not None), key=lambda o: -o.screen)
    rows += [[f"{o.candidate.label()} (screened, not solved in full)", f"{o.screen:.4f} (first level, local)"]
             for o in screened[:max(0, 6 - len(rows))]]
    if cont.status == "optimal":
        rows.append(["continuous optimum (no catalog: the task as written, its own valve and fixed values)",
                     ", ".join(f"{x:.4f}" for x in cont.leximin)])
    blocks.append(_p("The best combinations by their sorted weighted log-margins (the leximin, smallest first):"))
    blocks.append(_table(["combination", "ln(margin)/weight, smallest first"], rows))
    skipped = [o for o in choice.outcomes if o.solution is None]
    if skipped:
        local = sum(o.screen is not None for o in skipped)
        blocks.append(_p(f"{len(skipped)} combinations were skipped without a full solve, each for a stated reason: "
                         f"{len(skipped) - local} for a certain one, {local} by the local screen (a first leximin "
                         f"stage run locally that falls short of the chosen one's; the closest are among the "
                         f"runners-up above); the first few:"))
        blocks.append(_list([f"{o.candidate.label()}: {o.reason}" for o in skipped[:8]]))


def _margins(review):
    a, problem, base = review.solution.analysis, review.solution.problem, review.baseline
    label = "recommended" if review.solution.status == "optimal" else "closest design"
    if getattr(review.solution, "robust", None) is not None:
        label += f" ({review.solution.robust.achieved_label()})"
    header = ["requirement", "required", label, "margin", ""]
    if base is not None:
        header += ["baseline" + (" (nominal plant)" if problem.tolerances else ""), "margin", ""]
    rows = []
    verdict = lambda an, r: "met" if an.requirements[r.name].met else "**NOT MET**"
    for r in problem.requirements:
        row = [r.name, required_text(r), *achieved_cells(r, a), verdict(a, r)]
        if base is not None:
            row += [*achieved_cells(r, base), verdict(base, r)]
        rows.append(row)
    return _table(header, rows)


def _figures(doc, review, available):
    blocks = doc.section("3. Figures")
    for name, caption in CAPTIONS.items():
        if name in available:
            blocks.append(_figure(name, caption))


def _front_words(doc, review):
    s, front = review.solution, review.front
    blocks = doc.section("4. What the front says")
    if front is None or not front.points:
        blocks.append(_p("No front was computed."))
        return
    o = front.objectives
    held = (f", with {', '.join(front.held)} held at the recommendation's margin so that the recommended "
            f"design lies on it (the grey line is the front with every requirement merely met)"
            if front.held else "")
    blocks.append(_p(f"{len(front.points)} non-dominated points of {' vs '.join(o)}, each a KKT point of the "
                     f"co-design NLP with every requirement held{held}. Hypervolume {front.hypervolume:.4g} in "
                     f"log space (y = ±ln of each objective in SI units, larger is better) from the reference "
                     f"point ({', '.join(f'{v:.4g}' for v in front.reference)})."))
    if getattr(s, "robust", None) is not None:  # issue 14: a front of worst-case metrics
        blocks.append(_p(tolerance_section.FRONT_WORDS))
    if review.front_slope is not None and o[:2] == ("large_force_bandwidth", "impedance"):
        blocks.append(_p(f"Along the front the impedance rises as ω_o^{review.front_slope:.3f}: in this model "
                         f"stiffness buys large-force bandwidth and costs impedance almost one for one, so a "
                         f"weighted sum of log-margins would be flat along it; the leximin balances them instead."))
    elif review.front_slope is not None:
        blocks.append(_p(f"The front's log–log slope is {review.front_slope:.3f}."))
    if review.window is not None:
        w = review.window
        ends = "; ".join(f"the {side} end is set by {' and '.join(w.binding[side]) or 'the requirements'}"
                         for side in ("lower", "upper"))
        exact = (" It equals the static requirements' window of the geometric program, so the dynamic "
                 "requirements narrow it nowhere and the window is exact." if w.exact else
                 f" The static requirements alone (the geometric program) would allow "
                 f"{format_quantity(w.static[0], 'stiffness')} … {format_quantity(w.static[1], 'stiffness')}; "
                 f"the dynamic requirements narrow it." if w.static else "")
        blocks.append(_p(f"Spring window {format_quantity(w.lower, 'stiffness')} … "
                         f"{format_quantity(w.upper, 'stiffness')}: the spring rates for which some design — every "
                         f"other free parameter within its bounds, the PI gains re-tuned — meets every requirement, "
                         f"static and dynamic (each end is a design found by the optimizer and checked by direct "
                         f"analysis); {ends}.{exact} {_balance(s, w)}"))
    if review.front_ends:
        blocks.append(_p(_ends_words(review)))
    first = min(s.levels.items(), key=lambda kv: kv[1])[0] if s.levels else None
    binding = ", ".join(review.binding) or "none"
    blocks.append(_p(f"Binding at the recommendation (margin 1): {binding}. The tightest weighted requirement, "
                     f"which sets the first leximin level, is {first}."))


def _balance(s, w) -> str:
    """Where in the window the recommendation sits, in the margins' words (no second window)."""
    text = f"The recommendation {format_quantity(w.chosen, 'stiffness')} lies inside it"
    for level in sorted(set(round(v, 4) for v in s.levels.values())):
        tied = [n for n, v in s.levels.items() if abs(v - level) < 1e-4]
        if len(tied) > 1:  # the first level the leximin shares between requirements
            margins = ", ".join(f"{n} {s.analysis.requirements[n].margin:.3f}" for n in tied)
            text += f", where the leximin balances {' and '.join(tied)} (margins {margins})"
            break
    return text + "."


_SHOW = {"large_force_bandwidth": ("ω_o", lambda v: _hz(v)), "impedance": ("the impedance peak",
          lambda v: format_quantity(v, "stiffness")), "hydraulic_power": ("the hydraulic power",
          lambda v: f"{v / 1e3:.4g} kW"), "force_bandwidth": ("the force bandwidth", lambda v: _hz(v))}


def _ends_words(review) -> str:
    """"The front ends at ω_o = … where force_resolution's margin reaches 1", for each end."""
    parts = []
    for end in review.front_ends:
        what, show = _SHOW.get(end.objective, (end.objective, lambda v: f"{v:.4g}"))
        why = [f"{n}'s margin reaches 1" for n in end.requirements]
        why += [f"{n} reaches its {kind} bound {format_quantity(v, _DIMS.get(n, 'dimensionless'))}"
                for n, kind, v in end.parameters]
        reason = " and ".join(why) if why else "no further requirement binds (the other objective's best)"
        parts.append(f"at {what} = {show(end.value)} where {reason}")
    return "The front ends " + "; and ".join(parts) + "."


def _nonlinear(doc, review, number):
    blocks = doc.section(f"{number}. Nonlinear check")
    sim, s = review.simulation, review.simulation_summary
    from ..simulate import DISTORTION

    blocks.append(_p("The recommendation simulated in the time domain with what the linear model leaves out: "
                     "the command current clipped at the valve's rating, the square-root orifice of eq 7 in both "
                     "directions, and a PI controller with anti-windup."))
    slope = s["slope_above_omega_o"]
    items = [
        f"Small signal ({sim.small_signal.amplitude:.3g} N): gain within {100 * s['gain_error']:.2f} % and phase "
        f"within {s['phase_error_deg']:.2f}° of eq 5 below the closed-loop bandwidth.",
        f"Large force (output tracked within {100 * DISTORTION:.0f} % of the linear response): "
        f"{100 * s['low_frequency_share_of_stall']:.0f} % of the stall force at "
        f"{_hz(sim.large_force.frequency[0])}"
        + (" (the fundamental of a force flattened at stall exceeds the stall force, as a square wave's is "
           "4/π of its peak)" if s["low_frequency_share_of_stall"] > 1.0 else "")
        + (f"; above 2 ω_o the amplitude falls with log–log slope {slope:.2f} (the slew limit's is −1)."
           if slope is not None else "."),
        f"Backdriven at zero command: stiffness within {100 * s['backdrive_error']:.2f} % of eq 6.",
    ]
    for st in s["step"]:
        items.append(f"Step to {100 * st['level']:.0f} % of stall: rise {1e3 * st['rise_time']:.3g} ms, overshoot "
                     f"{100 * st['overshoot']:.1f} %, settled (2 %) in {1e3 * st['settling_time']:.3g} ms.")
    blocks.append(_list(items))
    blocks.append(_figure(SIMULATION, "Nonlinear check: small signal against eq 5, the largest force tracked "
                                        "against eq 10 and the slew limit, force steps, backdriving against eq 6."))


def _checks(doc, review, number=5):
    blocks = doc.section(f"{number}. Design-review checks")
    if not review.checks:
        blocks.append(_p("None (no recommendation)."))
        return
    blocks.append(_list([("OK — " if c.passed else "**WARNING** — ") + c.text for c in review.checks]))


def _assumptions(doc, review, number=6):
    blocks = doc.section(f"{number}. Model assumptions and software")
    blocks.append(_list([
        "Robinson & Pratt (ICRA 2000), section III: a first-order servo valve (eq 1), higher valve dynamics "
        "an order of magnitude above the band of interest; a linear spring in both directions; the spring's "
        "deflection is the force measurement.",
        "The cylinder is double-rod (a rod through both ends): equal piston areas A on both sides, so the "
        "same force per pressure and the same speed per flow in both directions. A single-rod cylinder "
        "differs by its area ratio in one direction and is not what this model designs.",
        "The large-force bandwidth uses the linearised saturation of eq 8 (a worse case than the square-root "
        "orifice of eq 7); the force–speed curve and the power point use eq 7 with negligible return pressure.",
        "The load is fixed for the force response (eq 13) and free at zero commanded force for the impedance "
        "(eq 14). Friction, leakage, oil compressibility and sensor noise are not modelled.",
        "Margins: achieved/required for a floor, required/achieved for a ceiling (ratio of linear "
        "magnitudes for decibels); every metric is checked again by direct analysis of the design.",
    ]))
    blocks.append(_table(["software", "version"], [[k, v] for k, v in review.versions.items()]))
    pv = review.provenance
    if pv:
        rows = [["codesign", pv.get("codesign")], ["task file", f"`{pv.get('task')}`"],
                ["task file SHA-256", f"`{pv.get('task_sha256') or 'not a file'}`"]]
        if pv.get("date"):
            rows.append(["date (SOURCE_DATE_EPOCH)", pv["date"]])
        blocks.append(_table(["provenance", ""], rows))


def build(review, available_figures) -> Document:
    """The report as sections of blocks."""
    s = review.solution
    doc = Document(f"Design review: {s.problem.name}")
    _task(doc, review)
    _recommendation(doc, review)
    number = 5
    if s.status == "optimal":
        _figures(doc, review, available_figures)
        _front_words(doc, review)
        number = plant_section.add_section(doc, review, available_figures, number)  # issue 13
        number = tolerance_section.add_section(doc, review, available_figures, number)  # issue 14
        number = duty_section.add_section(doc, review, available_figures, number)  # issue 15
        if review.simulation is not None and SIMULATION in available_figures:
            _nonlinear(doc, review, number)
            number += 1
        _checks(doc, review, number)
        number += 1
    _assumptions(doc, review, number)
    return doc


def _md_cell(x):
    return str(x).replace("|", "\\|")


def to_markdown(doc: Document, figure_paths: dict[str, str]) -> str:
    out = [f"# {doc.title}", ""]
    for title, blocks in doc.sections:
        out += [f"## {title}", ""]
        for b in blocks:
            if b[0] == "p":
                out += [b[1], ""]
            elif b[0] == "list":
                out += [f"- {item}" for item in b[1]] + [""]
            elif b[0] == "table":
                out.append("| " + " | ".join(_md_cell(h) for h in b[1]) + " |")
                out.append("|" + "---|" * len(b[1]))
                out += ["| " + " | ".join(_md_cell(c) for c in row) + " |" for row in b[2]]
                out.append("")
            elif b[0] == "figure":
                out += [f"![{b[2]}]({figure_paths[b[1]]})", "", f"*{b[2]}*", ""]
    return "\n".join(out)


_CSS = """
body{font-family:system-ui,-apple-system,'Segoe UI',Helvetica,Arial,sans-serif;max-width:52rem;margin:2rem auto;
padding:0 1rem;color:#222;line-height:1.45}
h1{font-size:1.5rem;border-bottom:2px solid #333}h2{font-size:1.2rem;margin-top:2rem;border-bottom:1px solid #bbb}
table{border-collapse:collapse;margin:.6rem 0}td,th{border:1px solid #ccc;padding:.2rem .5rem;text-align:left;
vertical-align:top}th{background:#f2f2f2}figure{margin:1rem 0;page-break-inside:avoid;break-inside:avoid}
figure svg{max-width:100%;height:auto}figcaption{font-size:.9rem;color:#444}
.warn{color:#a00;font-weight:600}
.keep{break-inside:avoid;page-break-inside:avoid}
h1,h2{break-after:avoid;page-break-after:avoid}
@media print{body{margin:0;max-width:none;font-size:10pt}h2{margin-top:1.2rem}
table,figure,li{page-break-inside:avoid;break-inside:avoid}thead{display:table-header-group}
figure svg{max-height:120mm}p{orphans:3;widows:3}}
@page{size:A4;margin:15mm 15mm 18mm 15mm;
@bottom-center{content:"page " counter(page) " of " counter(pages);font-size:8pt;color:#555}
@bottom-right{content:"FOOTER";font-size:8pt;color:#555}}
"""


def _inline(text: str) -> str:
    """Escape, then the two Markdown marks the report uses: **bold** and `code`."""
    out = html.escape(text)
    parts = out.split("**")
    out = "".join(f'<strong class="warn">{p}</strong>' if i % 2 else p for i, p in enumerate(parts))
    parts = out.split("`")
    return "".join(f"<code>{p}</code>" if i % 2 else p for i, p in enumerate(parts))


def _css_string(text: str) -> str:
    """Text safe inside a CSS string literal (the footer)."""
    return "".join(c if c.isalnum() or c in " .:-_/()," else " " for c in text)


def _html_block(b, svgs) -> str:
    if b[0] == "p":
        return f"<p>{_inline(b[1])}</p>"
    if b[0] == "list":
        return "<ul>" + "".join(f"<li>{_inline(i)}</li>" for i in b[1]) + "</ul>"
    if b[0] == "table":
        head = "".join(f"<th>{_inline(str(h))}</th>" for h in b[1])
        rows = "".join("<tr>" + "".join(f"<td>{_inline(str(c))}</td>" for c in row) + "</tr>" for row in b[2])
        return f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>"
    return f"<figure>{svgs[b[1]]}<figcaption>{_inline(b[2])}</figcaption></figure>"


def to_html(doc: Document, svgs: dict[str, str], footer: str = "") -> str:
    """The self-contained HTML. In print: A4 pages numbered "page n of N" (CSS page counters),
    ``footer`` at the bottom right, and each heading kept on one page with the block after it."""
    css = _CSS.replace("FOOTER", _css_string(footer))
    out = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
           f"<title>{html.escape(doc.title)}</title>", f"<style>{css}</style></head><body>",
           f"<h1>{html.escape(doc.title)}</h1>"]
    for title, blocks in doc.sections:
        # A heading and its first block in one unbreakable box: no heading alone at a page's foot.
        # A first paragraph that leads into a table or list ("...:") keeps that block with it too.
        n = 1 if blocks else 0
        if len(blocks) > 1 and blocks[0][0] == "p" and blocks[1][0] in ("table", "list"):
            n = 2
        first = "".join(_html_block(b, svgs) for b in blocks[:n])
        out.append(f'<section><div class="keep"><h2>{html.escape(title)}</h2>{first}</div>')
        out += [_html_block(b, svgs) for b in blocks[n:]]
        out.append("</section>")
    out.append("</body></html>")
    return "\n".join(out)

