"""The solve report's figures by name, their captions, and which of them a review draws.

No matplotlib here: the results folder is checked, and the report's documents are built, by a
process that may never import it (the figures drawn in a child, :mod:`codesign.report.report_painter`).
"""

from __future__ import annotations

from . import duty_section, plant_section, tolerance_section

__all__ = ["CAPTIONS", "SIMULATION", "report_figure_names", "report_figures"]

#: The section 3 figures, name -> caption, in report order (drawn by :data:`codesign.report.figures.FIGURES`).
CAPTIONS = {
    "pareto": "The Pareto front; the recommended design and the baseline; "
              "requirement floors and ceilings shaded as forbidden.",
    "spring_window": "The spring window: the spring rates for which some design (every other "
                     "free parameter within its bounds, the PI gains re-tuned) meets every "
                     "requirement; each shaded side names the requirements that end it.",
    "bode_force": "Fixed-load force response (the paper's Fig 4) in Hz; the "
                  "force-bandwidth and large-force-bandwidth frequencies marked, "
                  "the regions the requirements forbid shaded.",
    "bode_impedance": "Free-load impedance (the paper's Fig 5 times the spring "
                      "rate) in Hz; the impedance band and ceiling marked.",
    "force_speed": "The valve's force–speed curve with the power point.",
}

#: The nonlinear check's figure (``solve --simulate``).
SIMULATION = "simulation"


def report_figure_names() -> list[str]:
    """Every figure a solve's report may draw (for the results folder's check before any work)."""
    return [*CAPTIONS, plant_section.FIGURE, tolerance_section.FIGURE, SIMULATION, *duty_section.FIGURES]


def report_figures(review) -> list[str]:
    """The figures the report of ``review`` draws, in the order they are drawn: none for a task no design
    meets; the front's when it has points, the window's when there is one, the section 3 figures, then the
    completed plant's, the tolerances', the duty cycle's and the nonlinear check's where the review has them."""
    s = review.solution
    if s.status != "optimal":
        return []
    names = []
    for name in CAPTIONS:
        if name == "pareto" and (review.front is None or not review.front.points):
            continue
        if name == "spring_window" and review.window is None:
            continue
        names.append(name)
    if getattr(review, "plant", None) is not None:  # issue 13
        names.append(plant_section.FIGURE)
    if getattr(s, "robust", None) is not None:  # issue 14
        names.append(tolerance_section.FIGURE)
    if getattr(review, "duty", None) is not None:  # issue 15
        names += list(duty_section.FIGURES)
    if review.simulation is not None:
        names.append(SIMULATION)
    return names
