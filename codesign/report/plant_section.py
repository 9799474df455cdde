"""The report's section on the completed plant (issue 13): shown, never computed here.

It reads :class:`codesign.plant_review.PlantReview` (``review.plant``): the
model table, the hydraulic stiffness against the spring's, the gain margin,
the passivity verdict, the direction that limits each requirement of a
single rod, the open-loop figure in the manner of the paper's Fig 6, and how
far the recommendation moves against the ideal model.
"""

from __future__ import annotations

import math

from ..spec import PLANT_KEYS
from ..units import format_quantity

__all__ = ["CAPTION", "FIGURE", "add_section", "open_loop_figure"]

FIGURE = "open_loop"
CAPTION = ("Open loop of servo valve, piston, spring and sensor (current to spring force at a fixed load, per unit "
           "of rated current), in Hz as the paper's Fig 6: the valve's second-order stage and the oil resonance "
           "are the peaks above the force loop's band.")


def open_loop_figure(review):
    """Magnitude and phase of the plant (no controller) per direction."""
    # the report's matplotlib set-up (backend, fonts, reproducible SVG): here only
    from .figures import plt

    fig, (mag, ph) = plt.subplots(2, 1, figsize=(6.2, 4.6), sharex=True)
    for name, (f, db, deg) in review.plant.open_loop.items():
        mag.semilogx(f, db, label=name)
        ph.semilogx(f, deg)
    mag.set_title("Open loop: valve, piston, spring and sensor (Fig 6 form)")
    mag.set_ylabel("magnitude (dB re 1 N)")
    ph.set_ylabel("phase (deg)")
    ph.set_xlabel("frequency (Hz)")
    mag.legend(fontsize=8)
    return fig


def _value(key, value):
    dim = PLANT_KEYS[key]
    if key == "control_rate":
        return f"{value / (2 * math.pi):.4g} Hz"
    return format_quantity(value, dim)


def add_section(doc, review, available, number: int) -> int:
    """Append the section when the task uses the completed plant; returns the next section number."""
    pr = getattr(review, "plant", None)
    if pr is None:
        return number
    blocks = doc.section(f"{number}. The completed plant")
    rows = [[k, _value(k, v), effect] for k, v, effect in pr.terms]
    blocks.append(("p", "Terms of the model beyond the paper's eqs 1–3 (every other is the paper's):"))
    blocks.append(("table", ["term", "value", "what it does"], rows))
    if pr.hydraulic_stiffness is not None:
        ratio = pr.hydraulic_stiffness / pr.spring_rate
        blocks.append(("p", f"Hydraulic stiffness k_h = {format_quantity(pr.hydraulic_stiffness, 'stiffness')} "
                            f"against the spring's {format_quantity(pr.spring_rate, 'stiffness')}: k_h/k_s = "
                            f"{ratio:.3g} (the paper assumes k_h ≫ k_s; the force loop sees the series stiffness "
                            f"{format_quantity(pr.spring_rate * ratio / (1 + ratio), 'stiffness')})."))
    gm = pr.gain_margin_db
    blocks.append(("p", "Gain margin: " + ("none needed (no phase crossover)" if gm is None or math.isinf(gm)
                                          else f"{gm:.3g} dB") + "."))
    if pr.passivity_index is not None:
        verdict = "passive" if pr.passivity_index >= 0 else "NOT passive"
        blocks.append(("p", f"Passivity over the `passive` band: {verdict} (index {pr.passivity_index:.3g}; "
                            "≥ 0 means coupled-stable with any passive environment there)."))
    if pr.directions:
        worse = ", ".join(f"{n}: {d}" for n, d in pr.directions.items())
        blocks.append(("p", f"Single-rod cylinder, the direction that sets each margin: {worse}."))
    if FIGURE in available:
        blocks.append(("figure", FIGURE, CAPTION))
    if pr.ideal_design is not None:
        a = review.solution.analysis
        d, m = a.design.to_dict(), a.metrics
        rows = []
        for key, dim, source in (("spring_rate", "stiffness", "design"), ("piston_area", "area", "design"),
                                 ("kappa", "dimensionless", "design"), ("I", "dimensionless", "design"),
                                 ("closed_loop_bandwidth", "frequency", "metrics"),
                                 ("phase_margin_deg", "angle", "metrics"), ("impedance_peak", "stiffness", "metrics")):
            full = d.get(key) if source == "design" else m.get(key)
            ideal = pr.ideal_design.get(key) if source == "design" else pr.ideal_metrics.get(key)
            change = f"{(full / ideal - 1) * 100:+.3g} %" if full and ideal else "—"
            rows.append([key, format_quantity(ideal, dim), format_quantity(full, dim), change])
        blocks.append(("p", "How far the recommendation moves against the ideal model (the same task solved "
                            "without the terms above and without gain-margin and passivity requirements):"))
        blocks.append(("table", ["", "ideal model", "completed plant", "change"], rows))
        why = []
        if pr.lag_at_crossover:
            total = sum(pr.lag_at_crossover.values())
            parts = ", ".join(f"{k} {v:.3g}°" for k, v in pr.lag_at_crossover.items())
            why.append(f"at the loop's crossover ({pr.crossover / (2 * math.pi):.4g} Hz) the new terms take "
                       f"{total:.3g}° of phase ({parts}) that the paper's loop does not have, so the same phase "
                       "margin needs a lower loop gain or an earlier integral zero, and the closed-loop bandwidth "
                       "falls")
        if pr.directions.get("force") == "retract":
            why.append("retracting on the annulus, the force rating needs P_s (A − πd²/4) ≥ F, a larger bore")
        if why:
            blocks.append(("p", "Why: " + "; ".join(why) + "."))
    return number + 1

