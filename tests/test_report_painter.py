"""The solve report's figures drawn in a forked child (codesign.report.report_painter, issue 17).

Against the one-process route of the same review (the paper task's, five figures, which the child shares with
a grandchild; every kind of figure is drawn by the same route in one process by tests/test_report.py,
test_full_plant.py, test_robust.py and test_duty.py):

* every figure the child (and its grandchild) draws is, byte for byte, the SVG text (and the front's PNG)
  drawn in this process, and every file ``write_report`` writes with the child is the file it writes without
  (a nonlinear spring's report too);
* a drawing that raises, in the child's share or in the grandchild's, fails ``write_report`` with an error
  naming it and nothing written, no child left behind;
* a child (or grandchild) killed without a word leaves its figures to the parent (the child): the same bytes;
* ``codesign solve`` with the child never imports matplotlib in its own process.
"""

from __future__ import annotations

import os
from functools import cache
from pathlib import Path

import pytest
import shared

from codesign import load_problem, prepare
from codesign.pareto import pareto_front
from codesign.report import write_report
from codesign.report.captions import report_figures
from codesign.report.painter import FigureProcessError
from codesign.report.report_painter import (
    InProcessReportPainter,
    ReportPainter,
    draw_figures,
    review_bytes,
    shares,
)

TASK = "problems/mit_leglab_prototype.yaml"
pytestmark = pytest.mark.xdist_group(f"report:{TASK}")  # with tests/test_report.py's: the task solved once

ROOT = Path(__file__).resolve().parents[1]


@cache
def review():
    return prepare(shared.solved(TASK), pareto_front(load_problem(TASK), points=8))


@cache
def in_process():
    r = review()
    return draw_figures(r, report_figures(r))


def _files(folder: Path) -> dict[str, bytes]:
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_the_childs_figures_are_the_in_process_figures():
    """The child alone (with its grandchild: the next test)."""
    r = review()
    names = report_figures(r)
    assert len(names) == 5 and all(shares(names))  # both processes would draw some
    painter = ReportPainter()
    painter._child.send((review_bytes(r), tuple(names), False))
    painter._fallback = None  # an answer from the child, not a figure drawn here
    got = painter.figures()
    assert painter._proc is None  # reaped
    want = in_process()
    assert list(got) == names
    for name in names:
        assert got[name][0] == want[name][0], name  # the SVG's text: every path, every number drawn
        assert got[name][1] == want[name][1], name  # the front's PNG, None for the others


def test_write_report_with_the_child_writes_the_same_files(tmp_path, monkeypatch):
    monkeypatch.setenv("CODESIGN_FORK", "1")  # the grandchild too, whatever the load
    here = write_report(review(), tmp_path / "here", painter=InProcessReportPainter())
    child = ReportPainter()
    there = write_report(review(), tmp_path / "there", painter=child)
    assert child._proc is None
    assert _files(there) == _files(here)
    assert (here / "figures" / "bode_force.svg").is_file() and (here / "pareto.png").is_file()


def _raise(*args, **kwargs):
    raise ValueError("drawing went wrong on purpose")


@pytest.mark.parametrize("share", [0, 1], ids=["childs-share", "grandchilds-share"])
def test_a_drawing_that_raises_writes_nothing(tmp_path, monkeypatch, share):
    from codesign.report import figures

    monkeypatch.setenv("CODESIGN_FORK", "1")
    name = shares(report_figures(review()))[share][-1]
    monkeypatch.setitem(figures.FIGURES, name, (_raise, ""))  # the forked children inherit the patch
    child = ReportPainter()
    out = tmp_path / "out"
    with pytest.raises(FigureProcessError, match="drawing went wrong on purpose"):
        write_report(review(), out, painter=child)
    assert child._proc is None
    assert not out.exists() or not any(out.iterdir())


@pytest.mark.parametrize("who", ["child", "grandchild"])
def test_a_process_that_dies_leaves_its_figures_to_its_parent(tmp_path, monkeypatch, who):
    """Killed without a word (kill -9, out of memory) while drawing a Bode figure: the figures drawn by its
    parent (the child's by this process, the grandchild's by the child), the same bytes."""
    from codesign.report import figures

    monkeypatch.setenv("CODESIGN_FORK", "1")
    assert {"bode_force", "bode_impedance"} & set(shares(report_figures(review()))[1])  # some in the grandchild's
    here, draw = os.getpid(), figures.bode_figure

    def dies_there(r, which):
        if os.getpid() != here and (who == "child" or os.getppid() != here):  # the child and its grandchild, or
            os._exit(3)  # the grandchild alone (whose parent is not this process)
        return draw(r, which)

    monkeypatch.setattr(figures, "bode_figure", dies_there)
    child = ReportPainter()
    proc = child._proc
    out = write_report(review(), tmp_path / "out", painter=child)
    assert child._proc is None and proc.exitcode == (3 if who == "child" else 0)  # died, or answered
    want = in_process()
    for name, (svg, _) in want.items():
        assert (out / "figures" / f"{name}.svg").read_text(encoding="utf-8") == svg, name
    assert (out / "pareto.png").read_bytes() == want["pareto"][1]


def test_solve_draws_its_figures_without_matplotlib_in_its_process(tmp_path):
    """``codesign solve`` with the figures' child: matplotlib is imported there only, the report whole."""
    import json
    import subprocess
    import sys

    run = ("import json, sys\nfrom codesign.cli import main\n"
           "code = main(sys.argv[1:])\n"
           "print(json.dumps({'code': code, 'mpl': sorted(m for m in sys.modules if m.startswith('matplotlib'))}))\n")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"} | {"PYTHONPATH": str(ROOT),
                                                                         "CODESIGN_FORK": "1"}
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-c", run, "solve", "problems/mit_leglab_prototype.yaml", "-o", str(out)],
                          capture_output=True, text=True, cwd=ROOT, env=env, timeout=300, check=False)
    assert proc.returncode == 0, proc.stderr
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    assert got == {"code": 0, "mpl": []}
    assert (out / "report.html").is_file() and (out / "figures" / "bode_force.svg").is_file()


def test_a_spring_reports_figures_from_the_child_are_the_in_process_ones(tmp_path):
    """The nonlinear spring's report (issue 16): its two figures from the child, the same files."""
    from codesign.report.spring_section import write_spring_report
    from codesign.springs_solve import solve_profile

    sol = solve_profile(load_problem(ROOT / "problems" / "springs" / "dual_rate_spring.yaml"), starts=1, rounds=0,
                        compare=False)  # a cheap solve: only its figures are compared
    here = write_spring_report(sol, tmp_path / "here")
    child = ReportPainter()
    there = write_spring_report(sol, tmp_path / "there", painter=child)
    assert child._proc is None
    assert _files(there) == _files(here)
    assert sorted(p.name for p in (here / "figures").iterdir()) == ["spring_margins.svg", "spring_profile.svg"]


def test_a_stopped_child_leaves_its_figures_to_the_parent(tmp_path, monkeypatch):
    """A child that hangs (SIGSTOP: SIGTERM would wait for it to be continued) is killed once the parent has
    waited ``WAIT`` for it, and the figures are drawn here: the files the one-process route writes."""
    import signal

    from codesign.report import painter as painter_mod

    monkeypatch.setattr(painter_mod, "WAIT", 1.0)
    here = write_report(review(), tmp_path / "here", painter=InProcessReportPainter())
    child = ReportPainter()
    proc = child._proc
    os.kill(proc.pid, signal.SIGSTOP)
    there = write_report(review(), tmp_path / "there", painter=child)
    assert child._proc is None and not proc.is_alive()  # killed and reaped
    assert _files(there) == _files(here)


def test_a_discarded_stopped_child_is_killed_at_once():
    import signal
    import time

    child = ReportPainter()
    proc = child._proc
    os.kill(proc.pid, signal.SIGSTOP)
    t0 = time.monotonic()
    child.discard()
    assert not proc.is_alive() and time.monotonic() - t0 < 5.0  # not join(5) after a SIGTERM that waits
