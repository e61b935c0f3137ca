"""Ticks drawn as a few artists per axis (:mod:`pipeline.report.ticks`) print what matplotlib's own ticks print.

Each figure is made twice, once left to matplotlib's ticks and once through :func:`ticks_as_artists`, and the
two SVGs are compared: every text (tick labels, titles, axis labels) at the same place, every tick mark at
the same place, every grid line on the same coordinates.
"""

from __future__ import annotations

import re
from collections import Counter
from collections.abc import Callable

import numpy as np
import pytest
from matplotlib.figure import Figure

from pipeline.report.figures import _subplots, fixed_labels, plain_log_ticks
from pipeline.report.render import render_svg
from pipeline.report.ticks import ticks_as_artists


def _texts(svg: str) -> Counter[tuple[str, str]]:
    """(text, its placement) of every ``<text>`` element."""
    out: Counter[tuple[str, str]] = Counter()
    for attrs, body in re.findall(r"<text([^>]*)>(.*?)</text>", svg, flags=re.S):
        place = " ".join(re.findall(r'(?:x|y|transform)="([^"]*)"', attrs))
        out[(body.strip(), _rounded(place))] += 1
    return out


def _rounded(s: str) -> str:
    return re.sub(r"-?\d+\.\d+", lambda m: f"{float(m.group()):.1f}", s)


def _marks(svg: str) -> Counter[tuple[float, float]]:
    """The position of every marker placed by ``<use>`` (tick marks are markers)."""
    return Counter((round(float(x), 1), round(float(y), 1))
                   for x, y in re.findall(r'<use [^>]*x="([-\d.]+)"[^>]*y="([-\d.]+)"', svg))


def _segments(svg: str) -> Counter[str]:
    """Every straight two-point path (a grid line is one), as its rounded coordinates."""
    two = r'd="(M [-\d.]+ [-\d.]+ L [-\d.]+ [-\d.]+ )"'
    return Counter(_rounded(" ".join(d.split())) for d in re.findall(two, svg))


def _bode_like() -> Figure:
    fig, (a1, a2, a3) = _subplots(3, 1, figsize=(7, 7), sharex=True)
    f = np.geomspace(0.2, 150.0, 300)
    a1.semilogx(f, -20 * np.log10(1 + f), label="magnitude")
    a2.semilogx(f, -np.degrees(np.arctan(f)))
    a2.set(ylim=(-185, 185), yticks=[-180, -90, 0, 90, 180])
    a3.semilogx(f, np.tanh(f))
    twin = a3.twinx()
    twin.semilogx(f, 5 * np.sin(f), color="C4")
    twin.tick_params(axis="y", colors="C4")
    twin.set_ylabel("error [deg]", color="C4")
    for ax in (a1, a2, a3):
        ax.grid(True, which="both", alpha=0.3)
    a1.legend()
    a1.set(title="a Bode plot", ylabel="|H| [dB]")
    a3.set(xlabel="frequency [Hz]")
    return plain_log_ticks(fig)


def _categories_and_linear() -> Figure:
    fig, (a1, a2) = _subplots(1, 2, figsize=(7, 3))
    x = np.arange(6)
    a1.bar(x, np.linspace(-1, 1, 6))
    a1.set(xticks=x, xticklabels=["I1 M1+DMF", "I2", "I3", "I4", "I5", "I6 M2"])
    a1.grid(True, axis="y", alpha=0.3)
    a2.plot(np.linspace(0, 6, 50), np.linspace(-200, 120, 50))
    a2.tick_params(labelsize=8)
    a2.set(xlabel="time [s]", ylabel="T6 [N m]")
    return fig


@pytest.mark.parametrize("make", [_bode_like, _categories_and_linear])
def test_the_ticks_print_as_matplotlib_prints_them(make: Callable[[], Figure]) -> None:
    """Also the second time, when the styles come from the prototypes the first made (ticks.py's _prototype:
    one per kind of axis: its side, tick parameters, colours and label sizes differ between these axes)."""
    from pipeline.report import ticks

    ticks._PROTOTYPES.clear()
    # axis labels at the fixed distance the report sets (matplotlib would place them beyond its tick labels)
    theirs = render_svg(fixed_labels(make()))
    for _ in range(2):
        ours = render_svg(fixed_labels(ticks_as_artists(make())))
        assert _texts(ours) == _texts(theirs)
        assert _marks(ours) == _marks(theirs)
        assert _segments(ours) == _segments(theirs)
    assert len(ticks._PROTOTYPES) >= 2                         # the twin's y or the small labels differ
    assert "0.1" in {t for t, _ in _texts(ours)} or "1" in {t for t, _ in _texts(ours)}


def test_an_axis_with_an_offset_and_a_colorbar_keep_matplotlibs_ticks() -> None:
    """A formatter's offset ("+1e6") is drawn by the axis itself: that axis, and a colorbar's, are left as they
    were; the others are drawn by the artists (the axis then has no ticks of its own)."""
    def make() -> Figure:
        fig, (a1, a2) = _subplots(1, 2, figsize=(7, 3))
        a1.plot(np.arange(10), 1e6 + np.arange(10) * 1e-2)
        m = a2.pcolormesh(np.arange(5), np.arange(4), np.arange(12).reshape(3, 4))
        fig.colorbar(m, ax=a2)
        return fig

    fig = fixed_labels(ticks_as_artists(make()))
    kept = [len(ax.yaxis.get_major_locator()()) > 0 for ax in fig.axes]
    assert kept[0]                                  # the offset axis
    assert kept[2]                                  # the colorbar's
    assert not kept[1]                              # drawn by the artists
    ours, theirs = render_svg(fig), render_svg(fixed_labels(make()))
    assert _texts(ours) == _texts(theirs)
    assert _marks(ours) == _marks(theirs)


@pytest.mark.parametrize("make", [_bode_like, _categories_and_linear])
def test_the_report_axes_draw_their_own_ticks_as_matplotlibs_axes_do(make: Callable[[], Figure],
                                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    """ReportAxes make their ticks only when needed (ticks.py's _LazyTicks): what matplotlib itself draws on
    them (tick marks, labels, grid lines, with the tick parameters and clip paths set before the ticks
    existed) is what it draws on its own axes, and it makes fewer ticks."""
    import matplotlib.axis
    from matplotlib.axes import Axes

    from pipeline.report import figures

    made = {"n": 0}
    original = matplotlib.axis.Tick.__init__

    def counted(self, *args, **kwargs):  # type: ignore[no-untyped-def]
        made["n"] += 1
        original(self, *args, **kwargs)

    monkeypatch.setattr(matplotlib.axis.Tick, "__init__", counted)
    lazy = render_svg(fixed_labels(make()))
    lazy_made = made["n"]
    made["n"] = 0
    monkeypatch.setattr(figures, "ReportAxes", Axes)
    plain = render_svg(fixed_labels(make()))
    assert _texts(lazy) == _texts(plain)
    assert _marks(lazy) == _marks(plain)
    assert _segments(lazy) == _segments(plain)
    assert lazy_made < made["n"]
