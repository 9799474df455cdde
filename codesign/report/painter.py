"""The front's figure drawn in a child process that imports matplotlib while the front is computed.

``codesign pareto`` spends about 0.3 s of CPU importing matplotlib (and codesign's figure
modules) before it can draw its one figure, and the draw itself needs only the front's
numbers.  :func:`front_painter` forks a child as the command starts; the child imports the
figure modules while the parent builds and solves the NLP, then waits for the numbers it is
to plot (:class:`FrontPlot`: plain floats, strings and arrays, no matplotlib), draws them with
:func:`codesign.report.figures.draw_front` and hands the PNG bytes back.  On a machine with a
free core the import is then off the command's wall time; its CPU time is the same (the
child's is the command's, as ``wait4`` counts it).

Failures fail the run cleanly: an exception in the child comes back as its traceback and is
raised in the parent as :class:`FigureProcessError` inside the results writer, which then
commits nothing (:func:`codesign.report.files.write_atomically`); a child that died without a
word (killed, out of memory) leaves the figure to the parent, which draws the same bytes.  The
child ignores Ctrl-C (the parent handles it), dies with its parent and ends when its pipe
closes, so it never outlives the command.  ``codesign pareto`` forks it first, before it reads its
task, with its cyclic collector still paused for the start (:func:`codesign.cli._started`): the
child's imports and its one figure then run without it, as a short-lived process may; a run that
draws no front ends it at once (:meth:`ChildPainter.discard`).  Where ``fork`` is not the platform's
own (anything but Linux), with ``CODESIGN_FORK=0``, or with no core free (the load average; see
:func:`codesign.pareto_ends.worth_forking`), the figure is drawn in the parent, as before.

:class:`FigureChild` is that machinery on its own (a child that imports, then answers one
request), which the solve's report figures use too (:mod:`codesign.report.report_painter`).
"""

from __future__ import annotations

import gc
import math
import os
import signal
import sys
import traceback
from dataclasses import dataclass

import numpy as np

__all__ = ["AXES", "METRIC", "Bound", "ChildPainter", "FigureChild", "FigureProcessError", "FrontPlot",
           "InProcessPainter", "front_painter", "front_plot"]

#: objective -> (axis label, SI -> display factor, matching requirement)
AXES = {
    "large_force_bandwidth": ("large-force bandwidth ω_o (Hz)", 1 / (2 * math.pi), "large_force_bandwidth"),
    "impedance": ("impedance peak (kN/m)", 1e-3, "impedance"),
    "hydraulic_power": ("hydraulic power P_s Q_o (kW)", 1e-3, None),
    "force_bandwidth": ("closed-loop force bandwidth (Hz)", 1 / (2 * math.pi), "force_bandwidth"),
    "duty_mean_power": ("mean power over the duty cycle (W)", 1.0, "duty_power"),  # issue 15
}
#: objective -> the metric it reads
METRIC = {"large_force_bandwidth": "omega_o", "impedance": "impedance_peak",
          "hydraulic_power": "hydraulic_power", "force_bandwidth": "closed_loop_bandwidth",
          "duty_mean_power": "duty_mean_power"}

#: Seconds the command waits for the child's figure (it takes a tenth of a second) before it fails.
WAIT = 120.0



class FigureProcessError(RuntimeError):
    """The figure's child process failed, or ended without the figure (``child_traceback``: the
    child's own traceback, when it raised)."""

    child_traceback: str | None = None


@dataclass(frozen=True)
class Bound:
    """What the figure shades of a requirement: its name, bound (SI) and sense."""

    name: str
    required: float
    sense: str


@dataclass(frozen=True)
class FrontPlot:
    """The numbers :func:`codesign.report.figures.draw_front` plots, in SI (no matplotlib needed).

    ``values``: the front's objective values, a row per point; ``context``: the faint second
    front's first two objectives, or None; ``marks``: (label, (x, y)) of the recommendation and
    the baseline where given; ``bounds``: the requirements matching the x and y objectives.
    """

    objectives: tuple
    values: np.ndarray
    held: tuple
    slope: float | None
    context: np.ndarray | None
    marks: tuple
    bounds: tuple


def front_plot(front, problem, recommended=None, baseline=None, context=None) -> FrontPlot:
    """What the front's figure shows (see :func:`codesign.report.figures.front_figure`'s arguments)."""
    o = tuple(front.objectives)
    cv = None
    if context is not None and context.points and len(o) == 2:
        cv = np.array([p.values for p in context.points])
    marks = []
    for label, analysis in (("recommended", recommended), ("baseline", baseline)):
        if analysis is not None:
            x, y = analysis.metrics[METRIC[o[0]]], analysis.metrics[METRIC[o[1]]]
            if label == "recommended" and front.recommended is not None:  # the front's own values (worst-case
                x, y = front.points[front.recommended].values[:2]  # ones with tolerances, issue 14)
            marks.append((label, (x, y)))
    bounds = []
    for obj in o[:2]:
        name = AXES[obj][2]
        req = problem.requirement(name) if name else None
        bounds.append(None if req is None else Bound(req.name, float(req.required), req.sense))
    return FrontPlot(o, np.array([p.values for p in front.points]), tuple(front.held), front.slope(), cv,
                     tuple(marks), tuple(bounds))


class InProcessPainter:
    """Draws the figure in this process (no fork, or asked not to)."""

    def png(self, plot: FrontPlot) -> bytes:
        from .figures import draw_front, render

        return render(draw_front(plot), svg=False)[1]

    def start(self, plot: FrontPlot) -> None:
        """Keep ``plot`` for :meth:`finish` (drawn there: nothing runs beside this process)."""
        self._plot = plot

    def finish(self) -> bytes:
        """The PNG bytes of the plot given to :meth:`start`."""
        return self.png(self._plot)

    def close(self) -> None:
        """Nothing to end."""

    discard = close


class FigureChild:
    """A forked child that imports the figure modules at once, then answers one request (see the module
    docstring): the machinery the front's figure and the solve's report (:mod:`.report_painter`) share.

    Parameters
    ----------
    ready : callable
        Run in the child as it starts, while the parent computes: the imports (and anything made ahead
        of the numbers); its return value is handed to ``answer``.
    answer : callable
        ``answer(state, request)`` in the child: what goes back to the parent.
    name : str
        The child's process name.
    """

    def __init__(self, ready, answer, name: str = "codesign-figure"):
        import multiprocessing

        ctx = multiprocessing.get_context("fork")
        self._conn, theirs = ctx.Pipe()
        # The child inherits the streams' buffers: empty them first, or it would write them a second time.
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError, AttributeError):
                pass
        self._proc = ctx.Process(target=_serve, args=(theirs, os.getpid(), ready, answer), name=name, daemon=True)
        self._proc.start()
        theirs.close()
        self._sent = self._replied = False

    def send(self, request) -> bool:
        """Hand ``request`` to the child (it starts on it at once); False when the child is gone already."""
        try:
            self._conn.send(request)
        except OSError:
            self.close()
            return False
        self._sent = True
        return True

    def reply(self, what: str, fallback):
        """The child's answer to the request :meth:`send` gave it, then the child is reaped.

        A child that died without a word (killed, out of memory) leaves the work to ``fallback()``
        here, the same code on the same data; one that raised raises :class:`FigureProcessError`
        (``what`` failed in its process: the child's last line, its whole traceback attached).
        """
        try:
            if not self._sent:
                return fallback()
            if not self._conn.poll(WAIT):  # a child that hangs (stopped, never seen otherwise): drawn here
                self.discard()
                return fallback()
            kind, payload = self._conn.recv()
            self._replied = True
        except (EOFError, OSError):
            self.close()
            return fallback()
        finally:
            self.close()
        if kind != "ok":  # the child's traceback: its last line says what failed, the whole rides along
            err = FigureProcessError(f"{what} failed in its process: {payload.strip().splitlines()[-1]}")
            err.child_traceback = payload
            raise err
        return payload

    def close(self) -> None:
        """End the child and reap it: one still waiting is told to go, one still drawing for a run that
        ended otherwise (an error, Ctrl-C) is stopped, one that answered leaves on its own."""
        if self._proc is None:
            return
        proc, self._proc = self._proc, None
        try:
            if proc.is_alive() and not self._sent:
                try:
                    self._conn.send(None)
                except OSError:
                    pass
            elif self._sent and not self._replied:
                proc.terminate()
            proc.join(5.0)
            if proc.is_alive():  # a child stuck in its import, or stopped (SIGSTOP): SIGKILL ends either
                proc.kill()
                proc.join(5.0)
        finally:
            self._conn.close()

    def discard(self) -> None:
        """End the child at once, whatever it is doing (still importing, or waiting for a request that
        will not come: a run that ended otherwise), and reap it."""
        if self._proc is None:
            return
        proc, self._proc = self._proc, None
        try:
            if proc.is_alive():
                proc.kill()  # at once, whatever it is doing (a stopped child too: SIGTERM would wait)
            proc.join(5.0)
        finally:
            self._conn.close()


def _serve(conn, parent, ready, answer) -> None:
    """The child's life: the imports (``ready``), then one request answered; nothing when it is None."""
    from ..pareto_ends import die_with_parent

    die_with_parent(parent)  # it waits on a pipe whose other end it inherited too: a killed parent must end it
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C, and closes the pipe
    gc.freeze()  # the objects it inherits are never scanned here: their pages stay shared with the parent's
    try:
        state = ready()
        request = conn.recv()
        if request is None:  # the command had nothing to draw
            return
        reply = ("ok", answer(state, request))
    except EOFError:  # the parent went away: nothing to draw for
        return
    except BaseException:  # noqa: BLE001 - every failure goes back to the parent, which raises it
        reply = ("error", traceback.format_exc())
    try:
        conn.send(reply)
    except OSError:  # the parent went away meanwhile
        pass


def _front_ready():
    from .figures import front_axes

    return front_axes()  # made while the parent still solves: they do not depend on the numbers


def _front_answer(axes, plot: FrontPlot) -> bytes:
    from .figures import draw_front, render

    return render(draw_front(plot, axes), svg=False)[1]


class ChildPainter:
    """The front's figure drawn in a forked child (see the module docstring); :meth:`png` once, then done."""

    def __init__(self):
        self._child = FigureChild(_front_ready, _front_answer)

    @property
    def _proc(self):
        return self._child._proc

    def png(self, plot: FrontPlot) -> bytes:
        """The PNG bytes of ``plot``, drawn in the child; raises :class:`FigureProcessError` should it fail.

        A child that died without a word leaves the figure to this process: the same bytes
        (tests/test_painter.py); a drawing that raised is not retried.
        """
        self.start(plot)
        return self.finish()

    def start(self, plot: FrontPlot) -> None:
        """Hand ``plot`` to the child, which draws it at once (beside this process's own work)."""
        self._plot = plot
        self._child.send(plot)

    def finish(self) -> bytes:
        """The PNG bytes of the plot given to :meth:`start` (see :meth:`png`)."""
        plot = self._plot
        return self._child.reply("drawing the front's figure", lambda: InProcessPainter().png(plot))

    def close(self) -> None:
        """End the child (if it still waits) and reap it."""
        self._child.close()

    def discard(self) -> None:
        """End the child at once, whatever it is doing (a run that draws no front), and reap it."""
        self._child.discard()


def front_painter(fork: bool | None = None):
    """A painter for the front's figure: a forked child where ``fork`` (by default
    :func:`codesign.pareto_ends.worth_forking`: Linux, a core free, unless ``CODESIGN_FORK``
    says otherwise), else this process."""
    from ..pareto_ends import forkable, worth_forking

    if (worth_forking() if fork is None else fork and forkable()):
        return ChildPainter()
    return InProcessPainter()
