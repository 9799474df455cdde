"""The front's figure drawn in a child process (codesign.report.painter, issue 17).

* the child's PNG is byte for byte the one drawn in this process by the old route,
  ``render(front_figure(...))``, with and without the recommendation, baseline and context marks;
* the figure's data are the front's numbers (each drawn line against the values it plots);
* a child that raises fails ``write_pareto`` and the command cleanly (an error naming it, nothing
  written, no child left behind); one that dies without a word leaves the figure to the parent,
  the same bytes; a killed parent leaves no child;
* a painter closed unused ends its child.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from codesign import analyze, load_problem, pareto_ends, pareto_front
from codesign.report import write_pareto
from codesign.report.painter import (
    ChildPainter,
    FigureProcessError,
    InProcessPainter,
    front_plot,
)

ROOT = Path(__file__).resolve().parents[1]
TASK = ROOT / "problems" / "mit_leglab_prototype.yaml"


@pytest.fixture(scope="module")
def problem():
    return load_problem(TASK)


@pytest.fixture(scope="module")
def front(problem):
    return pareto_front(problem, points=12)


def _old_route(front, problem, recommended=None, baseline=None, context=None) -> bytes:
    from codesign.report.figures import front_figure, render

    return render(front_figure(front, problem, recommended, baseline, context), svg=False)[1]


def test_three_objective_child_png_is_the_in_process_png(problem):
    front = pareto_front(problem, ("large_force_bandwidth", "impedance", "hydraulic_power"), points=9)
    assert ChildPainter().png(front_plot(front, problem)) == _old_route(front, problem)


@pytest.mark.parametrize("marks", [False, True], ids=["plain", "marked"])
def test_child_png_is_the_in_process_png(problem, front, marks):
    args = (front.points[3].analysis, analyze(problem), front) if marks else (None, None, None)
    want = _old_route(front, problem, *args)
    child = ChildPainter()
    got = child.png(front_plot(front, problem, *args))
    assert child._proc is None  # reaped
    assert got == want
    assert InProcessPainter().png(front_plot(front, problem, *args)) == want


def test_front_plot_draws_the_fronts_numbers(problem, front):
    from codesign.report.figures import draw_front

    base = analyze(problem)
    plot = front_plot(front, problem, None, base, None)
    assert np.array_equal(plot.values, np.array([p.values for p in front.points]))
    assert plot.marks == (("baseline", (base.metrics["omega_o"], base.metrics["impedance_peak"])),)
    assert plot.slope == front.slope()
    fig = draw_front(plot)
    lines = {ln.get_label(): ln for ln in fig.axes[0].get_lines()}
    line = lines["Pareto front"]
    assert np.allclose(line.get_xdata(), plot.values[:, 0] / (2 * np.pi), rtol=1e-15)
    assert np.allclose(line.get_ydata(), plot.values[:, 1] * 1e-3, rtol=1e-15)
    mark = lines["baseline"]
    assert np.allclose([mark.get_xdata()[0], mark.get_ydata()[0]],
                       [base.metrics["omega_o"] / (2 * np.pi), base.metrics["impedance_peak"] * 1e-3])


def _raise(plot, axes=None):
    raise ValueError("drawing went wrong on purpose")


def test_a_child_that_raises_writes_nothing(problem, front, tmp_path, monkeypatch):
    from codesign.report import figures

    monkeypatch.setattr(figures, "draw_front", _raise)  # the forked child inherits the patch
    child = ChildPainter()
    out = tmp_path / "out"
    with pytest.raises(FigureProcessError, match="drawing went wrong on purpose"):
        write_pareto(front, problem, out, baseline=None, painter=child)
    assert child._proc is None  # reaped, not left behind
    assert not out.exists() or not any(out.iterdir())


def test_a_child_that_dies_leaves_the_figure_to_this_process(problem, front, tmp_path, monkeypatch):
    """Killed without a word (kill -9, out of memory): the figure is drawn here, the old route's bytes."""
    from codesign.report import figures

    here, draw = os.getpid(), figures.draw_front

    def die_in_the_child(plot, axes=None):
        if os.getpid() != here:
            os._exit(3)
        return draw(plot, axes)

    monkeypatch.setattr(figures, "draw_front", die_in_the_child)
    child = ChildPainter()
    proc = child._proc
    out = write_pareto(front, problem, tmp_path / "out", baseline=None, painter=child)
    assert proc.exitcode == 3 and child._proc is None
    assert (out / "pareto.png").read_bytes() == _old_route(front, problem)


def test_a_killed_command_leaves_no_child(tmp_path):
    """SIGKILL of the parent while its figure's child waits for the numbers: the child ends too."""
    import signal
    import subprocess
    import sys
    import time

    script = ("import os, sys, time\n"
              "from codesign.report.painter import ChildPainter\n"
              "p = ChildPainter()\n"
              "print(p._proc.pid, flush=True)\n"
              "time.sleep(60)\n")
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    pid = int(proc.stdout.readline())
    time.sleep(1.0)  # the child is past its start and waits on its pipe (a parent gone sooner ends it at once)
    proc.send_signal(signal.SIGKILL)
    proc.wait(10)
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            break
        # Re-parented to init (or a subreaper that reaps it): a zombie counts as gone.
        try:
            if Path(f"/proc/{pid}/stat").read_text().split(") ")[1].startswith("Z"):
                break
        except (FileNotFoundError, IndexError):
            break
        time.sleep(0.05)
    else:
        os.kill(pid, signal.SIGKILL)
        pytest.fail("the figure's child outlived its killed parent")


def test_command_fails_cleanly_when_the_child_fails(tmp_path, monkeypatch, capsys):
    from codesign.cli import main
    from codesign.report import figures

    monkeypatch.setattr(figures, "draw_front", _raise)
    monkeypatch.setenv(pareto_ends.ENV, "1")
    out = tmp_path / "out"
    code = main(["pareto", str(TASK), "--points", "5", "-o", str(out)])
    assert code != 0
    assert "drawing went wrong on purpose" in capsys.readouterr().err
    assert not out.exists() or not [p for p in out.iterdir() if p.name.startswith("pareto")]


def test_unused_painter_ends_its_child():
    child = ChildPainter()
    proc = child._proc
    child.close()
    assert not proc.is_alive() and proc.exitcode == 0
    child.close()  # twice: nothing more


def _watch_children(monkeypatch):
    """The figure children the command starts (their Process objects), recorded as they are forked."""
    started = []
    real = ChildPainter.__init__

    def init(self):
        real(self)
        started.append(self._proc)

    monkeypatch.setattr(ChildPainter, "__init__", init)
    return started


@pytest.mark.parametrize("task", ["missing", "spring"])
def test_a_command_that_draws_no_front_ends_its_figure_child_at_once(tmp_path, monkeypatch, task):
    """The figure's child is forked before the task is read: a task that cannot be read (exit 2), or a
    spring's front (which draws its own figure), ends it at once (terminated, not left to finish its
    imports), and nothing is left behind."""
    from codesign.cli import main

    monkeypatch.setenv(pareto_ends.ENV, "1")
    started = _watch_children(monkeypatch)
    path = tmp_path / "missing.yaml" if task == "missing" else ROOT / "problems" / "springs" / "dual_rate_spring.yaml"
    out = tmp_path / "out"
    code = main(["pareto", str(path), "--points", "3", "-o", str(out)])
    assert code == (2 if task == "missing" else 0)
    assert len(started) == 1
    proc = started[0]
    assert not proc.is_alive() and proc.exitcode == -9  # SIGKILL: discarded at once, and reaped
    if task == "spring":
        assert (out / "pareto.png").is_file()  # drawn by the spring front's own route


def test_tables_are_written_while_the_child_draws(problem, front, tmp_path):
    """``write_pareto`` hands the numbers to the child first and writes the tables meanwhile: the files
    are the ones written in this process without a child (byte for byte)."""
    seen = []

    class Watching(ChildPainter):
        def finish(self):
            seen.append(sorted(p.name for p in tmp_path.rglob("*") if p.name.startswith("pareto")))
            return super().finish()

    there = write_pareto(front, problem, tmp_path / "there", painter=Watching())
    here = write_pareto(front, problem, tmp_path / "here", painter=InProcessPainter())
    assert seen == [["pareto.csv", "pareto.json"]]  # the tables already staged when the figure was asked for
    for name in ("pareto.csv", "pareto.json", "pareto.png"):
        assert (there / name).read_bytes() == (here / name).read_bytes()
    assert (there / "pareto.png").read_bytes() == _old_route(front, problem)
