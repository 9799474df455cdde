"""The solve report's figures drawn in a child process that imports matplotlib while the task is solved.

``codesign solve`` with its report spent 0.5–0.9 s of CPU importing matplotlib and codesign's figure
modules and 0.9–1.5 s drawing 6–8 figures, all in its own process after everything was computed.
:func:`report_painter` forks a child as the command starts (:class:`codesign.report.painter.FigureChild`,
the machinery of the front's figure in ``codesign pareto``): it imports the figure modules while the parent
solves, then waits for the review.  :func:`codesign.report.write_report` hands it the
:class:`codesign.review.Review` (pickled: plain numbers, arrays and codesign's dataclasses) and the names of
the figures to draw (:func:`codesign.report.captions.report_figures`), writes the files that need no figure
meanwhile, and takes back each figure's SVG text (and the front's PNG), drawn by the same functions as in
one process (:func:`draw_figures`), so the same bytes (tests/test_report_painter.py).  With a core free, the
child shares the figures with a grandchild forked after the review came (both have matplotlib imported):
the drawing is then on two cores while the parent waits for it.

The rules are the front painter's (:mod:`codesign.report.painter`): forked only where
:func:`codesign.pareto_ends.worth_forking` (Linux, a core free, ``CODESIGN_FORK``); a drawing that raised
in a child raises :class:`~codesign.report.painter.FigureProcessError` in the results writer, which commits
nothing; a child that died without a word leaves the figures to the parent (the same code on the same
review; a grandchild's to the child); the children ignore Ctrl-C, die with their parent and are ended by
:meth:`ReportPainter.close` on every way out of the command.
"""

from __future__ import annotations

import importlib
import os
import pickle
import traceback

__all__ = ["InProcessReportPainter", "ReportPainter", "draw_figure", "draw_figures", "report_painter",
           "review_bytes", "shares"]

#: Each figure's drawing time relative to the spring window's (CPU, drawn warm, measured on the paper task, the
#: completed plant, the toleranced knee and the hopping leg): only to share the figures evenly between the child
#: and its grandchild.
_COST = {"pareto": 3.0, "spring_window": 1.0, "bode_force": 1.7, "bode_impedance": 1.8, "force_speed": 1.1,
         "open_loop": 1.4, "tolerance_spread": 2.5, "duty_cycle": 1.3, "duty_envelope": 1.2, "duty_energy": 1.1,
         "simulation": 6.5}


def draw_figure(name: str, review):
    """The matplotlib figure ``name`` of the report of ``review``: a name of
    :func:`codesign.report.captions.report_figures` of a :class:`codesign.review.Review`, or of
    :data:`codesign.report.spring_section.FIGURES` of a nonlinear spring's
    :class:`codesign.springs_solve.ProfileSolution`."""
    from . import (
        duty_section,
        figures,
        plant_section,
        spring_section,
        tolerance_section,
    )

    if name in spring_section.FIGURES:  # issue 16: the profile, and the margins against operating force
        return {"spring_profile": spring_section.profile_figure,
                "spring_margins": spring_section.margins_figure}[name](review)
    if name in figures.FIGURES:
        return figures.FIGURES[name][0](review)
    if name == plant_section.FIGURE:  # issue 13: the completed plant's open loop
        return plant_section.open_loop_figure(review)
    if name == tolerance_section.FIGURE:  # issue 14: the margins' spread over the box
        return tolerance_section.spread_figure(review.solution.robust)
    if name in duty_section.FIGURES:  # issue 15: the cycle, the envelope, energy against spring rate
        return {"duty_cycle": duty_section.cycle_figure, "duty_envelope": duty_section.envelope_figure,
                "duty_energy": duty_section.energy_figure}[name](review.duty)
    if name == "simulation":
        return figures.simulation_figure(review.simulation)
    raise KeyError(f"no report figure named {name!r}")


def draw_figures(review, names) -> dict[str, tuple[str, bytes | None]]:
    """Name -> (SVG text, PNG bytes or None) of each figure ``names`` of ``review``'s report, drawn once
    (:func:`codesign.report.canvas.render`): the SVG serves both documents, the front also has a PNG."""
    from .canvas import render

    return {name: render(draw_figure(name, review), png=name == "pareto") for name in names}


def review_bytes(review) -> bytes:
    """``review`` pickled for the figures' child (:func:`pickle.loads` reads it back; its read-only
    mappings as :func:`codesign.parallel_fork.dumps` sends them)."""
    from ..parallel_fork import dumps

    return dumps(review)


def shares(names) -> tuple[list[str], list[str]]:
    """``names`` in two shares of about equal drawing time (the longest first to the lighter share), each
    share in the report's order."""
    loads, out = [0.0, 0.0], ([], [])
    for name in sorted(names, key=lambda n: -_COST.get(n, 1.0)):
        k = 0 if loads[0] <= loads[1] else 1
        loads[k] += _COST.get(name, 1.0)
        out[k].append(name)
    order = {n: i for i, n in enumerate(names)}
    return sorted(out[0], key=order.get), sorted(out[1], key=order.get)


class InProcessReportPainter:
    """The figures drawn in this process (no fork, or asked not to), when :meth:`figures` asks for them."""

    def __init__(self):
        self._job = None

    def start(self, review, names) -> None:
        """Remember what to draw."""
        self._job = (review, list(names))

    def figures(self) -> dict[str, tuple[str, bytes | None]]:
        """The figures :meth:`start` named (see :func:`draw_figures`)."""
        review, names = self._job
        return draw_figures(review, names) if names else {}

    def close(self) -> None:
        """Nothing to end."""

    discard = close


def _ready(preload):
    """In the child, while the parent solves: the figure modules, and the modules the review's classes
    live in that the parent had not imported when it forked (unpickling would import them later)."""
    from . import (  # noqa: F401
        canvas,
        duty_section,
        figures,
        plant_section,
        spring_section,
        tolerance_section,
    )

    for module in preload:
        importlib.import_module(module)


def _answer(_, request):
    data, names, split = request
    review = pickle.loads(data)
    if not split or len(names) < 3:
        return draw_figures(review, names)
    return _drawn_on_two(review, names)


def _drawn_on_two(review, names):
    """The figures drawn by this child and a grandchild forked now, a share each (:func:`shares`); the
    grandchild's pickled back through a pipe.  A grandchild that died or gave nothing: its share drawn here;
    one that raised: raised here (the parent fails the run)."""
    from ..parallel_fork import (  # the multi-start children's pipe reading and ending
        _answers,
        end_child,
    )
    from ..pareto_ends import die_with_parent

    mine, theirs = shares(names)
    me = os.getpid()
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:  # the grandchild: never returns
        code = 1
        try:
            os.close(read)
            die_with_parent(me)
            try:
                reply = ("ok", draw_figures(review, theirs))
            except BaseException:  # noqa: BLE001 - raised by the child, which fails the run
                reply = ("error", traceback.format_exc())
            with os.fdopen(write, "wb") as stream:
                stream.write(pickle.dumps(reply))
            code = 0
        finally:
            os._exit(code)
    os.close(write)
    try:
        drawn = draw_figures(review, mine)
        got = _answers(read)
    finally:
        os.close(read)
        end_child(pid)
    if got and got[0] == "error":
        raise RuntimeError(f"a figure failed in the second drawing process: {got[1].strip().splitlines()[-1]}")
    drawn.update(got[1] if got else draw_figures(review, theirs))
    return {name: drawn[name] for name in names}


class ReportPainter:
    """The report's figures drawn in a forked child (see the module docstring): :meth:`start` once, then
    :meth:`figures`; :meth:`close` on every way out.

    Parameters
    ----------
    preload : sequence of str
        Modules the child imports while it waits, beside the figure modules.
    """

    def __init__(self, preload=()):
        from functools import partial

        from .painter import FigureChild

        self._child = FigureChild(partial(_ready, tuple(preload)), _answer, name="codesign-report-figures")
        self._fallback = None

    @property
    def _proc(self):
        return self._child._proc

    def start(self, review, names) -> None:
        """Hand ``review`` to the child, which starts drawing ``names`` at once.  A review that does not
        pickle (never seen) is drawn here instead."""
        from ..pareto_ends import worth_forking

        names = list(names)
        self._fallback = lambda: draw_figures(review, names) if names else {}
        if not names:
            self._child.close()
            return
        try:
            data = review_bytes(review)
        except (pickle.PicklingError, TypeError, AttributeError):
            self._child.close()
            return
        # A grandchild shares the drawing only where a core is free for it now (the parent waits meanwhile).
        self._child.send((data, tuple(names), worth_forking()))

    def figures(self) -> dict[str, tuple[str, bytes | None]]:
        """The figures :meth:`start` named, from the child; raises
        :class:`~codesign.report.painter.FigureProcessError` should a drawing fail there."""
        return self._child.reply("drawing the report's figures", self._fallback)

    def close(self) -> None:
        """End the child (and its grandchild: it dies with it) and reap it."""
        self._child.close()

    def discard(self) -> None:
        """End the child at once (a run that ended otherwise: an error, Ctrl-C), and reap it."""
        self._child.discard()


def _preload(problem, simulate: bool) -> list[str]:
    """The modules of the review's classes for this task that the command imports only later."""
    out = ["codesign.review", "codesign.plant_review"]
    if problem.tolerances:
        out.append("codesign.robust")
    if problem.catalog:
        out.append("codesign.catalog")
    if problem.duty_cycle is not None:
        out.append("codesign.duty_review")
    if simulate:
        out.append("codesign.simulate")
    return out


def report_painter(problem, simulate: bool = False, fork: bool | None = None):
    """A painter for a solve's report figures: a forked child where ``fork`` (by default
    :func:`codesign.pareto_ends.worth_forking`: Linux, a core free, unless ``CODESIGN_FORK`` says
    otherwise), else this process (:class:`InProcessReportPainter`).

    The review's own module (``codesign.review``, with CasADi and numpy, which the solve imports
    anyway) is imported here before the fork, so that the child shares it instead of importing it again.
    """
    from ..pareto_ends import forkable, worth_forking

    if not (worth_forking() if fork is None else fork and forkable()):
        return InProcessReportPainter()
    if problem.spring is not None:  # a nonlinear spring's report: its solution's modules are imported already
        return ReportPainter()
    importlib.import_module("codesign.review")
    return ReportPainter([m for m in _preload(problem, simulate) if m != "codesign.review"])
