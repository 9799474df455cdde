"""A figure to SVG text and PNG bytes, each format drawn once, cropped to its ink.

``savefig(bbox_inches="tight")`` draws a figure twice per format: once to
measure its tight bounding box, once to write it.  The measuring draw (tick
layout, text metrics) cost as much as the writing one, and it was the largest
part of the report.  Here each format is drawn once, on the figure's whole
canvas, and cropped afterwards:

* SVG: the renderer records the extent of everything it draws (paths, markers,
  collections, images, text), clipped as drawn; the ``<svg>`` element's size and
  ``viewBox`` are then set to that box plus the usual padding.  Content that
  lies outside the canvas stays in the file and inside the box.
* PNG: the canvas is drawn on Agg and the pixels are cropped to the
  non-background ones plus the padding.  A figure reaching beyond its canvas
  (a title, label, legend or annotation outside it, or ink on its edge), which
  Agg cannot draw, is drawn the old way (tight box, then the file).

Before drawing, two cheaper equivalents of what matplotlib would draw: unlabelled
minor ticks as one marker line per axis side (:func:`_light_minor_ticks`, the same
pixels), and log tick labels in Unicode superscripts instead of mathtext
(:func:`_plain_log_labels`).
"""

from __future__ import annotations

import io
import re

import matplotlib
import matplotlib.colors
import matplotlib.image
import matplotlib.ticker
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.backends.backend_mixed import MixedModeRenderer
from matplotlib.backends.backend_svg import RendererSVG, _short_float_fmt
from matplotlib.path import Path, get_path_collection_extents

__all__ = ["PNG_DPI", "png_bytes", "render", "svg_text", "tight_box"]

#: Pixels per inch of the PNG files.
PNG_DPI = 130
_SKIP = (Path.STOP, Path.CLOSEPOLY)  # codes whose vertex is not a drawn point
_METRICS: dict = {}  # (text, font properties, ismath) -> (width, height, descent) in points, for SVG


class _InkSVG(RendererSVG):
    """The SVG renderer, recording the box (points, y up) of what it draws."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.ink = [np.inf, np.inf, -np.inf, -np.inf]
        self.ignore = False  # set while the figure's own background is drawn: it is not ink

    def _add(self, gc, x0, y0, x1, y1, pad=0.0):
        """Add a box (display coordinates, y up), padded, clipped by ``gc``'s clip rectangle."""
        if self.ignore or not (np.isfinite(x0) and np.isfinite(y0) and np.isfinite(x1) and np.isfinite(y1)):
            return
        x0, y0, x1, y1 = x0 - pad, y0 - pad, x1 + pad, y1 + pad
        clip = gc.get_clip_rectangle()
        if clip is not None:
            x0, y0, x1, y1 = max(x0, clip.x0), max(y0, clip.y0), min(x1, clip.x1), min(y1, clip.y1)
        if x1 < x0 or y1 < y0:
            return
        ink = self.ink
        ink[0], ink[1], ink[2], ink[3] = min(ink[0], x0), min(ink[1], y0), max(ink[2], x1), max(ink[3], y1)

    def _add_points(self, gc, xy, pad=0.0, ext=(0.0, 0.0, 0.0, 0.0)):
        xy = xy[np.isfinite(xy).all(axis=1)] if len(xy) else xy
        if len(xy):
            (x0, y0), (x1, y1) = xy.min(axis=0), xy.max(axis=0)
            self._add(gc, x0 + ext[0], y0 + ext[1], x1 + ext[2], y1 + ext[3], pad)

    @staticmethod
    def _vertices(path, transform):
        """The drawn vertices (Bezier control points included: their hull holds the curve)."""
        v = path.vertices
        if path.codes is not None and len(v):
            v = v[~np.isin(path.codes, _SKIP)]
        return transform.transform(v) if len(v) else v

    def draw_path(self, gc, path, transform, rgbFace=None):
        self._add_points(gc, self._vertices(path, transform), gc.get_linewidth() / 2)
        super().draw_path(gc, path, transform, rgbFace)

    def draw_markers(self, gc, marker_path, marker_trans, path, trans, rgbFace=None):
        m = self._vertices(marker_path, marker_trans)
        if len(m):
            (mx0, my0), (mx1, my1) = m.min(axis=0), m.max(axis=0)
            self._add_points(gc, self._vertices(path, trans), gc.get_linewidth() / 2, (mx0, my0, mx1, my1))
        super().draw_markers(gc, marker_path, marker_trans, path, trans, rgbFace)

    def draw_path_collection(self, gc, master_transform, paths, all_transforms, offsets, offset_trans,
                             facecolors, edgecolors, linewidths, *args, **kwargs):
        if len(paths):
            box = get_path_collection_extents(master_transform, paths, all_transforms, offsets, offset_trans)
            pad = max((float(w) for w in linewidths), default=0.0) / 2
            self._add(gc, box.x0, box.y0, box.x1, box.y1, pad)
        # The base class may draw the paths one by one through draw_path: recorded twice, the same box.
        super().draw_path_collection(gc, master_transform, paths, all_transforms, offsets, offset_trans,
                                     facecolors, edgecolors, linewidths, *args, **kwargs)

    def draw_gouraud_triangles(self, gc, triangles_array, colors_array, transform):
        self._add_points(gc, transform.transform(np.asarray(triangles_array).reshape(-1, 2)))
        super().draw_gouraud_triangles(gc, triangles_array, colors_array, transform)

    def draw_image(self, gc, x, y, im, transform=None):
        h, w = im.shape[:2]
        if transform is None:  # pixels at image_dpi, drawn in points
            scale = 72.0 / self.image_dpi
            self._add(gc, x, y, x + w * scale, y + h * scale)
        else:
            self._add_points(gc, transform.transform([[0, 0], [w, 0], [0, h], [w, h]]))
        super().draw_image(gc, x, y, im, transform)

    def get_text_width_height_descent(self, s, prop, ismath):
        # The same at every SVG renderer (72 dpi, text as paths): kept across figures and asked here twice
        # per text (layout, then ink), measured once.
        key = (s, prop.copy(), ismath)  # a copy: a FontProperties' hash follows its mutable state
        size = _METRICS.get(key)
        if size is None:
            if len(_METRICS) > 4096:
                _METRICS.clear()
            size = _METRICS[key] = super().get_text_width_height_descent(s, prop, ismath)
        return size

    def draw_text(self, gc, x, y, s, prop, angle, ismath=False, mtext=None):
        w, h, d = self.get_text_width_height_descent(s, prop, ismath)
        # Text.draw hands this (y down) renderer a flipped baseline origin; the box is kept y up.
        yu = self.height - y
        c, s_ = np.cos(np.radians(angle)), np.sin(np.radians(angle))
        corners = np.array([[0.0, -d], [w, -d], [0.0, h - d], [w, h - d]])
        xy = np.column_stack([x + c * corners[:, 0] - s_ * corners[:, 1], yu + s_ * corners[:, 0] + c * corners[:, 1]])
        self._add_points(gc, xy)
        super().draw_text(gc, x, y, s, prop, angle, ismath, mtext)


class _Saving:
    """The state savefig sets around a draw: the canvas saving, the figure at ``dpi``; restored after."""

    def __init__(self, fig, dpi):
        self.fig, self.dpi = fig, dpi

    def __enter__(self):
        self.old = self.fig.dpi, self.fig.canvas._is_saving
        self.fig.canvas._is_saving = True
        self.fig.dpi = self.dpi

    def __exit__(self, *exc):
        self.fig.dpi, self.fig.canvas._is_saving = self.old


def _canvas(fig):
    return fig.canvas if isinstance(fig.canvas, FigureCanvasAgg) else FigureCanvasAgg(fig)


_SUPERSCRIPT = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")
_MATH_LABEL = re.compile(r"\$\\mathdefault\{(.*)\}\$")
_POWER = re.compile(r"\^\{(-?\d+)\}")


def _unicode_label(label: str) -> str:
    """A log tick label in plain text: ``$\\mathdefault{10^{-1}}$`` as 10⁻¹, ``2\\times10^{1}`` as 2×10¹.

    The label as it was when it holds anything else (a fractional power, other TeX).
    """
    m = _MATH_LABEL.fullmatch(label)
    if m is None:
        return label
    body = _POWER.sub(lambda p: p.group(1).translate(_SUPERSCRIPT), m.group(1)).replace(r"\times", "×")
    if any(c in body for c in "\\{}^$"):
        return label
    return "−" + body[1:] if body.startswith("-") else body  # the minus sign, as mathtext draws it


class _PlainLogFormatter(matplotlib.ticker.Formatter):
    """A log axis' formatter whose labels say the same in plain text (no mathtext parse per label)."""

    def __init__(self, inner):
        self.inner = inner

    def set_axis(self, axis):
        super().set_axis(axis)
        self.inner.set_axis(axis)

    def set_locs(self, locs):
        self.inner.set_locs(locs)

    def __call__(self, x, pos=None):
        return _unicode_label(self.inner(x, pos))

    def format_data(self, value):
        return self.inner.format_data(value)

    def format_data_short(self, value):
        return self.inner.format_data_short(value)

    def get_offset(self):
        return self.inner.get_offset()


def _plain_log_labels(fig) -> None:
    """Log tick labels (10⁻¹, 10⁰, 10¹) in Unicode superscripts instead of mathtext.

    Mathtext parses each label with pyparsing and lays its boxes out: a tenth of a Bode
    figure's drawing.  DejaVu Sans has the superscript digits; the label reads the same.
    """
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            for get, set_ in ((axis.get_major_formatter, axis.set_major_formatter),
                              (axis.get_minor_formatter, axis.set_minor_formatter)):
                if isinstance(get(), matplotlib.ticker.LogFormatterMathtext):
                    set_(_PlainLogFormatter(get()))


def _light_minor_ticks(fig) -> None:
    """Unlabelled minor ticks as one marker line per axis side instead of a Tick object each.

    A log axis has eight minor ticks a decade; each is a Tick of five artists, made and drawn
    one by one: on the Bode figures more than half of the drawing.  Where the minor ticks
    carry no label and no grid line, they are replaced by one line of the same tick marker
    (same size, width, colour, transform and z-order as matplotlib's own minor tick) at the
    locations the minor locator gives inside the view, the major locations left out, as
    matplotlib places them.  Labelled minor ticks (the plain 20, 30, 50 of the log axes)
    are left as they are.
    """
    from matplotlib.lines import Line2D
    from matplotlib.ticker import NullLocator

    done = []
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            if isinstance(axis.get_minor_locator(), NullLocator):
                continue
            tick = axis.minorTicks[0]  # the template: matplotlib's own minor tick on this axis
            if tick.gridline.get_visible():
                continue
            lo, hi = sorted(axis.get_view_interval())
            locs = axis.get_minorticklocs()
            if (tick.label1.get_visible() or tick.label2.get_visible()) and any(
                    axis.get_minor_formatter().format_ticks(locs)):
                continue  # labelled (as the axis would label them at its draw): left as they are
            t = axis.get_transform()
            lo_t, hi_t = t.transform([lo, hi])
            tol = 1e-10 * abs(hi_t - lo_t)
            locs_t = t.transform(locs) if len(locs) else np.array([])
            locs = locs[(locs_t >= min(lo_t, hi_t) - tol) & (locs_t <= max(lo_t, hi_t) + tol)] if len(locs) else locs
            done.append(axis)
            for mark in (tick.tick1line, tick.tick2line):
                if not mark.get_visible() or not len(locs):
                    continue
                other = np.zeros(len(locs)) if mark is tick.tick1line else np.ones(len(locs))
                xy = (locs, other) if axis is ax.xaxis else (other, locs)
                line = Line2D(*xy, linestyle="none", marker=mark.get_marker(), markersize=mark.get_markersize(),
                              markeredgewidth=mark.get_markeredgewidth(), color=mark.get_color(),
                              markeredgecolor=mark.get_markeredgecolor(), alpha=mark.get_alpha(),
                              transform=mark.get_transform(), zorder=axis.get_zorder(), clip_on=False,
                              label="_minor ticks")
                ax.add_artist(line)  # not add_line: it would count in the data limits
                line.set_clip_on(False)
    for axis in done:  # after all: shared axes share their locator
        axis.set_minor_locator(NullLocator())


def tight_box(fig):
    """The figure's tight bounding box (inches, padded as savefig pads it), from one dry draw on Agg."""
    renderer = _canvas(fig).get_renderer()
    with renderer._draw_disabled():
        fig.draw(renderer)
    return fig.get_tightbbox(renderer).padded(matplotlib.rcParams["savefig.pad_inches"])


def svg_text(fig) -> str:
    """The figure as SVG (without the XML prologue), drawn once and cropped to its ink plus the padding.

    What :meth:`~matplotlib.backends.backend_svg.FigureCanvasSVG.print_svg` does, with a renderer that
    records what it draws; no date in the metadata, so the same figure gives the same text.
    """
    _canvas(fig)
    _plain_log_labels(fig)
    _light_minor_ticks(fig)
    dpi = fig.dpi
    width, height = fig.get_size_inches()
    buf = io.StringIO()
    with _Saving(fig, 72):  # SVG user units are points
        svg = _InkSVG(width * 72, height * 72, buf, image_dpi=dpi, metadata={"Date": None})
        renderer = MixedModeRenderer(fig, width, height, dpi, svg)
        patch_draw = fig.patch.draw

        def background(r):
            svg.ignore = True
            try:
                patch_draw(r)
            finally:
                svg.ignore = False

        fig.patch.draw = background
        try:
            fig.draw(renderer)
        finally:
            del fig.patch.draw
        renderer.finalize()
    text = buf.getvalue()
    text = text[text.index("<svg"):]
    x0, y0, x1, y1 = svg.ink
    if not np.isfinite(x0):  # nothing drawn: the whole canvas
        return text
    pad = matplotlib.rcParams["savefig.pad_inches"] * 72
    x0, y0, x1, y1 = x0 - pad, y0 - pad, x1 + pad, y1 + pad
    w, h = _short_float_fmt(svg.width), _short_float_fmt(svg.height)
    old = f'width="{w}pt" height="{h}pt" viewBox="0 0 {w} {h}"'
    f = _short_float_fmt
    new = (f'width="{f(x1 - x0)}pt" height="{f(y1 - y0)}pt" '
           f'viewBox="{f(x0)} {f(svg.height - y1)} {f(x1 - x0)} {f(y1 - y0)}"')
    if old not in text[:1000]:
        raise RuntimeError("unexpected <svg> element from matplotlib: cannot crop the figure")
    text = text.replace(old, new, 1)
    if x0 < 0 or y0 < 0 or x1 > svg.width or y1 > svg.height:
        # The figure reaches beyond its canvas: the figure's ground under all of it, as savefig's tight box
        # would have it (else that part would be transparent).
        ground = matplotlib.colors.to_hex(fig.get_facecolor())
        start = text.index('<g id="figure_1">') if '<g id="figure_1">' in text else text.index("</defs>") + 7
        rect = (f'<rect x="{f(x0)}" y="{f(svg.height - y1)}" width="{f(x1 - x0)}" height="{f(y1 - y0)}" '
                f'style="fill: {ground}"/>\n ')
        text = text[:start] + rect + text[start:]
    return text


def _outer_texts(fig):
    """The texts that lie furthest out: titles, axis labels and offsets, legends, free texts, annotations.

    Tick labels sit between their axes and its axis label; when the labels are
    inside the canvas, so are they.
    """
    for ax in fig.axes:
        yield from (ax.title, ax._left_title, ax._right_title, ax.xaxis.label, ax.yaxis.label,
                    ax.xaxis.offsetText, ax.yaxis.offsetText)
        yield from ax.texts
        if ax.get_legend() is not None:
            yield ax.get_legend()
    yield from fig.texts
    yield from fig.legends


def _inside(fig, renderer) -> bool:
    """Whether every outer text drawn on ``renderer`` lies on its canvas (from the layout of that draw)."""
    w, h = renderer.get_canvas_width_height()
    for artist in _outer_texts(fig):
        if not artist.get_visible() or (hasattr(artist, "get_text") and not artist.get_text()):
            continue
        box = artist.get_window_extent(renderer)
        if box.x0 < 0 or box.y0 < 0 or box.x1 > w or box.y1 > h:
            return False
    return True


def png_bytes(fig, dpi: int = PNG_DPI) -> bytes:
    """The figure as PNG, drawn once on Agg and cropped to its non-background pixels plus the padding.

    A figure that reaches beyond its canvas (a text outside it, or ink on its edge),
    which Agg cannot draw, is drawn as ``savefig(bbox_inches="tight")`` would, from a
    measured tight box.
    """
    canvas = _canvas(fig)
    _plain_log_labels(fig)
    _light_minor_ticks(fig)
    with _Saving(fig, dpi):
        canvas.draw()
        rgba = np.asarray(canvas.buffer_rgba())
        inside = _inside(fig, canvas.get_renderer())
    ground = np.round(matplotlib.colors.to_rgba(fig.get_facecolor())[:3] * np.array(255.0)).astype(np.int16)
    ink = np.any(rgba[:, :, :3].astype(np.int16) != ground, axis=2)
    rows, cols = np.flatnonzero(ink.any(axis=1)), np.flatnonzero(ink.any(axis=0))
    buf = io.BytesIO()
    if (not inside or len(rows) == 0 or rows[0] == 0 or cols[0] == 0 or rows[-1] == ink.shape[0] - 1
            or cols[-1] == ink.shape[1] - 1):
        fig.savefig(buf, format="png", bbox_inches=tight_box(fig), dpi=dpi, metadata={"Software": None})
        return buf.getvalue()
    pad = round(matplotlib.rcParams["savefig.pad_inches"] * dpi)
    ink = rgba[rows[0]:rows[-1] + 1, cols[0]:cols[-1] + 1]
    out = np.empty((ink.shape[0] + 2 * pad, ink.shape[1] + 2 * pad, 4), dtype=np.uint8)
    out[:] = rgba[0, 0]  # the ground (no ink on the canvas edge), also where the padding leaves the canvas
    out[pad:pad + ink.shape[0], pad:pad + ink.shape[1]] = ink
    matplotlib.image.imsave(buf, out, format="png", dpi=dpi, metadata={"Software": None})
    return buf.getvalue()


def render(fig, svg: bool = True, png: bool = True) -> tuple[str | None, bytes | None]:
    """SVG text (without the XML prologue) and PNG bytes of ``fig``, each if asked, each drawn once."""
    return (svg_text(fig) if svg else None), (png_bytes(fig) if png else None)
