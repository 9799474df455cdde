"""The report's figures, drawn with matplotlib from a :class:`codesign.review.Review`.

Draws only: every number comes from the review.  Each figure is returned as a
matplotlib Figure; :func:`render` (:mod:`codesign.report.canvas`) turns it into
SVG text (for the HTML, fonts as paths, no external references) and PNG bytes,
each drawn once.
"""

from __future__ import annotations

import contextlib
import math

import matplotlib

matplotlib.use("Agg")  # files only, never a window (for any pyplot a section imports itself)
import matplotlib.artist  # noqa: E402
import numpy as np  # noqa: E402

# objective -> (axis label, SI -> display factor, matching requirement): in the matplotlib-free module that
# takes the front figure's numbers (the figure's child process is sent those alone).
from .captions import CAPTIONS as _CAPTIONS  # noqa: E402
from .painter import AXES as _AXES  # noqa: E402


@contextlib.contextmanager
def _property_lists_not_written():
    """matplotlib's imports without the property lists of its docstrings (a quarter of their time).

    Each Artist subclass matplotlib defines writes the docstring of its ``set()``, and some
    functions theirs, from :func:`matplotlib.artist.kwdoc`: an inspection of every setter's
    docstring, 0.06–0.08 s of CPU per command that draws, for ``help()`` text codesign never
    shows.  While matplotlib's modules are first imported here, ``kwdoc`` returns a pointer
    instead (what ``python -OO`` would leave is less); the signatures of ``set()``, and
    everything drawn, are matplotlib's own.  Restored at once: ``kwdoc`` itself, and a class
    defined later, are as matplotlib has them.
    """
    real = getattr(matplotlib.artist, "kwdoc", None)
    if real is None:  # another matplotlib: nothing to leave out
        yield
        return

    def pointer(artist):
        return "    (the property list is not written in codesign's process: see matplotlib.artist.kwdoc)"

    matplotlib.artist.kwdoc = pointer
    try:
        yield
    finally:
        matplotlib.artist.kwdoc = real


with _property_lists_not_written():
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from .canvas import render  # (each format drawn once, cropped to its ink)


class _Figures:
    """The pyplot calls the report makes, without pyplot (0.3–0.5 s of import, and its figure manager).

    Figures are plain :class:`matplotlib.figure.Figure` objects on an Agg canvas:
    files only, never a window, nothing kept alive by a global registry.
    """

    rcParams = matplotlib.rcParams

    @staticmethod
    def subplots(nrows: int = 1, ncols: int = 1, *, figsize=None, **kwargs):
        fig = Figure(figsize=figsize)
        FigureCanvasAgg(fig)
        return fig, fig.subplots(nrows, ncols, **kwargs)

    @staticmethod
    def close(fig) -> None:
        """Nothing to release: no figure manager holds the figure."""


#: ``plt.subplots`` and ``plt.close`` for the report's figures (the sections import it from here).
plt = _Figures()

__all__ = ["front_figure", "front_axes", "draw_front", "FRONT_SIZE", "window_figure", "bode_figure",
           "force_speed_figure", "simulation_figure", "sweep_figure", "render", "FIGURES"]

# A fixed salt and no date: the same results draw the same bytes, so reports can be diffed.
plt.rcParams.update({"svg.fonttype": "path", "svg.hashsalt": "codesign", "font.size": 9, "axes.grid": True,
                     "grid.alpha": 0.3, "figure.dpi": 110})

_FORBIDDEN = dict(alpha=0.14, lw=0)
#: One colour per forbidden region (colour-blind safe pairs), so two shaded regions never read as one.
_REGION_COLOURS = ("#7b3294", "#d95f02", "#1b9e77", "#e7298a")


def _plain_ticks(ax):
    """Log axes labelled 20, 30, 50 rather than 2×10¹."""
    from matplotlib.ticker import FuncFormatter, LogLocator

    fmt = FuncFormatter(lambda v, _: f"{v:g}")
    for axis in (ax.xaxis, ax.yaxis):
        axis.set_major_formatter(fmt)
        axis.set_minor_locator(LogLocator(subs=(2.0, 3.0, 5.0)))
        axis.set_minor_formatter(fmt)


def _shade(ax, axis: str, requirement, factor: float, colour: str = _REGION_COLOURS[0]):
    """Shade the side of a requirement's bound that the requirement forbids, in its own colour."""
    if requirement is None:
        return
    bound = requirement.required * factor
    lo, hi = ax.get_xlim() if axis == "x" else ax.get_ylim()
    span = (lo, bound) if requirement.sense == "min" else (bound, hi)
    label = f"forbidden by {requirement.name}"
    if axis == "x":
        ax.axvspan(*span, color=colour, **_FORBIDDEN, label=label)
        ax.set_xlim(lo, hi)
    else:
        ax.axhspan(*span, color=colour, **_FORBIDDEN, label=label)
        ax.set_ylim(lo, hi)


def front_figure(front, problem, recommended=None, baseline=None, context=None):
    """The front in log–log, recommendation and baseline marked, forbidden regions shaded.

    ``context``, when given, is a second front drawn faintly: the front of the
    requirements alone, beside a front held at the recommendation's margins.
    The numbers are taken by :func:`codesign.report.painter.front_plot` and drawn by
    :func:`draw_front` (which the figure's child process runs alone).
    """
    from .painter import front_plot

    return draw_front(front_plot(front, problem, recommended, baseline, context))


_MARK_STYLES = {"recommended": dict(marker="*", ms=14, color="#2ca02c"),
                "baseline": dict(marker="s", ms=8, color="#ff7f0e")}


#: The front figure's size (inches).
FRONT_SIZE = (6.2, 4.4)


def front_axes():
    """The front figure's empty canvas and axes (``plt.subplots``), which :func:`draw_front` fills:
    made ahead by the figure's child process, while it waits for the numbers."""
    return plt.subplots(figsize=FRONT_SIZE)


def draw_front(plot, axes=None):
    """The figure of a :class:`codesign.report.painter.FrontPlot` (see :func:`front_figure`), on
    ``axes`` (``(fig, ax)`` from :func:`front_axes`, unused so far) or on new ones."""
    o = plot.objectives
    (xl, xf, _), (yl, yf, _) = _AXES[o[0]], _AXES[o[1]]
    fig, ax = axes if axes is not None else front_axes()
    if plot.context is not None:
        cv = plot.context
        ax.plot(cv[:, 0] * xf, cv[:, 1] * yf, "-", lw=1.0, color="0.6",
                label="front with every requirement just met")
    vals = plot.values
    if len(o) == 3:
        zl, zf, _ = _AXES[o[2]]
        sc = ax.scatter(vals[:, 0] * xf, vals[:, 1] * yf, c=vals[:, 2] * zf, cmap="viridis", s=18,
                        label="Pareto points")
        fig.colorbar(sc, ax=ax, label=zl)
    else:
        label = ("Pareto front" if not plot.held else
                 f"front at the recommended margin of {', '.join(plot.held)}")
        ax.plot(vals[:, 0] * xf, vals[:, 1] * yf, "o-", ms=3, lw=1.2, color="#1f77b4", label=label)
    for label, (x, y) in plot.marks:
        ax.plot(x * xf, y * yf, ls="none", label=label, mec="k", **_MARK_STYLES[label])
    ax.set_xscale("log")
    ax.set_yscale("log")
    _plain_ticks(ax)
    ax.margins(0.15)
    ax.autoscale_view()
    _shade(ax, "x", plot.bounds[0], xf, _REGION_COLOURS[0])
    _shade(ax, "y", plot.bounds[1], yf, _REGION_COLOURS[1])
    ax.set_xlabel(xl)
    ax.set_ylabel(yl)
    slope = f", slope {plot.slope:.3f} in log–log" if plot.slope is not None else ""
    ax.set_title(f"Pareto front ({len(vals)} points{slope})")
    ax.legend(loc="best", fontsize=8)
    return fig


def _names(names) -> str:
    names = list(names)
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]


def window_figure(review):
    """The spring-rate axis: the window (every requirement, the other parameters free), what ends it on
    each side, the recommended and the baseline spring."""
    w = review.window
    fig, ax = plt.subplots(figsize=(6.2, 3.4))
    # The axes 2 in tall as before, with room below on the canvas for the x label and the legend (beyond the
    # canvas, the PNG could not draw them; the saved figure is cropped to what is drawn).
    fig.subplots_adjust(bottom=0.32, top=0.91)
    marks = [w.chosen, w.lower, w.upper] + ([review.baseline.design.spring_rate] if review.baseline else [])
    # Room on each side for its region and its label: a factor 6 beyond each end.
    lo = min(marks) / 6.0
    hi = max(marks) * 6.0
    ax.set_xscale("log")
    ax.set_xlim(lo, hi)
    ax.set_ylim(0, 1)
    ax.set_yticks([])
    for side, (a, b), colour in (("lower", (lo, w.lower), _REGION_COLOURS[0]),
                                 ("upper", (w.upper, hi), _REGION_COLOURS[1])):
        if b <= a:
            continue
        ax.axvspan(a, b, color=colour, alpha=0.15, lw=0)
        ax.axvline(w.lower if side == "lower" else w.upper, color=colour, lw=1.4)
        why = "\nand ".join(w.binding[side]) or "the requirements"
        # The label sits inside its own region, centred in log space, clear of the end line.
        ax.text(math.sqrt(a * b), 0.9, f"forbidden:\nno design meets\n{why}", fontsize=7, ha="center",
                va="top", color=colour)
    for x, ha in ((w.lower, "left"), (w.upper, "right")):
        ax.text(x, 0.06, f" {x / 1e3:.4g} kN/m ", fontsize=7, ha=ha, va="bottom")
    ax.plot([w.chosen], [0.42], marker="*", ms=15, color="#2ca02c", mec="k", ls="none",
            label=f"recommended {w.chosen / 1e3:.4g} kN/m")
    if review.baseline is not None:
        k = review.baseline.design.spring_rate
        met = "meets every requirement" if review.baseline.feasible else "fails a requirement"
        ax.plot([k], [0.28], marker="s", ms=8, color="#ff7f0e", mec="k", ls="none",
                label=f"baseline {k / 1e3:.4g} kN/m ({met})")
    ax.set_xlabel("spring rate k_s (N/m)")
    ax.set_title(f"Spring window: {w.lower / 1e3:.4g} … {w.upper / 1e3:.4g} kN/m "
                 "(every requirement met by some design)")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.32), ncol=2, fontsize=7, frameon=False)
    return fig


def _box(ax, x0, x1, y0, y1, colour, label):
    """A forbidden box on log–log or semilog axes, labelled inside its corner on a white ground."""
    from matplotlib.patches import Rectangle

    ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, color=colour, **_FORBIDDEN, label=label))


def bode_figure(review, which: str):
    """The force response (``which="T"``, eq 13, the paper's Fig 4) or the impedance (``"Z"``, eq 14,
    Fig 5 times k_s) of baseline and recommendation against frequency in Hz, with each requirement's
    frequency marked and its forbidden region shaded in its own colour."""
    problem = review.solution.problem
    springs = {"recommended": review.solution.analysis.design.spring_rate,
               "baseline": review.baseline.design.spring_rate if review.baseline is not None else None}
    fig, (mag, ph) = plt.subplots(2, 1, figsize=(6.2, 5.2), sharex=True)
    hz = 1 / (2 * math.pi)
    f_all = []
    for label, style in (("baseline", dict(color="#ff7f0e", ls="--")), ("recommended", dict(color="#2ca02c"))):
        r = review.responses.get(label)
        if r is None:
            continue
        f = r.Omega * r.omega_o * hz
        f_all += [f[0], f[-1]]
        if which == "T":
            y, deg = r.T_db, r.T_deg
        else:  # |Z| in kN/m: eq 14 is F_l/(k_s x_l)
            y, deg = springs[label] * 10 ** (r.Z_db / 20) / 1e3, r.Z_deg
        plot = mag.semilogx if which == "T" else mag.loglog
        plot(f, y, label=f"{label} (ω_o = {r.omega_o * hz:.4g} Hz)", **style)
        ph.semilogx(f, deg, **style)
    f_lo, f_hi = min(f_all), max(f_all)
    mag.set_xlim(f_lo, f_hi)
    y_lo, y_hi = mag.get_ylim()
    if which == "T":
        y_lo = max(y_lo, -40.0)  # the roll-off far above the band says nothing a review needs
    marks = []  # (frequency Hz, text)
    colours = iter(_REGION_COLOURS)
    if which == "T":
        mag.axhline(-3.0, color="0.5", lw=0.8, ls=":")
        if (bw := problem.requirement("force_bandwidth")) is not None:
            _box(mag, f_lo, bw.required * hz, y_lo, -3.0, next(colours), f"forbidden by force_bandwidth "
                                                                         f"(below −3 dB under {bw.required * hz:.4g} Hz)")
            marks.append((bw.required * hz, "force_bandwidth"))
        if (pk := problem.requirement("resonance_peak")) is not None:
            y_hi = max(y_hi, pk.required + 6.0)
            _box(mag, f_lo, f_hi, pk.required, y_hi, next(colours),
                 f"forbidden by resonance_peak (above {pk.required:.3g} dB)")
        mag.set_ylabel("|F_l/F_d| (dB)")
        mag.set_title("Fixed-load force response F_l/F_d (eq 13, the paper's Fig 4)")
    else:
        if (imp := problem.requirement("impedance")) is not None:
            top = max(y_hi, imp.required / 1e3 * 3.0)
            band = imp.band * hz if imp.band is not None else f_hi
            _box(mag, f_lo, band, imp.required / 1e3, top, next(colours),
                 f"forbidden by impedance (above {imp.required / 1e3:.4g} kN/m up to {band:.4g} Hz)")
            marks.append((band, "impedance band"))
            y_hi = top
        mag.set_ylabel("|F_l/x_l| (kN/m)")
        mag.set_title("Free-load impedance F_l/x_l (eq 14 × k_s, the paper's Fig 5)")
    if (lf := problem.requirement("large_force_bandwidth")) is not None:
        marks.append((lf.required * hz, "ω_o floor"))
    mag.set_ylim(y_lo, y_hi)
    for k, (f, text) in enumerate(sorted(marks)):
        for ax in (mag, ph):
            ax.axvline(f, color="0.25", lw=0.8, ls="-.")
        # Labels at the phase plot's bottom edge, staggered, on a white ground: the phase is near 0°
        # there at these frequencies (below the roll-off), so the text stays clear of the curves.
        ph.annotate(f"{text} {f:.4g} Hz", (f, 0.0), xycoords=("data", "axes fraction"), xytext=(3, 4 + 11 * k),
                    textcoords="offset points", fontsize=7, ha="left", va="bottom",
                    bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.85))
    ph.set_ylabel("phase (deg)")
    ph.set_xlabel("frequency (Hz)")
    # The legend below the axes: inside, it would hide a curve or a forbidden region.
    handles, labels = mag.get_legend_handles_labels()
    # Fixed margins, not tight_layout: its extra draw was the most expensive step of the report.
    fig.subplots_adjust(left=0.12, right=0.97, top=0.94, bottom=0.2, hspace=0.12)
    fig.legend(handles, labels, loc="lower center", ncol=2, fontsize=7, frameon=False)
    return fig


def force_speed_figure(review):
    """Eq 7's force–speed curve with the force, speed and power requirements."""
    problem = review.solution.problem
    fig, ax = plt.subplots(figsize=(6.2, 3.8))
    for label, style in (("baseline", dict(color="#ff7f0e", ls="--")), ("recommended", dict(color="#2ca02c"))):
        c = review.force_speed.get(label)
        if c is not None:
            ax.plot(c.force, c.speed, label=f"{label} (eq 7)", **style)
            ax.plot([c.max_power_force], [c.max_power_speed], "o", color=style["color"], ms=4)
            ax.annotate("max F·v", (c.max_power_force, c.max_power_speed), textcoords="offset points",
                        xytext=(4, 4), fontsize=7, color=style["color"])
    force, speed, power = (problem.requirement(n) for n in ("force", "speed", "power"))
    if power is not None:
        ax.plot([power.point_force], [power.required], marker="D", color="k", ls="none",
                label=f"power point {power.point_force * power.required:.4g} W")
    if force is not None:
        ax.axvline(force.required, color="0.4", ls=":", lw=1, label="required force")
    if speed is not None:
        ax.axhline(speed.required, color="0.4", ls="-.", lw=1, label="required speed")
    ax.set_xlabel("force (N)")
    ax.set_ylabel("speed (m/s)")
    ax.set_xlim(left=0)
    ax.set_ylim(bottom=0)
    ax.set_title("Valve and piston: force–speed envelope (square-root orifice)")
    ax.legend(fontsize=8)
    return fig


def simulation_figure(sim):
    """The nonlinear check: small signal vs eq 5, large force vs eq 10 and the slew limit,
    steps at 10 % and 80 % of stall, backdriving vs eq 6."""
    from ..simulate import Actuator, linear_T, linear_Z

    act = Actuator.of(sim.design)
    fig, axes = plt.subplots(2, 2, figsize=(7.6, 6.0))
    hz = 1 / (2 * math.pi)
    w = np.geomspace(sim.small_signal.frequency.min() / 2, sim.small_signal.frequency.max() * 2, 300)
    ax = axes[0, 0]
    ax.semilogx(w * hz, 20 * np.log10(np.abs(linear_T(act, w))), color="0.3", label="eq 5 (linear)")
    ax.semilogx(sim.small_signal.frequency * hz, 20 * np.log10(sim.small_signal.gain), "o", color="#2ca02c",
                label=f"simulated, {sim.small_signal.amplitude:.3g} N")
    ax.set_title("small-signal force response")
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("|F_l/F_d| (dB)")
    ax.legend(fontsize=7)
    ax = axes[0, 1]
    lf = sim.large_force
    wl = np.geomspace(lf.frequency.min() / 2, lf.frequency.max() * 2, 300)
    ax.loglog(wl * hz, act.stall / np.abs(1 + 1j * wl / act.omega_o), color="0.3", label="eq 10 (first order)")
    ax.loglog(wl * hz, np.minimum(act.omega_o * act.stall / wl, act.stall * 3), ":", color="#d62728",
              label="slew limit ω_o P_s A/ω")
    ax.loglog(lf.frequency * hz, lf.amplitude, "o-", color="#2ca02c", ms=4,
              label=f"simulated, ≤ {100 * lf.distortion:.0f} % distortion")
    ax.set_ylim(act.stall / 40, act.stall * 2)
    ax.set_title("largest force amplitude tracked")
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("amplitude (N)")
    ax.legend(fontsize=7)
    ax = axes[1, 0]
    for k, level in enumerate(sim.step.level):
        ax.plot(sim.step.t * 1e3, sim.step.F_l[k] / sim.step.force[k], label=f"{100 * level:.0f} % of stall")
    ax.axhline(1.0, color="0.5", lw=0.8)
    ax.set_title("force steps (normalised)")
    ax.set_xlabel("time (ms)")
    ax.set_ylabel("F_l / F_d")
    ax.legend(fontsize=7)
    ax = axes[1, 1]
    bd = sim.backdrive
    wb = np.geomspace(bd.frequency.min() / 2, bd.frequency.max() * 2, 300)
    ax.loglog(wb * hz, np.abs(linear_Z(act, wb)) / 1e3, color="0.3", label="eq 6 (linear)")
    ax.loglog(bd.frequency * hz, bd.stiffness / 1e3, "o", color="#2ca02c", label="simulated, imposed motion")
    ax.set_title("backdriven at zero command")
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("|F_l/x_l| (kN/m)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def sweep_figure(rows, axes):
    """Recommended spring rate and the weighted log-margins against the varied values;
    a heat map of the spring rate for two varied values."""
    ok = [r for r in rows if r["status"] == "optimal"]
    if len(axes) == 1:
        a = axes[0]
        fig, (top, bottom) = plt.subplots(2, 1, figsize=(6.2, 5.4), sharex=True)
        x = np.array([r[a.path] for r in ok])
        top.set_xscale("log")
        top.set_yscale("log")
        bottom.set_xscale("log")
        # The span of every point, feasible or not (a line alone would give identical limits).
        top.set_xlim(min(a.values) / 1.15, max(a.values) * 1.15)
        if ok:
            top.plot(x, [r["spring_rate"] / 1e3 for r in ok], "o-", color="#2ca02c")
        else:
            top.text(0.5, 0.5, "no feasible point", transform=top.transAxes, ha="center", va="center")
        # An infeasible point has no spring rate to plot: a dotted line at its value, on both panels.
        bad = [r[a.path] for r in rows if r["status"] != "optimal"]
        for k, xb in enumerate(bad):
            for panel in (top, bottom):
                panel.axvline(xb, color="#d62728", ls=":", lw=1.2,
                              label="infeasible (see sweep.md)" if k == 0 and panel is top else None)
        if bad:
            top.legend(fontsize=8)
        top.set_ylabel("recommended spring rate (kN/m)")
        names = sorted({n for r in ok for n in r["levels"]})
        for n in names:
            bottom.plot(x, [r["levels"].get(n, np.nan) for r in ok], "o-", ms=3, label=n)
        bottom.axhline(0.0, color="0.4", lw=0.8)
        _plain_ticks(top)
        if len(a.values) <= 8:  # a short sweep: a tick at every varied value
            top.set_xticks(list(a.values))
        bottom.xaxis.set_major_formatter(top.xaxis.get_major_formatter())
        bottom.set_ylabel("ln(margin)/weight")
        bottom.set_xlabel(a.path + " (SI)")
        if names:
            bottom.legend(fontsize=7)
        top.set_title("Sweep: the recommendation against " + a.path)
        return fig
    a, b = axes[0], axes[1]
    fig, ax = plt.subplots(figsize=(6.2, 4.8))
    xs, ys = np.array(a.values), np.array(b.values)
    z = np.full((len(ys), len(xs)), np.nan)
    for r in rows:
        if r["status"] == "optimal":
            i = int(np.argmin(np.abs(np.log(ys / r[b.path]))))
            j = int(np.argmin(np.abs(np.log(xs / r[a.path]))))
            z[i, j] = r["spring_rate"] / 1e3
    mesh = ax.pcolormesh(xs, ys, np.ma.masked_invalid(z), shading="nearest", cmap="viridis")
    fig.colorbar(mesh, ax=ax, label="recommended spring rate (kN/m)")
    ax.set_facecolor("#dddddd")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(a.path + " (SI)")
    ax.set_ylabel(b.path + " (SI)")
    ax.set_title("Sweep: recommended spring rate (grey: infeasible)")
    return fig


#: name -> (function, caption), in report order (the captions: :data:`codesign.report.captions.CAPTIONS`)
FIGURES = {
    "pareto": (lambda r: front_figure(r.front, r.solution.problem, r.solution.analysis, r.baseline,
                                      r.context_front), _CAPTIONS["pareto"]),
    "spring_window": (window_figure, _CAPTIONS["spring_window"]),
    "bode_force": (lambda r: bode_figure(r, "T"), _CAPTIONS["bode_force"]),
    "bode_impedance": (lambda r: bode_figure(r, "Z"), _CAPTIONS["bode_impedance"]),
    "force_speed": (force_speed_figure, _CAPTIONS["force_speed"]),
}
