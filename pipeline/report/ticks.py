"""Ticks and grids drawn as a few artists per axis instead of one object per tick.

matplotlib makes every tick an object of three lines and two texts, created, styled and laid out at each
draw, on every axis whether its labels show or not: on the report's figures the ticks were three quarters
of the drawing time (an empty five-axes figure took 0.16 s with its ticks, 0.04 s without).  Once a figure
is complete, :func:`ticks_as_artists` reads what matplotlib would draw (the locator's positions, the
formatter's labels, the styles of one prototype tick) and draws it as one line of tick marks, one
collection of grid lines and one text per visible label; the axis itself is left with no ticks.  The marks
and labels of an axis are one :class:`AxisTicks` artist of its axes: an axes' legend placed at its "best"
location weighs the axes' own lines and texts, and a container is neither, so the legend goes where it went
(and :func:`tick_labels` reads what an axis shows).

An axis whose formatter needs an offset or a multiplier ("1e3", "+1.2e4", drawn by the axis itself), a
colorbar's axis and an invisible axis keep matplotlib's own ticks; so do the axes sharing a locator with
one of them.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
from matplotlib import ticker
from matplotlib.artist import Artist
from matplotlib.axes import Axes
from matplotlib.axis import Axis, XAxis, YAxis
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.text import Text


class AxisTicks(Artist):
    """The tick marks and labels of one axis, drawn as one artist.

    ``axis`` is ``"x"`` or ``"y"``, ``labels`` the texts shown (in order of position).
    """

    def __init__(self, axis: str, parts: list[Artist], labels: list[str], zorder: float) -> None:
        super().__init__()
        self.axis, self.parts, self.labels = axis, parts, labels
        self.set_zorder(zorder)

    def draw(self, renderer: Any) -> None:
        """Draw every part (the marks, the labels)."""
        for part in self.parts:
            part.draw(renderer)
        self.stale = False


@contextmanager
def _made_only(axis: Axis) -> Iterator[None]:
    """Within: the axis's tick lists that are still lazy read as empty (nothing is made to be styled)."""
    lazy = [name for name in ("majorTicks", "minorTicks") if name not in vars(axis)]
    for name in lazy:
        setattr(axis, name, [])
    try:
        yield
    finally:
        for name in lazy:
            if not vars(axis).get(name, True):
                del vars(axis)[name]


class _LazyTicks:
    """An axis whose ticks are made only when they are drawn or asked for.

    matplotlib makes an axis's first major and minor tick (three lines and two texts each) whenever it sets
    the axis's clip path or tick parameters, which it does at every ``clear``, scale change and sharing:
    most of an axes' creation time, for ticks that :func:`ticks_as_artists` never draws.  Here both apply to
    the ticks made so far, and a tick made later gets them as it is made (the parameters through the
    axis's own tick keywords, as matplotlib's lazy ticks do; the clip path from :meth:`_get_tick`).
    """

    _lazy_clip: tuple[Any, Any] | None = None

    def _get_tick(self, major: bool) -> Any:
        tick = super()._get_tick(major)  # type: ignore[misc]
        if self._lazy_clip is not None:
            tick.set_clip_path(*self._lazy_clip)
        return tick

    def set_clip_path(self, path: Any, transform: Any = None) -> None:
        self._lazy_clip = (path, transform)
        with _made_only(self):  # type: ignore[arg-type]
            super().set_clip_path(path, transform)  # type: ignore[misc]

    def set_tick_params(self, which: str = "major", reset: bool = False, **kwargs: Any) -> None:
        with _made_only(self):  # type: ignore[arg-type]
            super().set_tick_params(which, reset, **kwargs)  # type: ignore[misc]


class _LazyXAxis(_LazyTicks, XAxis):
    pass


class _LazyYAxis(_LazyTicks, YAxis):
    pass


class ReportAxes(Axes):
    """The report's axes: as matplotlib's, with axes whose ticks are made only when needed (:class:`_LazyTicks`)."""

    def _init_axis(self) -> None:
        self.xaxis = _LazyXAxis(self, clear=False)
        self.spines.bottom.register_axis(self.xaxis)
        self.spines.top.register_axis(self.xaxis)
        self.yaxis = _LazyYAxis(self, clear=False)
        self.spines.left.register_axis(self.yaxis)
        self.spines.right.register_axis(self.yaxis)


def tick_labels(ax: Any, axis: str) -> list[str]:
    """The tick labels ``ax`` shows on its ``"x"`` or ``"y"`` axis, drawn by :func:`ticks_as_artists` or not."""
    drawn = [a for a in ax.artists if isinstance(a, AxisTicks) and a.axis == axis]
    if drawn:
        return [lab for a in drawn for lab in a.labels]
    return [t.get_text() for t in (ax.get_xticklabels() if axis == "x" else ax.get_yticklabels())]


def _in_view(axis: Axis, locs: np.ndarray) -> np.ndarray:
    """Which of ``locs`` lie in the axis's view interval (in its scale's coordinates, to a rounding error)."""
    if locs.size == 0:
        return np.zeros(0, dtype=bool)
    tr = axis.get_transform()
    lo, hi = sorted(tr.transform(np.asarray(axis.get_view_interval(), dtype=float)))
    with np.errstate(invalid="ignore", divide="ignore"):
        t = tr.transform(locs)
    tol = 1e-10 * max(abs(hi - lo), 1e-300)
    return np.isfinite(t) & (t >= lo - tol) & (t <= hi + tol)


def _plan(axis: Axis) -> dict[str, Any] | None:
    """What the axis would draw as major ticks: positions in view and their labels, or None to leave it."""
    ax = axis.axes
    if not (ax.axison and axis.get_visible()) or getattr(ax, "_colorbar", None) is not None:
        return None
    locs = np.asarray(axis.get_major_locator()(), dtype=float)
    formatter = axis.get_major_formatter()
    labels = formatter.format_ticks(list(locs))
    if isinstance(formatter, ticker.ScalarFormatter) and formatter.get_offset():
        return None
    keep = _in_view(axis, locs)
    return {"locs": locs[keep], "labels": [lab for lab, k in zip(labels, keep, strict=True) if k]}


def ax_zorder(ax: Any, vertical: bool) -> float:
    """The z-order the axis draws its ticks and grid at (below the lines, with ``axes.axisbelow``)."""
    return float((ax.xaxis if vertical else ax.yaxis).get_zorder())


#: Prototype ticks by what styles them (:func:`_prototype`): one per kind of axis, not one per axis.
_PROTOTYPES: dict[tuple[str, str, str], Any] = {}


def _styles() -> str:
    """The rc settings a tick's styling reads, as a key (taken once per figure)."""
    import matplotlib

    return repr(sorted((k, v) for k, v in matplotlib.rcParams.items()
                       if k.startswith(("xtick.", "ytick.", "grid.", "font.", "axes.")) or k == "lines.linewidth"))


def _prototype(axis: Axis, rc: str) -> Any:
    """A tick styled as ``axis``'s major ticks: matplotlib's own styling, made once per kind of axis.

    Making a tick (three lines and two texts, styled) took a tenth of the report's drawing time when it was
    made for every axis; what styles it is the axis's side (x or y), its tick parameters and the rc settings,
    so a tick made for another axis with the same three serves (its transforms are not used: each axis's
    own come from :func:`_placement`).
    """
    key = (str(getattr(axis, "axis_name", type(axis).__name__)), repr(sorted(vars(axis)["_major_tick_kw"].items())), rc)
    tick = _PROTOTYPES.get(key)
    if tick is None:
        tick = _PROTOTYPES[key] = axis.get_major_ticks(1)[0]
    return tick


def _placement(ax: Any, vertical: bool, tick: Any) -> dict[str, tuple[Any, str, str] | Any]:
    """Where ``ax``'s ticks of one axis go: the transforms (and label alignments) matplotlib's tick would get."""
    if vertical:
        return {"tick1line": ax.get_xaxis_transform("tick1"), "tick2line": ax.get_xaxis_transform("tick2"),
                "gridline": ax.get_xaxis_transform("grid"), "label1": ax.get_xaxis_text1_transform(tick._pad),
                "label2": ax.get_xaxis_text2_transform(tick._pad)}
    return {"tick1line": ax.get_yaxis_transform("tick1"), "tick2line": ax.get_yaxis_transform("tick2"),
            "gridline": ax.get_yaxis_transform("grid"), "label1": ax.get_yaxis_text1_transform(tick._pad),
            "label2": ax.get_yaxis_text2_transform(tick._pad)}


def _marks(tick: Any, where: dict[str, Any], which: str, locs: np.ndarray, vertical: bool) -> list[Artist]:
    """One line of markers for the tick marks on one side (``tick1line`` or ``tick2line`` of ``tick``)."""
    proto = getattr(tick, which)
    if not proto.get_visible() or locs.size == 0:
        return []
    at = np.zeros_like(locs) if which == "tick1line" else np.ones_like(locs)
    xy = (locs, at) if vertical else (at, locs)
    return [Line2D(*xy, linestyle="none", marker=proto.get_marker(), markersize=proto.get_markersize(),
                   markeredgewidth=proto.get_markeredgewidth(), color=proto.get_color(),
                   markeredgecolor=proto.get_markeredgecolor(), transform=where[which], clip_on=False,
                   gid="ticks")]


def _labels(tick: Any, where: dict[str, Any], which: str, locs: np.ndarray, labels: list[str],
            vertical: bool) -> list[Text]:
    """One text per label on one side (``label1`` or ``label2`` of ``tick``), styled as it."""
    proto: Text = getattr(tick, which)
    if not proto.get_visible():
        return []
    at = 0.0 if which == "label1" else 1.0
    transform, va, ha = where[which]
    out: list[Text] = []
    for loc, label in zip(locs, labels, strict=True):
        if not label:
            continue
        text = Text(loc if vertical else at, at if vertical else loc, label)
        text.update_from(proto)
        text.set(transform=transform, horizontalalignment=ha, verticalalignment=va, clip_on=False)
        out.append(text)
    return out


def _grid(ax: Any, tick: Any, where: dict[str, Any], locs: np.ndarray, vertical: bool) -> None:
    """The grid lines at ``locs`` as one collection, styled as ``tick``'s grid line."""
    proto = tick.gridline
    if not proto.get_visible() or locs.size == 0:
        return
    segs = [[(v, 0.0), (v, 1.0)] if vertical else [(0.0, v), (1.0, v)] for v in locs]
    ax.add_collection(LineCollection(segs, transform=where["gridline"], colors=[proto.get_color()],
                                     linewidths=proto.get_linewidth(), linestyles=proto.get_linestyle(),
                                     alpha=proto.get_alpha(), zorder=ax_zorder(ax, vertical), gid="major-grid"),
                      autolim=False)


def ticks_as_artists(fig: Figure) -> Figure:
    """Every major tick, tick label and grid line of ``fig`` drawn by a few artists per axis (module doc).

    A figure's last step: the limits are frozen as they are now, so nothing drawn later moves them.
    """
    axes = [(ax, axis, axis is ax.xaxis) for ax in fig.axes for axis in (ax.xaxis, ax.yaxis)]
    for ax in fig.axes:                  # limits first: a later autoscale would no longer match the ticks
        ax.set_xlim(ax.get_xlim())
        ax.set_ylim(ax.get_ylim())
    plans = [(ax, axis, vertical, _plan(axis)) for ax, axis, vertical in axes]
    kept = {id(axis.major) for _ax, axis, _v, plan in plans if plan is None}   # a shared locator stays shared
    rc = _styles()
    for ax, axis, vertical, plan in plans:
        if plan is None or id(axis.major) in kept:
            continue
        tick = _prototype(axis, rc)            # matplotlib's own styling of this axis's ticks
        where = _placement(ax, vertical, tick)
        locs, labels = plan["locs"], plan["labels"]
        _grid(ax, tick, where, locs, vertical)
        parts = [*_marks(tick, where, "tick1line", locs, vertical), *_marks(tick, where, "tick2line", locs, vertical)]
        texts = [*_labels(tick, where, "label1", locs, labels, vertical),
                 *_labels(tick, where, "label2", locs, labels, vertical)]
        for part in (*parts, *texts):
            part.set_figure(fig)
        shown = [str(t.get_text()) for t in texts]
        ax.add_artist(AxisTicks("x" if vertical else "y", [*parts, *texts], shown, ax_zorder(ax, vertical)))
    for _ax, axis, _vertical, plan in plans:
        if plan is not None and id(axis.major) not in kept:
            axis.set_major_locator(ticker.NullLocator())
    return fig
