"""A picture of a bench's driveline (``benchcal bench show``): bodies, couplings, gears, motors and sensors.

The bodies stand along one line in the order a walk along the driveline meets them; a body's height grows
with the logarithm of its inertia (a flange with none is a thin bar).  A coupling is a spring (a shaft
with its own inertia is drawn as a shaft), a gear two touching wheels with its ratio, a motor a box below
its body (what its drive controls), an encoder a circle above its body and a torque meter a diamond above
its coupling or motor.  Elements that join bodies which are not neighbours on the line are drawn as arcs.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Polygon, Rectangle

from pipeline.model.bench import Bench, Quantity

_BODY = "#9ecae1"
_FLANGE = "#969696"
_MOTOR = "#fdd0a2"
_SENSOR = "#a1d99b"
_HALF = 0.18          # half a body's width [data units]
_PT = 7.5             # every label's size [pt]: the report's smallest


def line_order(bench: Bench) -> list[str]:
    """The bodies in the order a walk along the driveline meets them, from the first (depth first)."""
    edges = [(c.a, c.b) for c in bench.couplings] + [(g.a, g.b) for g in bench.gears]
    nbr: dict[str, list[str]] = {b.name: [] for b in bench.bodies}
    for a, b in edges:
        nbr[a].append(b)
        nbr[b].append(a)
    order: list[str] = []
    todo = [bench.bodies[0].name]
    while todo:
        here = todo.pop()
        if here not in order:
            order.append(here)
            todo += [n for n in reversed(nbr[here]) if n not in order]
    return order


@dataclass(frozen=True)
class _Layout:
    """Where each body stands [data units] and how tall it is drawn, in one selection of gears."""

    bench: Bench
    sel: dict[str, int]
    x: dict[str, float]
    h: dict[str, float]
    pos: dict[str, int]

    def value(self, q: Quantity) -> float:
        return q.value(self.bench.parameters, self.sel)

    def edge(self, a: str, b: str) -> tuple[float, float, float]:
        """From the right of the left body to the left of the right one, and the arc's height (0 if neighbours)."""
        a, b = sorted((a, b), key=self.pos.__getitem__)
        arc = 0.0 if self.pos[b] - self.pos[a] == 1 else 0.9
        return self.x[a] + (_HALF if self.h[a] else 0.03), self.x[b] - (_HALF if self.h[b] else 0.03), arc


def _heights(bench: Bench, sel: Mapping[str, int]) -> dict[str, float]:
    inertia = {b.name: b.inertia.value(bench.parameters, sel) for b in bench.bodies}
    logs = [math.log10(v) for v in inertia.values() if v > 0]
    lo, hi = (min(logs), max(logs)) if logs else (0.0, 1.0)
    span = max(hi - lo, 1e-9)
    return {n: (0.5 + 0.9 * (math.log10(v) - lo) / span if v > 0 else 0.0) for n, v in inertia.items()}


def _spring(ax: Axes, x0: float, x1: float, y: float, arc: float) -> None:
    t = np.linspace(0.0, 1.0, 61)
    zig = 0.08 * np.sign(np.sin(2 * np.pi * 5 * t)) * (np.abs(np.sin(2 * np.pi * 5 * t)) > 0.3)
    zig[(t < 0.2) | (t > 0.8)] = 0.0
    xs = x0 + (x1 - x0) * t
    ys = y + zig + arc * np.sin(np.pi * t)
    ax.plot(xs, ys, color="black", lw=1.0)


def _shaft(ax: Axes, x0: float, x1: float, y: float, arc: float) -> None:
    if arc:
        t = np.linspace(0.0, 1.0, 41)
        ax.plot(x0 + (x1 - x0) * t, y + arc * np.sin(np.pi * t), color="#636363", lw=4.0, solid_capstyle="butt")
        return
    ax.add_patch(Rectangle((x0, y - 0.05), x1 - x0, 0.1, facecolor="#d9d9d9", edgecolor="#636363", hatch="////",
                           lw=0.8))


def draw_bench(bench: Bench, chosen: Mapping[str, str] | None = None, values: Mapping[str, Any] | None = None,
               width_in: float | None = None) -> Figure:
    """The driveline of ``bench`` in one selection of gears (the values its labels show).

    Parameters
    ----------
    bench : Bench
        The bench.
    chosen : mapping, optional
        Stage -> gear label (default each stage's default).
    values : mapping, optional
        Parameter values that replace the description's (a campaign's bench file).
    width_in : float, optional
        The figure's width [in] (a report's print width); default 0.41 in per body, at least 6.  Its text
        is set at 7.5 pt and more at that width.

    Returns
    -------
    matplotlib.figure.Figure
    """
    sel = bench.selection(chosen)
    if values:
        bench = replace(bench, parameters={**bench.parameters, **values})
    order = line_order(bench)
    lay = _Layout(bench, sel, {n: 1.6 * i for i, n in enumerate(order)}, _heights(bench, sel),
                  {n: i for i, n in enumerate(order)})
    span = lay.x[order[-1]] + 2.0                               # data units, as set below
    width = width_in or min(max(6.0, 0.66 * span), 40.0)
    fig = Figure(figsize=(width, 3.0))
    ax = fig.add_axes((0.01, 0.02, 0.98, 0.84))
    ax.set_axis_off()
    _bodies(ax, lay, order)
    _couplings(ax, lay)
    _gears(ax, lay)
    _motors(ax, lay)
    top = _sensors(ax, lay)
    ax.set_xlim(-1.0, lay.x[order[-1]] + 1.0)
    ax.set_ylim(-1.75, top)
    ax.set_aspect("equal", adjustable="box")
    fig.set_size_inches(width, 0.98 * width * (top + 1.75) / span / 0.84 + 0.2)
    stages = ", ".join(f"{s.name} = {s.labels[sel[s.name]]}" for s in bench.stages)
    fig.suptitle(f"{bench.name}: {_count(len(bench.bodies), 'body')}, {_count(len(bench.couplings), 'coupling')}, "
                 f"{_count(len(bench.gears), 'gear')}" + (f" ({stages})" if stages else ""), fontsize=9)
    return fig


def _bodies(ax: Axes, lay: _Layout, order: list[str]) -> None:
    for n in order:
        x, h = lay.x[n], lay.h[n]
        if h > 0:
            ax.add_patch(Rectangle((x - _HALF, -h / 2), 2 * _HALF, h, facecolor=_BODY, edgecolor="black", lw=0.8))
        else:
            ax.add_patch(Rectangle((x - 0.03, -0.25), 0.06, 0.5, facecolor=_FLANGE, edgecolor="none"))
        ax.text(x, -0.78, n, ha="center", va="top", fontsize=_PT)


def _couplings(ax: Axes, lay: _Layout) -> None:
    for c in lay.bench.couplings:
        x0, x1, arc = lay.edge(c.a, c.b)
        (_shaft if c.shaft else _spring)(ax, x0, x1, 0.0, arc)
        ax.text((x0 + x1) / 2, 0.13 + arc, c.name, ha="center", va="bottom", fontsize=_PT)
        ax.text((x0 + x1) / 2, -0.14 + arc, f"{lay.value(c.stiffness):.3g}", ha="center", va="top", fontsize=_PT,
                color="#525252")


def _gears(ax: Axes, lay: _Layout) -> None:
    for g in lay.bench.gears:
        x0, x1, _ = lay.edge(g.a, g.b)
        ratio = lay.value(g.ratio)
        r = abs(ratio)
        small, big = (0.1, 0.1 * min(r, 2.4)) if r >= 1 else (0.1 * min(1 / r, 2.4), 0.1)
        xm = (x0 + x1) / 2 - (big - small) / 2                  # the pair centred between the bodies
        ax.add_patch(Circle((xm - small, 0.0), small, facecolor="white", edgecolor="black", lw=0.9))
        ax.add_patch(Circle((xm + big, 0.0), big, facecolor="white", edgecolor="black", lw=0.9))
        ax.plot([x0, xm - 2 * small], [0, 0], color="black", lw=1.0)
        ax.plot([xm + 2 * big, x1], [0, 0], color="black", lw=1.0)
        ax.text(xm, max(big, small) + 0.08, f"{g.name}\n{ratio:.4g}", ha="center", va="bottom", fontsize=_PT)


def _motors(ax: Axes, lay: _Layout) -> None:
    for m in lay.bench.motors:
        xm, h = lay.x[m.body], lay.h[m.body]
        ax.add_patch(Rectangle((xm - 0.6, -1.62), 1.2, 0.56, facecolor=_MOTOR, edgecolor="black", lw=0.8))
        for y0, y1 in ((-1.06, -0.96), (-0.62, -h / 2 if h else -0.25)):     # broken around the body's name
            ax.plot([xm, xm], [y0, y1], color="black", lw=0.8)
        what = "speed PID" if m.control == "speed" else "torque"
        ax.text(xm, -1.34, f"{m.name}\n{what}", ha="center", va="center", fontsize=_PT, linespacing=1.0)


def _sensors(ax: Axes, lay: _Layout) -> float:
    """Draw the sensors, stacked above what they measure; returns the highest point drawn."""
    stacked: dict[str, int] = {}
    top = 1.0
    couplings = {c.name: c for c in lay.bench.couplings}
    motors = {m.name: m.body for m in lay.bench.motors}
    for s in lay.bench.sensors:
        if s.kind == "encoder":
            xs, base = lay.x[s.on], max(lay.h[s.on] / 2, 0.25)
        else:
            c = couplings.get(s.on)
            xs = (lay.x[c.a] + lay.x[c.b]) / 2 if c else lay.x[motors[s.on]]
            base = 0.45
        k = stacked.get(s.on, 0)
        stacked[s.on] = k + 1
        ys = base + 0.35 + 0.32 * k
        top = max(top, ys + 0.3)
        if s.kind == "encoder":
            ax.add_patch(Circle((xs, ys), 0.1, facecolor=_SENSOR, edgecolor="black", lw=0.7))
        else:
            ax.add_patch(Polygon([(xs, ys - 0.12), (xs + 0.12, ys), (xs, ys + 0.12), (xs - 0.12, ys)],
                                 facecolor=_SENSOR, edgecolor="black", lw=0.7))
        ax.text(xs + 0.16, ys, s.name, ha="left", va="center", fontsize=_PT)
    return top


def _count(n: int, what: str) -> str:
    return f"{n} {what}" if n == 1 else f"{n} {what[:-1] + 'ies' if what.endswith('y') else what + 's'}"
