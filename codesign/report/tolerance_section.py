"""The report's "Tolerances" section (issue 14): shown, never computed here.

It reads :class:`codesign.robust.RobustReport` (``solution.robust``): per
requirement the worst-case margin over the tolerance box and the scenario that
attains it, for the robust design and the nominal-optimal design side by side;
both yields with their sample count and confidence interval; the price of
robustness (what each weighted margin gave up against the nominal optimum on
the nominal plant); and a figure of the margins' spread over the box.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["CAPTION", "FIGURE", "FRONT_WORDS", "add_section", "spread_figure"]

FIGURE = "tolerance_spread"
CAPTION = ("Margins over the tolerance box (uniform samples of the actuators that can be built), robust design "
           "against the nominal-optimal one: a box spans the middle half, whiskers the 1st–99th percentiles; "
           "left of the dashed line a requirement fails.")

#: Section 4's note on a toleranced task's front (:mod:`codesign.robust_front`).
FRONT_WORDS = ("With tolerances this is a front of worst-case metrics: each point is solved with every "
               "requirement and both objectives imposed on the robust design's tolerance scenarios, checked on "
               "every vertex of the box and uniform interior samples (scenarios added and the front re-solved "
               "where a point fell short), and placed at its objectives' worst over the box.")


def spread_figure(robust):
    """Horizontal box plots of each requirement's margin (log scale) over the sampled box."""
    # the report's matplotlib set-up (backend, fonts, reproducible SVG): here only
    from .figures import plt

    names = list(robust.design.worst)
    fig, ax = plt.subplots(figsize=(6.4, 0.45 * len(names) + 1.4))
    y = np.arange(len(names))
    sets = [("robust design", robust.design, -0.18, "tab:blue")]
    if robust.nominal is not None:
        sets.append(("nominal-optimal design", robust.nominal, 0.18, "tab:orange"))
    for label, check, dy, color in sets:
        data = [np.clip(check.spread[:, j], 1e-3, None) for j in range(len(names))]
        ax.boxplot(data, positions=y + dy, orientation="horizontal", widths=0.3, whis=(1, 99), showfliers=False,
                   patch_artist=True, boxprops={"facecolor": color, "alpha": 0.5}, medianprops={"color": color},
                   manage_ticks=False)
        ax.plot([], [], color=color, lw=6, alpha=0.5, label=label)
    ax.axvline(1.0, color="k", ls="--", lw=0.8)
    ax.set_xscale("log")
    ax.set_yticks(y)
    ax.set_yticklabels(names)
    ax.set_xlabel("margin (≥ 1: met)")
    ax.set_title("Margins over the tolerance box")
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    return fig


def _scenario(s) -> str:
    from ..robust import format_scenario

    return format_scenario(s)


def add_section(doc, review, available, number: int) -> int:
    """Append the section when the solution was designed for tolerances; returns the next section number."""
    rob = getattr(review.solution, "robust", None)
    if rob is None:
        return number
    blocks = doc.section(f"{number}. Tolerances")
    problem = review.solution.problem
    tol = ", ".join(f"{t.name} {t.text}" for t in problem.tolerances)
    how = ("every requirement at every point of the box (worst case)" if rob.method == "worst_case" else
           f"a yield of at least {problem.robust.target:.3g}")
    if rob.program is not None:
        p = rob.program
        found = (f"imposed on {p.samples} actuators sampled uniformly in the box (the scenario approach: with "
                 f"{p.dimension} decision variables, the yield is at least {1 - p.epsilon:.4g} with confidence "
                 f"{p.confidence:.0%} over the draw; {rob.scenarios} of them active, the rest checked)")
    else:
        found = f"imposed on {rob.scenarios} scenarios found by cutting planes"
    blocks.append(("p", (f"Tolerances: {tol}; the controller's gains K, K_i are exact. Designed for {how}, "
                        f"{found}, and checked on every vertex and {rob.design.samples} fresh interior samples.")))
    rows = []
    for name, (m, s) in rob.design.worst.items():
        nom = f"{rob.nominal.worst[name][0]:.3f}" if rob.nominal is not None else "—"
        at = rob.plant_nominal.get(name)
        rows.append([name, f"{m:.3f}", "—" if at is None else f"{at:.3f}", nom, _scenario(s)])
    blocks.append(("table", ["requirement", "worst margin (design)", "margin on the nominal plant (design)",
                             "worst margin (nominal-optimal)", "worst scenario (design)"], rows))
    lo, hi = rob.design.interval
    text = (f"Yield (fraction of sampled actuators meeting every requirement): design {rob.design.yield_:.1%} "
            f"(95 % Clopper–Pearson interval {lo:.1%}–{hi:.1%}, {rob.design.samples} samples)")
    if rob.nominal is not None:
        nlo, nhi = rob.nominal.interval
        text += f"; nominal-optimal design {rob.nominal.yield_:.1%} ({nlo:.1%}–{nhi:.1%})"
    blocks.append(("p", text + "."))
    if rob.nominal_margins:
        rows = []
        for name, w in problem.weights:
            nominal = rob.nominal_margins.get(name)
            worst = rob.design.worst[name][0]
            if nominal and worst > 0:
                rows.append([name, f"{nominal:.3f}", f"{worst:.3f}", f"{math.log(nominal / worst) / w:.3g}"])
        blocks.append(("p", ("Price of robustness: each weighted margin of the nominal optimum on the nominal plant "
                            "against the robust design's worst case over the box (the last column is the "
                            "weighted log-margin given up):")))
        blocks.append(("table", ["requirement", "nominal optimum, nominal plant", "robust design, worst case",
                                 "ln(margin)/weight given up"], rows))
    if FIGURE in available:
        blocks.append(("figure", FIGURE, CAPTION))
    return number + 1
