"""The report of a nonlinear-spring solve (issue 16): the profile, the margins against
operating force, and the best linear spring's leximin beside the profile's.

Drawing only; the numbers come from :class:`codesign.springs_solve.ProfileSolution`.
"""

from __future__ import annotations

import io
import math

import matplotlib

matplotlib.use("Agg")  # files only, never a window
import matplotlib.pyplot as plt
import numpy as np

__all__ = ["eased_by", "spring_figure_svg", "spring_markdown"]


def eased_by(sol) -> str:
    """One sentence: how much the profile eased the trade against the best linear spring."""
    lin = sol.linear
    if lin is None:
        return "The best linear spring was not solved for comparison."
    mine = min(sol.levels.values()) if sol.levels else None
    if lin["status"] != "optimal":
        closest = lin.get("closest_smallest_log_margin")
        worst = (f" (the closest linear design misses its worst requirement by "
                 f"{100 * (1 - math.exp(closest)):.3g} %)") if closest is not None else ""
        if sol.status == "optimal":
            return (f"No linear spring meets every requirement{worst}; this {sol.analysis.profile.type} profile "
                    f"meets them all, its smallest margin ×{math.exp(mine):.4g}.")
        return f"Neither a linear spring nor this profile meets every requirement{worst}."
    theirs = lin["leximin"][0]
    if sol.status != "optimal":
        return f"The best linear spring meets every requirement (smallest margin ×{math.exp(theirs):.4g}); this profile does not."
    return (f"Smallest weighted margin: ×{math.exp(mine):.4g} with this profile, ×{math.exp(theirs):.4g} with the "
            f"best linear spring ({lin.get('spring_rate', float('nan')) / 1e3:.4g} kN/m): the profile "
            f"{'eases' if mine > theirs else 'does not ease'} the trade by a factor {math.exp(mine - theirs):.4g}.")


def spring_markdown(sol) -> str:
    """``report.md`` of a nonlinear-spring solve."""
    a, prof = sol.analysis, sol.analysis.profile
    lines = [f"# {sol.problem.name}", "", f"Status: **{sol.status}** ({prof.type} spring)", "",
             "## Nonlinear spring", ""]
    if prof.type == "dual_rate":
        lines += ["| soft rate | stiff rate | transition force | k(0) |", "|---|---|---|---|",
                  (f"| {prof.soft_rate / 1e3:.4g} kN/m | {prof.stiff_rate / 1e3:.4g} kN/m | "
                   f"{prof.transition_force:.4g} N | {prof.rate_at_zero / 1e3:.4g} kN/m |"), ""]
    lines += ["| requirement | required | achieved (worst) | margin | at force |", "|---|---|---|---|---|"]
    for n, m in a.margins.items():
        req = sol.problem.requirement(n)
        ach = f"{m.achieved:.4g}" if m.achieved is not None else "—"
        mar = f"{m.margin:.4g}" if m.margin is not None else "—"
        lines.append(f"| {n} | {req.text} | {ach} (SI) | {mar} | {a.worst_force[n]:.4g} N |")
    lines += ["", "### Against the best linear spring", "", eased_by(sol), ""]
    if sol.linear is not None:
        theirs = sol.linear["leximin"]
        theirs = ", ".join(f"{x:.4g}" for x in theirs) if isinstance(theirs, list) else theirs
        mine = ", ".join(f"{x:.4g}" for x in sol.leximin) if sol.status == "optimal" else "infeasible"
        lines += [(f"Leximin (ln margin/weight, smallest first): this profile [{mine}]; best linear spring "
                   f"[{theirs}]."), ""]
    lines += ["![force–deflection, k(F) and margins against operating force](figures/spring.svg)", ""]
    return "\n".join(lines)


def spring_figure_svg(sol) -> str:
    """Force–deflection curve, local stiffness k(F), and each requirement's margin against force."""
    a, prof = sol.analysis, sol.analysis.profile
    F_max = a.values["supply_pressure"] * a.values["piston_area"]
    F = np.linspace(0.0, F_max, 600)
    fig, ax = plt.subplots(1, 3, figsize=(13, 3.8))
    ax[0].plot([1e3 * prof.deflection(f) for f in F], F, color="#1f77b4")
    ax[0].set(xlabel="deflection (mm)", ylabel="force (N)", title="force–deflection")
    ax[1].plot(F, [prof.stiffness(f) / 1e3 for f in F], color="#2ca02c")
    ax[1].set(xlabel="force (N)", ylabel="k(F) (kN/m)", title="local stiffness", yscale="log")
    for n, pairs in a.per_force.items():
        pts = [(f, math.log(m.margin)) for f, m in pairs if m.margin and m.margin > 0]
        if len(pts) > 1:
            ax[2].plot(*zip(*pts), label=n)
        elif pts:
            ax[2].plot(*zip(*pts), "o", label=n)
    ax[2].axhline(0.0, color="k", lw=0.8)
    ax[2].set(xlabel="operating force (N)", ylabel="ln margin", title="margins against operating force")
    ax[2].legend(fontsize=7)
    fig.tight_layout()
    buf = io.StringIO()
    fig.savefig(buf, format="svg", bbox_inches="tight", metadata={"Date": None})
    plt.close(fig)
    return buf.getvalue()
