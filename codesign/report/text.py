"""Plain-text tables for the terminal.  Reads results; computes nothing."""

from __future__ import annotations

import math

from ..metrics import PLANT_METRIC_DIMENSIONS, Analysis
from ..spec import DESIGN_KEYS, Problem
from ..units import format_quantity

__all__ = ["analysis_table", "design_line", "requirements_table", "metrics_table", "solution_summary",
           "front_summary", "required_text", "achieved_cells", "stack_text"]

_METRIC_DIMENSIONS = {
    "omega_o": "frequency",
    "closed_loop_bandwidth": "frequency",
    "impedance_peak": "stiffness",
    "max_force": "force",
    "no_load_speed": "speed",
    "speed_at_power_point": "speed",
    "force_resolution": "force",
    "spring_travel": "length",
    "phase_margin_deg": "angle",
    "resonance_peak_db": "decibel",
    "kappa": "dimensionless",
    "I": "dimensionless",
    "V": "dimensionless",
    **PLANT_METRIC_DIMENSIONS,  # the completed plant's (issue 13)
    "duty_flow_margin": "dimensionless",
    "duty_peak_flow": "flow",
    "duty_tracking_error": "dimensionless",
    "duty_spring_travel": "length",
}


def _power(value: float | None) -> str:
    return "—" if value is None else f"{value:.4g} W"


def design_line(design: dict[str, float]) -> str:
    """``spring_rate 315 kN/m · piston_area 1.29 cm^2 · …``."""
    parts = []
    for key, dim in DESIGN_KEYS.items():
        if key in design:
            shown = format_quantity(design[key], dim, "um" if key == "sensor_resolution" else None)
            if key == "valve_time_constant":
                shown += f" ({1.0 / (2 * math.pi * design[key]):.4g} Hz)"
            parts.append(f"{key} {shown}")
    return " · ".join(parts)


def _table(header: list[str], rows: list[list[str]]) -> str:
    widths = [max(len(str(r[i])) for r in [header, *rows]) for i in range(len(header))]
    lines = ["  ".join(str(c).ljust(w) for c, w in zip(row, widths)).rstrip() for row in [header, *rows]]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def required_text(req) -> str:
    """``≥ 0.5 m/s at 2000 N``: a requirement's bound in the units the task file used."""
    bound = "≥" if req.sense == "min" else "≤"
    text = f"{bound} {format_quantity(req.required, req.dimension, req.unit)}"
    if req.name == "power":
        text += f" at {format_quantity(req.point_force, 'force')}"
    if req.name in ("impedance", "passive"):  # passive: index ≥ 0 up to its band (issue 13)
        text += f" up to {format_quantity(req.band, 'frequency')}"
    if req.default:
        text += " (default)"
    return text


def achieved_cells(req, analysis: Analysis) -> list[str]:
    """Achieved value (in the task file's unit) and margin of ``req`` at ``analysis``."""
    m = analysis.requirements[req.name]
    return [format_quantity(m.achieved, req.dimension, req.unit), "—" if m.margin is None else f"{m.margin:.3f}"]


def requirements_table(problem: Problem, analysis: Analysis, achieved: str = "achieved") -> str:
    """Requirement, required, achieved, margin, met; in the units the task file used (``achieved``: its header)."""
    rows = []
    # A single rod is two plants: say which direction each achieved value is (its worse one).
    directions = dict(analysis.directions)
    by_direction = bool(directions) and set(directions.values()) <= {"extend", "retract"}
    for req in problem.requirements:
        met = analysis.requirements[req.name].met
        row = [req.name, required_text(req), *achieved_cells(req, analysis), "yes" if met else "NO"]
        rows.append(row + [directions.get(req.name, "")] if by_direction else row)
    header = ["requirement", "required", achieved, "margin", "met"]
    return _table(header + ["worse direction"] if by_direction else header, rows)


def metrics_table(analysis: Analysis) -> str:
    """Every metric, SI value and a readable unit."""
    rows = []
    for key, value in analysis.metrics.items():
        if key == "stable":
            shown = "yes" if value else "NO"
        elif key in ("max_power", "hydraulic_power", "duty_mean_power"):
            shown = _power(value)
        elif key == "duty_energy_per_cycle":
            shown = f"{value:.4g} J"
        else:
            shown = format_quantity(value, _METRIC_DIMENSIONS[key])
            if key in ("omega_o", "closed_loop_bandwidth") and value is not None and math.isfinite(value):
                shown += f" ({value:.4g} rad/s)"
        rows.append([key, shown])
    return _table(["metric", "value"], rows)


def analysis_table(problem: Problem, analysis: Analysis, title: str = "design") -> str:
    """The full terminal summary of one analysis."""
    verdict = "meets every requirement" if analysis.feasible else "does NOT meet every requirement"
    return "\n".join([
        f"{problem.name} — {title}: {verdict}",
        design_line(analysis.design.to_dict()),
        "",
        requirements_table(problem, analysis),
        "",
        metrics_table(analysis),
    ])


def _bore_mm(area: float) -> float:
    return 2.0 * math.sqrt(area / math.pi) * 1e3


def stack_text(count: int, part: str) -> str:
    """Catalog springs as the terminal and the report name them: ``4 × DS-32-blue in parallel``, or the
    part alone for one."""
    return f"{count} × {part} in parallel" if count > 1 else part


def solution_summary(solution) -> str:
    """The terminal summary of :func:`codesign.solve`'s answer."""
    problem = solution.problem
    lines = []
    if solution.status != "optimal":
        lines.append(f"{problem.name} — INFEASIBLE: no design meets every requirement")
        if solution.infeasibility is not None:
            lines += [f"  {s}" for s in solution.infeasibility.sentences()]
        if solution.analysis is not None:
            lines += ["", "the closest design (largest smallest margin over all requirements):",
                      design_line(solution.analysis.design.to_dict()), "",
                      requirements_table(problem, solution.analysis)]
            note = solution.infeasibility.also_short(solution.analysis) if solution.infeasibility else None
            lines += [note] if note else []
        return "\n".join(lines)
    analysis = solution.analysis
    d = analysis.design
    lines.append(f"{problem.name} — recommended design (status: {solution.status})")
    lines.append(design_line(d.to_dict()))
    robust = getattr(solution, "robust", None)  # issue 14: metrics nominal, margins worst over scenarios
    lines.append(f"piston bore {_bore_mm(d.piston_area):.2f} mm · spring travel at stall "
                 f"{format_quantity(analysis.metrics['spring_travel'], 'length')}"
                 + (" (nominal plant)" if robust is not None else ""))
    if solution.gains:
        g = solution.gains
        lines.append(f"PI gains (eq 3): K = {g['K'] * 1e3:.4g} mA/N, K_i = {g['K_i']:.4g} rad/s")
    header = f"achieved ({robust.achieved_label()})" if robust is not None else "achieved"
    lines += ["", requirements_table(problem, analysis, header), ""]
    order = sorted(solution.levels.items(), key=lambda kv: kv[1])
    lines.append("leximin (ln margin / weight, smallest first): "
                 + ", ".join(f"{n} {v:.4f}" for n, v in order))
    dims = {p.name: p for p in problem.parameters}
    if "spring_rate" in dims and not dims["spring_rate"].fixed:
        from ..optimize import spring_window  # cached: the same window design.json and the report show

        w = spring_window(problem, analysis, solution.sizing)
        lines.append(f"spring_rate window (every requirement, other parameters free): "
                     f"{format_quantity(w.lower, 'stiffness')} … {format_quantity(w.upper, 'stiffness')} "
                     f"(lower end: {', '.join(w.binding['lower'])}; upper end: {', '.join(w.binding['upper'])})")
    for key in ("piston_area",):
        if key in dims and not dims[key].fixed:
            lo, hi = solution.sizing.windows[key]
            dim = DESIGN_KEYS[key]
            lines.append(f"{key} window of the static requirements (GP): "
                         f"{format_quantity(lo, dim)} … {format_quantity(hi, dim)}")
    if solution.sensitivities:
        lines.append("sensitivities (1 % looser requirement → margin gained at its leximin level):")
        for name, s in sorted(solution.sensitivities.items(), key=lambda kv: (kv[1].stage, -kv[1].level_gain)):
            lines.append(f"  {name:<22} +{s.margin_gain_percent:.3g} % at level {s.stage} "
                         f"({', '.join(s.holds)})")
    return "\n".join(lines)


def front_summary(front) -> str:
    """A few lines on a Pareto front for the terminal."""
    if not front.points:
        return f"{front.problem} — no Pareto front: no design meets every requirement"
    lines = [f"{front.problem} — Pareto front of {' vs '.join(front.objectives)}: {len(front.points)} points, "
             f"{front.solves} NLP solves",
             f"hypervolume {front.hypervolume:.4g} in y = ±ln(metric, SI) from the reference "
             f"({', '.join(f'{v:.4g}' for v in front.reference)})"]
    slope = front.slope()
    if slope is not None:
        lines.append(f"log–log slope of the front: {slope:.4f}")
    from ..pareto import OBJECTIVES

    first, last = front.points[0].values, front.points[-1].values
    # In the units the report and solve's summary use (a frequency in Hz, a stiffness in kN/m), not SI.
    lines.append("ends: " + " … ".join(
        ", ".join(f"{o} {format_quantity(float(v), OBJECTIVES[o][2])}" for o, v in zip(front.objectives, vals))
        for vals in (first, last)))
    return "\n".join(lines)
