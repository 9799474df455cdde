"""A figure's saved files are complete: every text it was given is drawn and lies inside the saved area.

:func:`codesign.report.canvas.render` draws each format once on the figure's canvas and
crops it to what was drawn (the SVG's viewBox from the renderer's record, the PNG from its
pixels).  Checked here against matplotlib's own measure, independent of that record: the
figure's tight bounding box and each text's window extent on an Agg draw.  And the light
minor ticks draw the same pixels as matplotlib's own Tick objects.  (The duty cycle's three
figures: ``tests/test_duty.py``, on its solve.)
"""

import html
import io
import re
from functools import lru_cache

import numpy as np
import pytest

from codesign import load_problem, prepare, solve
from codesign.pareto import pareto_front
from codesign.report.figures import FIGURES

pytestmark = pytest.mark.xdist_group("figure_files")  # one worker: the solves are made once

PAD = 7.2  # savefig.pad_inches (0.1 in) in points
TOL = 1.0  # points: Agg's and the SVG's text metrics differ by hinting


@lru_cache(maxsize=None)
def review():
    """The prototype's review, with a small front for the front figure."""
    problem = load_problem("problems/mit_leglab_prototype.yaml")
    return prepare(solve(problem), pareto_front(problem, points=8))


def _given_texts(fig):
    """Every non-empty visible text the figure was given: titles, axis labels, annotations, legend entries."""
    texts = []
    for ax in fig.axes:
        texts += [ax.title, ax.xaxis.label, ax.yaxis.label, *ax.texts]
        if ax.get_legend() is not None:
            texts += ax.get_legend().get_texts()
    for legend in fig.legends:
        texts += legend.get_texts()
    texts += fig.texts
    return [t for t in texts if t.get_visible() and t.get_text()]


def _view_box(svg):
    """The SVG's viewBox (x0, y0, width, height), points, y down."""
    m = re.search(r'<svg[^>]*viewBox="([^"]+)"', svg)
    return tuple(float(v) for v in m.group(1).split())


def _contains(view, box_pts, height_pts, tol=TOL):
    """Whether a display box (points, y up, origin at the canvas' lower left) lies inside the viewBox."""
    vx, vy, vw, vh = view
    x0, y0, x1, y1 = box_pts
    top, bottom = height_pts - y1, height_pts - y0  # to SVG's y down
    return vx - tol <= x0 and x1 <= vx + vw + tol and vy - tol <= top and bottom <= vy + vh + tol


def _agg_layout(fig):
    """An independent Agg draw at the figure's dpi: each given text's box and the tight box, in points."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    scale = 72 / fig.dpi
    texts = {}
    for t in _given_texts(fig):
        b = t.get_window_extent(renderer)
        texts[t.get_text()] = (b.x0 * scale, b.y0 * scale, b.x1 * scale, b.y1 * scale)
    tight = fig.get_tightbbox(renderer)  # inches
    return texts, tuple(v * 72 for v in (tight.x0, tight.y0, tight.x1, tight.y1))


def assert_saved_whole(name, make):
    """The SVG and the PNG of the figure ``make()`` draws hold every text it was given, inside their area.

    Used here for the solve report's figures and by ``tests/test_duty.py`` for the duty cycle's three.
    """
    from PIL import Image

    from codesign.report.canvas import PNG_DPI, render

    fig = make()
    given = {t.get_text() for t in _given_texts(fig)}
    assert given, name
    svg, _ = render(fig, png=False)
    height = fig.get_size_inches()[1] * 72
    # every text the figure was given is drawn: text as paths, each line written before its glyphs as a comment
    drawn = {html.unescape(c).strip() for c in re.findall(r"<!-- (.*?) -->", svg, re.S)}
    for text in given:
        for line in text.split("\n"):
            assert line.strip() in drawn, (name, line)
    # and lies inside the saved area, as matplotlib lays it out on its own Agg draw; so does the tight box
    view = _view_box(svg)
    texts, tight = _agg_layout(fig)
    for text, box in texts.items():
        assert _contains(view, box, height), (name, text, box, view)
    assert _contains(view, tight, height), (name, tight, view)
    # the crop is the tight box and its padding, not more
    assert view[2] <= tight[2] - tight[0] + 2 * PAD + 2 and view[3] <= tight[3] - tight[1] + 2 * PAD + 2, name
    # the PNG: the same area in pixels (a text's box is taller than its ink: up to 5 pt less), drawn afresh
    _, png = render(make(), svg=False)
    with Image.open(io.BytesIO(png)) as im:
        w, h = im.size
    px = PNG_DPI / 72
    for size, lo, hi in ((w, tight[0], tight[2]), (h, tight[1], tight[3])):
        expected = (hi - lo + 2 * PAD) * px
        assert expected - 5 * px <= size <= expected + 2 * px, (name, size, expected)


@pytest.mark.parametrize("name", list(FIGURES))
def test_report_figure_draws_every_text_inside_its_area(name):
    assert_saved_whole(name, lambda: FIGURES[name][0](review()))


def test_a_figure_reaching_beyond_its_canvas_is_saved_whole():
    """A legend below the canvas (as the spring window's once was): the SVG's area and the PNG hold it."""
    from PIL import Image

    from codesign.report.canvas import PNG_DPI, render
    from codesign.report.figures import plt

    def make():
        fig, ax = plt.subplots(figsize=(4.0, 2.0))
        ax.plot([1, 2, 3], [1, 4, 9], label="a curve whose legend lies below the canvas")
        ax.set_xlabel("x label")
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.6))
        return fig

    fig = make()
    svg, _ = render(fig, png=False)
    assert "a curve whose legend lies below the canvas" in svg
    view = _view_box(svg)
    texts, tight = _agg_layout(fig)
    assert tight[1] < 0  # it does reach below the canvas
    assert _contains(view, tight, 2.0 * 72)
    assert '<rect x="' in svg  # a ground under the part beyond the canvas
    _, png = render(make(), svg=False)
    with Image.open(io.BytesIO(png)) as im:
        assert im.size[1] >= (tight[3] - tight[1]) * PNG_DPI / 72


@pytest.mark.parametrize("name", ["bode_force", "bode_impedance", "spring_window"])
def test_light_minor_ticks_draw_what_matplotlib_draws(name):
    """The minor ticks as one marker line per axis side: the same pixels as matplotlib's own Tick objects."""
    from codesign.report import canvas

    r = review()

    def pixels(fig):
        with canvas._Saving(fig, canvas.PNG_DPI):
            fig.canvas.draw()
            return np.asarray(fig.canvas.buffer_rgba()).copy()

    own = pixels(FIGURES[name][0](r))
    fig = FIGURES[name][0](r)
    canvas._light_minor_ticks(fig)
    lines = [a for ax in fig.axes for a in ax.get_children() if a.get_label() == "_minor ticks"]
    assert lines, name  # the figure has unlabelled minor ticks, now drawn as lines
    assert np.array_equal(pixels(fig), own), name


def test_a_sweep_without_a_feasible_point_marks_each_point_at_its_value():
    # Every point infeasible: no spring rate to plot, so each point a line at its own varied value (the
    # rows' values, set here), on both panels, and no empty legend (matplotlib warns of one).
    import warnings

    from codesign.report.figures import sweep_figure
    from codesign.sweep import parse_vary

    axis = parse_vary("design.spring_rate=100 kN/m:200 kN/m:2")
    rows = [{"status": "infeasible", axis.path: v} for v in axis.values]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fig = sweep_figure(rows, [axis])
    for panel in fig.axes:
        marked = sorted(float(line.get_xdata()[0]) for line in panel.get_lines() if line.get_linestyle() == ":")
        assert marked == sorted(axis.values)
    texts = [t.get_text() for t in fig.axes[0].texts]
    assert "no feasible point" in texts


def test_matplotlib_is_left_as_matplotlib_has_it():
    # codesign.report.figures imports matplotlib without writing the property lists of its docstrings
    # (matplotlib.artist.kwdoc, issue 17); kwdoc is matplotlib's own again afterwards, and each set()'s
    # signature is what matplotlib's inspector of the class's setters gives.
    import inspect

    import matplotlib.artist as artist
    from matplotlib.lines import Line2D
    from matplotlib.text import Text

    import codesign.report.figures  # noqa: F401

    assert artist.kwdoc.__module__ == "matplotlib.artist" and artist.kwdoc.__qualname__ == "kwdoc"
    assert "linewidth" in artist.kwdoc(Line2D)
    for cls in (Line2D, Text):
        setters = set(artist.ArtistInspector(cls).get_setters()) - set(artist.Artist._PROPERTIES_EXCLUDED_FROM_SET)
        assert set(inspect.signature(cls.set).parameters) - {"self"} == setters
