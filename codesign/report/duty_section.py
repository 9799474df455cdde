"""The report's "Duty cycle" section and the files of ``simulate --duty-cycle`` (issue 15).

Drawing only: the numbers come from :class:`codesign.duty_review.DutyReview`
(``review.duty``) and :class:`codesign.duty_sim.CycleRun`.  Three figures in
the report — the cycle against time, the valve's four-quadrant envelope with
the cycle's (P_L, Q) path, the energy per cycle against the spring rate — and
the sentence of what the recommended spring saves against the
bandwidth–impedance middle.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

from ..units import format_quantity
from .files import write_atomically, write_json

__all__ = ["CAPTIONS", "FIGURES", "CYCLE_FILES", "add_section", "figures", "saving_sentence", "cycle_figure",
           "envelope_figure", "energy_figure", "run_figure", "write_cycle_run"]

FIGURES = ("duty_cycle", "duty_envelope", "duty_energy")
CAPTIONS = {
    "duty_cycle": "The duty cycle: the force on the load and the load's position against time, as the cycle file "
                  "gives them, and the piston's position x_l + F/k_s with the recommended spring.",
    "duty_envelope": "The valve's four-quadrant envelope in the (load pressure, flow) plane: Q ≤ Q_o √(1 − P_L/P_s) "
                     "extending, −Q ≤ Q_o √(1 + P_L/P_s) retracting; inside it the valve can pass the flow. The "
                     "recommendation's path over the cycle is drawn in it (each sample on the area of its "
                     "direction of motion).",
    "duty_energy": "Energy per cycle from a constant-pressure supply, P_s ∫|Q| dt, against the spring rate, every "
                   "other parameter held at the recommendation (not re-optimised: the flow depends on the spring, "
                   "the piston area and the supply alone); the spring window shaded, the recommendation marked, "
                   "and the bandwidth–impedance middle with its own piston area.",
}
#: The files ``simulate --duty-cycle`` writes.
CYCLE_FILES = ("duty_cycle.json", "duty_cycle.csv", "duty_cycle.png")


#: Each report figure's subplot margins, as ``tight_layout`` finds them for the hopping leg: fixed, because
#: its layout pass cost as much as drawing the figure.  A wider label (a larger force, say) goes past
#: the canvas edge; the saved figure is cropped to what is drawn (:mod:`codesign.report.canvas`), so it
#: is kept, not cut.
_MARGINS = {"duty_cycle": {"left": 0.11642, "right": 0.97891, "bottom": 0.12337, "top": 0.92352, "hspace": 0.11004},
            "duty_envelope": {"left": 0.11509, "right": 0.9775, "bottom": 0.12337, "top": 0.92352},
            "duty_energy": {"left": 0.10016, "right": 0.97891, "bottom": 0.1357, "top": 0.91587}}


def _kn(k):
    return f"{k / 1e3:.4g} kN/m"


def cycle_figure(d):
    """Force, and load and piston positions, against time."""
    # the report's matplotlib set-up: imported where a figure is drawn
    from .figures import plt

    fig, (f_ax, x_ax) = plt.subplots(2, 1, figsize=(6.4, 4.4), sharex=True)
    t = 1e3 * d.time
    f_ax.plot(t, d.force, color="tab:blue")
    f_ax.set_ylabel("force on the load (N)")
    f_ax.set_title("The duty cycle")
    x_ax.plot(t, 1e3 * d.position, color="tab:green", label="load x_l (cycle file)")
    x_ax.plot(t, 1e3 * d.piston_position, color="tab:orange", ls="--",
              label=f"piston x_l + F/k_s, k_s = {_kn(d.recommended['spring_rate'])}")
    x_ax.set_ylabel("position (mm)")
    x_ax.set_xlabel("time (ms)")
    x_ax.legend(fontsize=8)
    fig.subplots_adjust(**_MARGINS["duty_cycle"])
    return fig


def envelope_figure(d):
    """The four-quadrant envelope and the cycle's path in it."""
    # the report's matplotlib set-up: imported where a figure is drawn
    from .figures import plt

    fig, ax = plt.subplots(figsize=(6.0, 4.4))
    P, lpm = d.envelope_pressure / 1e6, 6e4
    ax.plot(P, lpm * d.envelope_extend, color="0.3", label="valve envelope (Q_o at the drop left)")
    ax.plot(P, lpm * d.envelope_retract, color="0.3")
    ax.fill_between(P, lpm * d.envelope_retract, lpm * d.envelope_extend, color="0.9")
    ax.plot(d.load_pressure / 1e6, lpm * d.flow, color="tab:red", lw=1.4, label="the cycle's path (recommendation)")
    ax.axhline(0.0, color="k", lw=0.6)
    ax.axvline(0.0, color="k", lw=0.6)
    top = lpm * max(float(d.envelope_extend.max()), float(abs(d.flow).max()))
    for x, y, text in ((0.5, 0.55, "extending,\nload resists"), (-0.5, 0.55, "extending,\nload overruns"),
                       (-0.5, -0.55, "retracting,\nload resists"), (0.5, -0.55, "retracting,\nload overruns")):
        ax.text(x * d.supply_pressure / 1e6, y * top, text, ha="center", va="center", fontsize=7, color="0.35")
    ax.set_xlabel("load pressure P_L = F/A (MPa)")
    ax.set_ylabel("flow Q (L/min)")
    ax.set_title("Valve envelope, four quadrants")
    ax.legend(fontsize=7, loc="lower left")
    fig.subplots_adjust(**_MARGINS["duty_envelope"])
    return fig


def energy_figure(d):
    """Energy per cycle against spring rate; the window, the recommendation and the middle."""
    # the report's matplotlib set-up: imported where a figure is drawn
    from .figures import _plain_ticks, plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    ax.loglog(d.spring_rates / 1e3, d.energies, color="tab:blue", label="other parameters at the recommendation")
    if d.window is not None:
        lo, hi = d.window
        ax.axvspan(lo / 1e3, hi / 1e3, color="tab:green", alpha=0.12, label="spring window")
    rec = d.recommended
    ax.plot(rec["spring_rate"] / 1e3, rec["energy"], "o", color="tab:red", ms=7,
            label=f"recommendation {_kn(rec['spring_rate'])}")
    if d.middle is not None:
        m = d.middle
        ax.plot(m["spring_rate"] / 1e3, m["energy"], "s", color="0.2", ms=6,
                label=f"bandwidth–impedance middle {_kn(m['spring_rate'])} (its own area)")
    ax.set_xlabel("spring rate (kN/m)")
    ax.set_ylabel("energy per cycle (J)")
    ax.set_title("Energy per cycle against spring rate")
    _plain_ticks(ax)
    ax.legend(fontsize=7, loc="upper center")
    fig.subplots_adjust(**_MARGINS["duty_energy"])
    return fig


def figures(d) -> dict:
    """Name → matplotlib figure of the section."""
    return {"duty_cycle": cycle_figure(d), "duty_envelope": envelope_figure(d), "duty_energy": energy_figure(d)}


def saving_sentence(d) -> str:
    """"A spring of X kN/m cuts the cycle's energy by Y % against the bandwidth–impedance middle, at Z % of its
    impedance margin", or why it cannot be said."""
    rec = d.recommended
    if d.middle is None:
        return (f"The recommended spring of {_kn(rec['spring_rate'])} burns {rec['energy']:.4g} J per cycle; there "
                f"is no bandwidth–impedance middle to compare with ({d.middle_note}).")
    m = d.middle
    if abs(m["spring_rate"] - rec["spring_rate"]) <= 1e-6 * rec["spring_rate"] and abs(
            m["energy"] - rec["energy"]) <= 1e-6 * rec["energy"]:
        return (f"The recommendation is the bandwidth–impedance middle itself (spring {_kn(rec['spring_rate'])}, "
                f"{rec['energy']:.4g} J per cycle): this task does not weigh the cycle's energy.")
    cut = 100.0 * d.energy_cut
    verb = "cuts" if cut >= 0 else "raises"
    return (f"A spring of {_kn(rec['spring_rate'])} {verb} the cycle's energy by {abs(cut):.3g} % against the "
            f"bandwidth–impedance middle, at {100.0 * d.impedance_share:.3g} % of its impedance margin"
            f"{' — more impedance margin than the middle, not less' if d.impedance_share > 1.0 else ''} "
            f"({rec['energy']:.4g} J against {m['energy']:.4g} J per cycle; impedance margin "
            f"×{rec['impedance_margin']:.4g} against ×{m['impedance_margin']:.4g}; the middle's spring "
            f"{_kn(m['spring_rate'])}, its piston area {format_quantity(m['piston_area'], 'area')}).")


def add_section(doc, review, available, number: int) -> int:
    """Append the section when the task has a duty cycle; returns the next section number."""
    d = getattr(review, "duty", None)
    if d is None:
        return number
    blocks = doc.section(f"{number}. Duty cycle")
    cycle = review.solution.problem.duty_cycle
    m = review.solution.analysis.metrics
    blocks.append(("p", f"The task's own trajectory, `{cycle.source}`: {d.time.size - (1 if cycle.periodic else 0)} "
                        f"samples over {1e3 * cycle.duration:.4g} ms"
                        f"{', one period of a periodic motion' if cycle.periodic else ', not periodic'}. With the "
                        f"spring in series the piston moves at ẋ_p = ẋ_l + Ḟ/k_s, so a spring matched to a bouncing "
                        f"load lets it stand nearly still while the load moves; every litre through the valve costs "
                        f"P_s of energy from a constant-pressure supply."))
    blocks.append(("p", saving_sentence(d) + " The bandwidth–impedance middle is the design this report would "
                        "recommend for the paper's trade alone: the same task with the duty cycle left out, the "
                        "leximin balancing large_force_bandwidth against impedance (the recommended point of the "
                        "bandwidth–impedance front); both designs' energies are taken on the whole cycle, and the "
                        "impedance share is the recommendation's impedance margin over the middle's."))
    blocks.append(("table", ["duty metric", "recommended"], [
        ["energy per cycle", f"{m['duty_energy_per_cycle']:.4g} J"],
        ["mean power", f"{m['duty_mean_power']:.4g} W"],
        ["peak flow", format_quantity(m["duty_peak_flow"], "flow")],
        ["flow margin (valve envelope over the cycle's flow, worst sample)", f"{m['duty_flow_margin']:.4g}"],
        ["tracking error (of the peak force)", f"{100 * m['duty_tracking_error']:.3g} %"],
        ["spring travel", format_quantity(m["duty_spring_travel"], "length")],
    ]))
    for name in FIGURES:
        if name in available:
            blocks.append(("figure", name, CAPTIONS[name]))
    return number + 1


# ---------------------------------------------------------------------------
# simulate --duty-cycle
# ---------------------------------------------------------------------------


def run_figure(run):
    """The nonlinear run through the cycle: force commanded and achieved, flow, load and piston positions."""
    # the report's matplotlib set-up: imported where a figure is drawn
    from .figures import plt

    fig, (f_ax, q_ax, x_ax) = plt.subplots(3, 1, figsize=(6.4, 6.4), sharex=True)
    t = 1e3 * run.time
    f_ax.plot(t, run.force_command, color="0.3", label="commanded (the cycle's force)")
    f_ax.plot(t, run.force, color="tab:red", ls="--", label="achieved (nonlinear)")
    f_ax.set_ylabel("force (N)")
    f_ax.set_title(f"Nonlinear run through the duty cycle (last of {run.periods} periods)")
    f_ax.legend(fontsize=7)
    q_ax.plot(t, 6e4 * run.flow, color="tab:blue")
    q_ax.axhline(0.0, color="k", lw=0.6)
    q_ax.set_ylabel("valve flow (L/min)")
    x_ax.plot(t, 1e3 * run.load_position, color="tab:green", label="load (imposed)")
    x_ax.plot(t, 1e3 * run.piston_position, color="tab:orange", ls="--", label="piston")
    x_ax.set_ylabel("position (mm)")
    x_ax.set_xlabel("time from the period's start (ms)")
    x_ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def write_cycle_run(run, problem_name: str, out_dir) -> Path:
    """Write :data:`CYCLE_FILES` of a ``simulate --duty-cycle`` run into ``out_dir`` (kept beside other results).

    ``duty_cycle.json``: the nonlinear figures and the linear prediction;
    ``duty_cycle.csv``: the time series (SI); ``duty_cycle.png``: :func:`run_figure`.
    """
    from .figures import render

    png = render(run_figure(run), svg=False)[1]

    def fill(tmp: Path) -> None:
        write_json(tmp / "duty_cycle.json", {"problem": problem_name, "duty_cycle": run.to_json()})
        buf = io.StringIO()
        writer = csv.writer(buf, lineterminator="\n")
        writer.writerow(["time [s]", "force_command [N]", "force [N]", "flow [m^3/s]", "load_position [m]",
                         "piston_position [m]"])
        for row in zip(run.time, run.force_command, run.force, run.flow, run.load_position, run.piston_position):
            writer.writerow([f"{v:.10g}" for v in row])
        (tmp / "duty_cycle.csv").write_text(buf.getvalue(), encoding="utf-8")
        (tmp / "duty_cycle.png").write_bytes(png)

    return write_atomically(out_dir, fill, merge=True)
