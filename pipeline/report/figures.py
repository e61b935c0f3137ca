"""Matplotlib figures from result objects: sensitivity families, modal sweeps, tuning maps, step responses.

The data helpers they share with the sections (labels, units, decimation) are in
:mod:`pipeline.report.plotdata`, which needs no matplotlib; they are imported here too.
"""

from __future__ import annotations

from typing import Any

import matplotlib
import numpy as np
from matplotlib import ticker
from matplotlib.figure import Figure
from matplotlib.transforms import ScaledTranslation

from pipeline.model.bench import Bench
from pipeline.model.requirements import METRIC_TABLE, limit_lines
from pipeline.report.plotdata import LABELS, plot_indices, valid_runs
from pipeline.report.ticks import ReportAxes, ticks_as_artists
from pipeline.signals.spectral import band_bins
from pipeline.tune.analysis import Family


def margins(figsize: tuple[float, float], nrows: int = 1, ncols: int = 1, *, left: float = 0.9,
            right: float = 0.25, top: float = 0.4, bottom: float = 0.55, hgap: float = 0.15,
            wgap: float = 0.9) -> dict[str, float]:
    """A grid's fixed margins and gaps, given in inches, as :class:`matplotlib.gridspec.GridSpec` arguments.

    Figures are laid out with fixed margins rather than by a layout engine: the constrained layout measured
    every tick label of every axes and took a third of the report's time.  The defaults leave room for y tick
    labels and a y label on the left, an x label below and a title above; ``hgap`` is the room between rows
    (a title, or tick labels where the rows do not share x), ``wgap`` between columns (the next y label).
    """
    w, h = figsize
    lo, hi = bottom / h, 1.0 - top / h
    le, ri = left / w, 1.0 - right / w
    cell_h = (h * (hi - lo) - hgap * (nrows - 1)) / nrows
    cell_w = (w * (ri - le) - wgap * (ncols - 1)) / ncols
    return {"left": le, "right": ri, "bottom": lo, "top": hi, "hspace": hgap / cell_h, "wspace": wgap / cell_w}


#: The text width of the PDF's A4 page [in]: a figure is drawn at most this wide, so that its text is set at
#: the size it is drawn at (8 pt and more), not scaled down to the page.
PRINT_WIDTH_IN = 7.0


def print_size(figsize: tuple[float, float]) -> tuple[float, float]:
    """A figure's size [in] at most :data:`PRINT_WIDTH_IN` wide, its aspect kept."""
    w, h = figsize
    return (w, h) if w <= PRINT_WIDTH_IN else (PRINT_WIDTH_IN, h * PRINT_WIDTH_IN / w)


def vspans(ax: Any, spans: Any, *, color: str, alpha: float, label: str | None = None,
           gid: str | None = None) -> None:
    """Vertical bands ``[(lo, hi), ...]`` [x data units] over the full height, as one collection.

    One artist however many bands (:meth:`~matplotlib.axes.Axes.axvspan` makes a patch each, and updates the
    data limits with each: a fifth of a Bode plot's drawing time with its valid runs over four axes).
    """
    from matplotlib.collections import PolyCollection

    verts = [[(lo, 0.0), (lo, 1.0), (hi, 1.0), (hi, 0.0)] for lo, hi in spans]
    if verts:
        ax.add_collection(PolyCollection(verts, transform=ax.get_xaxis_transform(), facecolors=[color],
                                         alpha=alpha, linewidths=0, label=label, gid=gid, zorder=1),
                          autolim=False)


def _subplots(nrows: int = 1, ncols: int = 1, *, figsize: tuple[float, float],
              gridspec_kw: dict[str, Any] | None = None, pad: dict[str, float] | None = None,
              **kw: Any) -> tuple[Figure, Any]:
    """A figure and its axes with fixed margins (:func:`margins` with ``pad``), made without pyplot.

    No global backend and no figure manager to close.  Titles sit at a fixed height (no search for tick labels
    above the axes, which these figures do not have).
    """
    figsize = print_size(figsize)
    fig = Figure(figsize=figsize)
    grid = margins(figsize, nrows, ncols, **(pad or {})) | (gridspec_kw or {})
    with matplotlib.rc_context({"axes.titley": 1.0}):
        return fig, fig.subplots(nrows, ncols, gridspec_kw=grid, subplot_kw={"axes_class": ReportAxes}, **kw)


#: Where the axis labels sit [in]: the y label's edge beside its axis, the x label's top below it (beyond
#: tick labels of up to five characters at 10 pt).
YLABEL_OFFSET_IN = 0.52
XLABEL_OFFSET_IN = 0.30


def fixed_labels(fig: Figure) -> Figure:
    """Put every axis label of ``fig`` at a fixed distance from its axis.

    Matplotlib otherwise measures the tick labels of the axis and of every axis sharing it, at each draw,
    to place the label; with fixed margins the distance is known, and the measuring was a tenth of the
    report's drawing time.
    """
    for ax in fig.axes:
        for axis, off in ((ax.yaxis, YLABEL_OFFSET_IN), (ax.xaxis, XLABEL_OFFSET_IN)):
            if not axis.label.get_text():
                continue
            if axis is ax.yaxis:
                right = axis.get_label_position() == "right"
                shift = ScaledTranslation(off if right else -off, 0.0, fig.dpi_scale_trans)
                axis.set_label_coords(1.0 if right else 0.0, 0.5, transform=ax.transAxes + shift)
            else:
                shift = ScaledTranslation(0.0, -off, fig.dpi_scale_trans)
                axis.set_label_coords(0.5, 0.0, transform=ax.transAxes + shift)
    return fig


def _finish(fig: Figure) -> Figure:
    """Every figure's last step: plain log ticks, ticks as a few artists per axis, fixed labels.

    :func:`plain_log_ticks`, then :func:`pipeline.report.ticks.ticks_as_artists`, then :func:`fixed_labels`.
    """
    return fixed_labels(ticks_as_artists(plain_log_ticks(fig)))


def plain_log_ticks(fig: Figure) -> Figure:
    """Every log axis of ``fig`` on a 1-2-5 grid, its decades labelled as plain numbers (0.1, 1, 10, 100).

    Plain numbers read off a frequency axis more easily than 10^k, and need no mathtext typeset per label;
    minor ticks at 2 and 5 only (not 2 to 9) are a quarter of the ticks, which were most of a Bode plot's
    drawing time.
    """
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            if axis.get_scale() == "log":
                axis.set_major_formatter(ticker.FuncFormatter(lambda x, _pos: f"{x:g}"))
                axis.set_minor_locator(ticker.LogLocator(subs=(2.0, 5.0)))
    return minor_grid_as_lines(fig)


def minor_grid_as_lines(fig: Figure) -> Figure:
    """Each minor grid of ``fig`` drawn as one set of lines instead of minor ticks (no minor tick marks).

    matplotlib makes every tick an object of three lines, created and styled at each draw: the minor
    ticks of the report's log axes were a quarter of its drawing time.  The grid lines sit where the
    ticks were (the axis's limits as they are now, so this is a figure's last step), styled as its grid.
    """
    from matplotlib.collections import LineCollection

    grids = []
    for ax in fig.axes:                 # every axis first: shared axes share their locator
        for axis, vertical in ((ax.xaxis, True), (ax.yaxis, False)):
            if axis.get_scale() != "log" or isinstance(axis.get_minor_locator(), ticker.NullLocator):
                continue
            lo, hi = sorted(ax.get_xlim() if vertical else ax.get_ylim())
            grids.append((ax, axis, vertical, [v for v in axis.get_minor_locator()() if lo <= v <= hi]))
    rc = matplotlib.rcParams
    for ax, axis, vertical, locs in grids:
        kw = getattr(axis, "_minor_tick_kw", {})
        axis.set_minor_locator(ticker.NullLocator())
        if not (kw.get("gridOn") and locs):
            continue
        segs = [[(v, 0.0), (v, 1.0)] if vertical else [(0.0, v), (1.0, v)] for v in locs]
        ax.add_collection(LineCollection(segs, transform=ax.get_xaxis_transform() if vertical else
                                         ax.get_yaxis_transform(), colors=kw.get("grid_color", rc["grid.color"]),
                                         linewidths=kw.get("grid_linewidth", rc["grid.linewidth"]),
                                         linestyles=kw.get("grid_linestyle", rc["grid.linestyle"]),
                                         alpha=kw.get("grid_alpha", rc["grid.alpha"]), zorder=0.5,
                                         gid="minor-grid"), autolim=False)
    return fig


def _limit(ax: Any, value: float, label: str, how: str) -> None:
    """A Table 2 limit on a magnitude plot [dB]: its line, and its name written on it at the right end.

    On the line rather than in a legend: each panel has its own limits, and a legend inside the axes covers
    curves (placing one where it covers least was a tenth of the figures' drawing time).
    """
    db = 20 * np.log10(value)
    ax.axhline(db, color="k", lw=0.9, ls="-." if how == "-3dB" else ":")
    ax.annotate(f"{label} ({value:.3g})", xy=(0.99, db), xycoords=("axes fraction", "data"), ha="right",
                va="bottom", fontsize=7.5, color="0.15")


def _legend_below(fig: Figure, ax: Any, ncol: int) -> None:
    """One legend for the figure's curves, centred below its panels, outside every one of them."""
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=ncol, fontsize=8, frameon=False,
               bbox_to_anchor=(0.5, 0.0))


def family_figure(fam: Family, title: str) -> Figure:
    """|G4_RST|, |G6_RST|, |G4_DR|, |G6_DR| in dB against frequency, one curve per parameter value.

    Table 2's limits are drawn on the panels they bound; the values' legend is below the panels.
    """
    fig, axes = _subplots(2, 2, figsize=(11, 7.6), sharex=True,
                          pad={"top": 0.75, "hgap": 0.4, "wgap": 1.0, "bottom": 1.0})
    for ax, name in zip(axes.ravel(), ("G6_RST", "G4_RST", "G6_DR", "G4_DR"), strict=True):
        for v, h in zip(fam.values, fam.curves[name], strict=True):
            ax.semilogx(fam.freq, 20 * np.log10(np.abs(h)), label=f"{fam.parameter} = {v}")
        for value, label, style in limit_lines(name, {}):          # Table 2's limits on this FRF
            _limit(ax, value, label, style)
        unit = "dB" if "RST" in name else "dB re 1 (rad/s)/(N m)"
        ax.set(title=name, ylabel=f"|{name}| [{unit}]")
        ax.grid(True, which="both", alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("frequency [Hz]")
    _legend_below(fig, axes[0, 0], ncol=min(len(fam.values), 6))
    fig.suptitle(title)
    return _finish(fig)


def _gear_number(g: str) -> int:
    """A gear's place on a sweep's axis: 1-6, and R after 6."""
    return 7 if str(g) == "R" else int(g)


def modal_sweep_figure(rows: list[dict[str, Any]], sweep: str, fixed: str, loop: str) -> Figure:
    """Natural frequency and damping ratio of each oscillating mode against the swept gear (Fig. 7/9/11/13).

    The gears are in their order (1-6, then R); a mode is followed from gear to gear by its shape (the MAC of
    consecutive gears, :func:`pipeline.model.modal.track_modes`), and a line joins only adjacent gears where
    the same mode is seen at both, so that a mode that appears at one gear only is a point, not a line.
    """
    from pipeline.model.modal import row_shape, track_modes

    sel = [r for r in rows if r["loop"] == loop and r["kind"] == "oscillating" and r[fixed] == "5"]
    gears = sorted({str(r[sweep]) for r in sel}, key=_gear_number)
    at = {g: sorted((r for r in sel if str(r[sweep]) == g), key=lambda r: float(r["f_natural_hz"])) for g in gears}
    shapes = [np.array([row_shape(r) for r in at[g]]).reshape(-1, 6) for g in gears]
    tracks = track_modes(shapes)
    n = 1 + max((t for ts in tracks for t in ts), default=-1)
    x = np.array([_gear_number(g) for g in gears], dtype=float)
    f = np.full((n, x.size), np.nan)
    zeta = np.full((n, x.size), np.nan)
    for k, g in enumerate(gears):
        for r, t in zip(at[g], tracks[k], strict=True):
            f[t, k], zeta[t, k] = float(r["f_natural_hz"]), float(r["damping_ratio"])
    # lines only between adjacent gears of the sweep (a gap in the gears breaks them too)
    gap = np.flatnonzero(np.diff(x) > 1) + 1
    xs, fs, zs = (np.insert(a, gap, np.nan, axis=-1) for a in (x, f, zeta))
    fig, (a1, a2) = _subplots(1, 2, figsize=(11, 4.4), pad={"wgap": 0.95, "bottom": 0.95})
    order = [int(i) for i in np.argsort(np.nanmean(f, axis=1))] if n else []
    for j, t in enumerate(order, start=1):
        a1.semilogy(xs, fs[t], "o-", label=f"mode {j}")
        a2.plot(xs, zs[t], "o-", label=f"mode {j}")
    for a, ylabel in ((a1, "natural frequency [Hz]"), (a2, "damping ratio [-]")):
        a.set(xlabel=LABELS[sweep], ylabel=ylabel, title=f"{loop} loop, {fixed} = 5th")
        a.set_xticks(x, gears)
        a.grid(True, alpha=0.3)
    _legend_below(fig, a1, ncol=max(n, 1))               # outside the data: the modes' points stay in view
    return _finish(fig)


def tuning_map_figure(sets: np.ndarray, worst: np.ndarray, chosen: np.ndarray, title: str) -> Figure:
    """Worst relative margin over the Kp-Ki plane (best over Kd, tF at each point); feasible where >= 0."""
    kp, ki = np.unique(sets[:, 0]), np.unique(sets[:, 1])
    Z = np.full((ki.size, kp.size), -np.inf)
    ip, ii = np.searchsorted(kp, sets[:, 0]), np.searchsorted(ki, sets[:, 1])
    np.maximum.at(Z, (ii, ip), worst)
    fig, ax = _subplots(figsize=(7, 5.5), pad={"right": 0.8})
    m = ax.pcolormesh(kp, ki, np.clip(Z, -1, 1), shading="nearest", cmap="RdYlGn", vmin=-1, vmax=1)
    ax.contour(kp, ki, Z, levels=[0.0], colors="k", linewidths=1.5)
    ax.plot(chosen[0], chosen[1], "k*", ms=14, label="chosen")
    ax.set(xscale="log", yscale="log", xlabel=LABELS["kp"], ylabel=LABELS["ki"], title=title)
    cb = fig.colorbar(m, ax=ax, label="worst relative margin (best over Kd, tF)")
    if cb.solids is not None:
        cb.solids.set_rasterized(False)                 # vector in the PDF too (matplotlib rasters long bars)
    ax.legend()
    return _finish(fig)


def step_figure(t: np.ndarray, w6: np.ndarray, w4: np.ndarray, T6: np.ndarray, title: str) -> Figure:
    """theta6' and tau2 theta4' (and T6) of the delayed-step check (Fig. 24)."""
    fig, (a1, a2) = _subplots(2, 1, figsize=(9, 6), sharex=True)
    a1.plot(t, w6, label="theta6' (M2)")
    a1.plot(t, w4, label="tau2 theta4' (brake disk, reduced to M2)")
    a1.set(ylabel="speed [rad/s]", title=title)
    a1.legend()
    a2.plot(t, T6, color="C2")
    a2.set(xlabel="time [s]", ylabel="T6 [N m]")
    for a in (a1, a2):
        a.grid(True, alpha=0.3)
    return _finish(fig)


def _mark_phases(axes: Any, phases: Any) -> None:
    """Dashed lines at the starts of a manoeuvre's phases, labelled on the top axis."""
    for i, (t0, label) in enumerate(phases):
        for a in axes:
            if t0 > 0:
                a.axvline(t0, color="0.4", ls="--", lw=0.8)
        # alternate heights, so that the labels of phases close in time do not overlap
        axes[0].annotate(label, (t0, 1.0), xycoords=("data", "axes fraction"), xytext=(3, -3 - 10 * (i % 2)),
                         textcoords="offset points", va="top", fontsize=8, color="0.25")


def overall_ratio(r: Any) -> float | None:
    """The vehicle speed [km/h] per engine speed [rpm] of a manoeuvre while the driveline turns as one.

    The median of their ratio where the engine runs above 300 rpm and the vehicle moves; None with too few
    such samples (in neutral, where the engine is not coupled to the wheels).
    """
    rpm = r.omega[:, 0] * 60.0 / (2.0 * np.pi)
    kmh = r.v * 3.6
    ok = (rpm > 300.0) & (kmh > 1.0)
    if np.count_nonzero(ok) < max(10, rpm.size // 10):
        return None
    return float(np.median(kmh[ok] / rpm[ok]))


def _legend_outside(ax: Any, handles: Any = None, *, beyond: float = 0.01) -> None:
    """The axes' legend to the right of it, outside the data (``beyond``: past a twin axis's labels)."""
    kw = {"handles": handles} if handles is not None else {}
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.0 + beyond, 1.0), borderaxespad=0.0, **kw)


def maneuver_figure(r: Any, title: str) -> Figure:
    """Pedal, engine torque, engine and vehicle speeds, the wheel torque and M2's torque of a HiL manoeuvre.

    M2's torque T6 (the drive being calibrated) has its own axis: beside the wheel torque, 10-20 times
    larger, it would read as a flat line.  The vehicle-speed axis is the engine-speed axis scaled by the
    overall ratio (:func:`overall_ratio`), so that the two lines coincide while the driveline turns as one
    and part only where it twists or is not coupled.  Legends sit outside the data; the phases are marked.
    """
    fig, axes = _subplots(5, 1, figsize=(9, 11.0), sharex=True, pad={"right": 2.6})
    axes[0].plot(r.t, r.pedal, label="pedal")
    axes[0].step(r.t, r.key, where="post", color="C7", lw=1, label="key")
    axes[0].set(ylabel="pedal, key [-]", title=title, ylim=(-0.05, 1.15))
    _legend_outside(axes[0])
    axes[1].plot(r.t, r.T1)
    axes[1].axhline(0.0, color="k", lw=0.6)
    axes[1].set(ylabel="engine torque T1 [N m]")
    axes[2].plot(r.t, r.omega[:, 0] * 60 / (2 * np.pi), label="engine (theta1')")
    axes[2].set(ylabel="engine speed [rpm]")
    vel = axes[2].twinx()
    vel.plot(r.t, r.v * 3.6, color="C1", ls="--", label="vehicle model")
    ratio = overall_ratio(r)
    if ratio is not None:
        lo, hi = axes[2].get_ylim()
        vel.set_ylim(lo * ratio, hi * ratio)
        vel.set_ylabel("vehicle speed [km/h]\n(the rpm axis x overall ratio)", color="C1")
    else:
        vel.set_ylabel("vehicle speed [km/h]", color="C1")
    vel.tick_params(axis="y", colors="C1")
    _legend_outside(axes[2], axes[2].get_lines() + vel.get_lines(), beyond=0.17)
    axes[3].plot(r.t, r.wheel_torque, label="wheel torque (MT output, T2)")
    axes[3].axhline(0.0, color="k", lw=0.6)
    axes[3].set(ylabel="wheel torque [N m]")
    axes[4].plot(r.t, r.T6, color="C2", lw=0.9, label="M2 torque T6")
    axes[4].axhline(0.0, color="k", lw=0.6)
    axes[4].set(xlabel="time [s]", ylabel="M2 torque T6 [N m]")
    for a in axes:
        a.grid(True, alpha=0.3)
    _mark_phases(axes, getattr(r, "phases", ()))
    return _finish(fig)


def hil_compare_figure(arrays: dict[str, Any], pair: str, maneuvers: list[str], events: dict[str, float]) -> Figure:
    """Per manoeuvre: the M2 torque T6 and M2's speed error, current against recommended gains."""
    fig, axes = _subplots(len(maneuvers), 2, figsize=(10, 2.8 * len(maneuvers) + 0.6),
                          pad={"hgap": 0.7, "wgap": 1.0, "right": 1.5},
                          squeeze=False)
    for row, man in zip(axes, maneuvers, strict=True):
        for label, style in (("current", {"color": "C3", "lw": 1.6}), ("recommended", {"color": "C0", "lw": 1.0})):
            key = f"{pair}/{man}/{label}"
            if f"{key}/t" not in arrays:
                continue
            t = arrays[f"{key}/t"]
            row[0].plot(t, arrays[f"{key}/T6"], label=label, **style)
            row[1].plot(t, arrays[f"{key}/speed_error"], label=label, **style)
        for a in row:
            if man in events:
                a.axvline(events[man], color="0.4", ls="--", lw=0.8)
            a.grid(True, alpha=0.3)
        row[0].set(ylabel="T6 [N m]", title=f"{man}, gears {pair}: M2 torque")
        row[1].set(ylabel="omega6 - omega_ref [rad/s]", title=f"{man}: M2 speed error")
    _legend_outside(axes[0, 1])                          # one legend for the figure, outside the data
    for a in axes[-1]:
        a.set_xlabel("time [s]")
    return _finish(fig)


def gains_compare_figure(arrays: dict[str, Any], pair: str, requirements: dict[str, float],
                         band: tuple[float, float] | None = None) -> Figure:
    """|G6_RST|, |G4_RST|, |G6_DR|, |G4_DR| with the current and the recommended gains, with the limits drawn.

    Below them, theta6' in the Fig. 24 scenario with both gain sets, where the arrays hold it.  ``band``: the
    G6_DR half-power band [Hz] with the drive's gains, shaded, with the limit on its width in the legend.
    """
    steps = f"{pair}/current/step_t" in arrays
    size = print_size((10.0, 9.7 if steps else 6.9))
    fig = Figure(figsize=size)
    rows = 3 if steps else 2
    grid = fig.add_gridspec(rows, 2, height_ratios=[1, 1, 0.9][:rows],
                            **margins(size, rows, 2, hgap=0.75, wgap=1.0, bottom=0.85))
    with matplotlib.rc_context({"axes.titley": 1.0}):
        axes = np.array([[fig.add_subplot(grid[i, j], axes_class=ReportAxes) for j in range(2)] for i in range(2)])
        step_ax = fig.add_subplot(grid[2, :], axes_class=ReportAxes) if steps else None
    f = arrays[f"{pair}/freq"]
    for ax, name in zip(axes.ravel(), ("G6_RST", "G4_RST", "G6_DR", "G4_DR"), strict=True):
        for which, style in (("current", {"color": "C3", "lw": 1.8}), ("recommended", {"color": "C0", "lw": 1.1})):
            key = f"{pair}/{which}/{name}"
            if key in arrays:
                ax.semilogx(f, 20 * np.log10(np.abs(arrays[key])), label=f"{which} gains", **style)
        for value, label, how in limit_lines(name, requirements):
            _limit(ax, value, label, how)
        banded = [m.key for m in METRIC_TABLE if m.curve == name and m.drawn == "band" and m.key]
        if banded and band is not None and np.all(np.isfinite(band)):
            width = requirements.get(banded[0])
            ax.axvspan(band[0], band[1], color="C1", alpha=0.12, lw=0,
                       label=f"half-power band {band[1] - band[0]:.3g} Hz" + (f" (limit {width:g})" if width else ""))
        unit = "dB" if "RST" in name else "dB re 1 (rad/s)/(N m)"
        ax.set(title=f"{name}, gears {pair}", ylabel=f"|{name}| [{unit}]", xscale="log")
        ax.grid(True, which="both", alpha=0.3)
        handles, labels = ax.get_legend_handles_labels()
        shaded = [h for h, lab in zip(handles, labels, strict=True) if lab.startswith("half-power band")]
        if shaded:                                            # the band's shading: a legend of its own here
            ax.legend(handles=shaded, fontsize=8, loc="lower left")
    for ax in axes[1]:
        ax.set_xlabel("frequency [Hz]")
    if step_ax is not None:
        for which, color, lw in (("current", "C3", 1.6), ("recommended", "C0", 1.0)):
            step_ax.plot(arrays[f"{pair}/{which}/step_t"], arrays[f"{pair}/{which}/step_w6"],
                         label=f"{which} gains", color=color, lw=lw)
        step_ax.set(xlabel="time [s]", ylabel="theta6' [rad/s]",
                    title="reference step at 1 s, then a T1 step at 3 s (Fig. 24 scenario)")
        step_ax.grid(True, alpha=0.3)
    _legend_below(fig, axes[0, 0], ncol=2)                   # current and recommended, in every panel alike
    return _finish(fig)


def envelope_figure(channels: dict[str, tuple[float, float, np.ndarray, str]], title: str,
                    points: int = 1500) -> Figure:
    """A record's channels as min-max envelopes over about ``points`` blocks (saturation, dropouts, drift show).

    ``channels``: name -> (t0 [s], fs [Hz], values, unit), each on its own grid.
    """
    n = len(channels)
    fig, axes = _subplots(n, 1, figsize=(9, 1.35 * n + 0.7), sharex=True, squeeze=False)
    for ax, (name, (t0, fs, y, unit)) in zip(axes[:, 0], channels.items(), strict=True):
        y = np.asarray(y, dtype=float)
        block = max(1, -(-y.size // points))
        m = y.size // block
        if m:
            blocks = y[: m * block].reshape(m, block)
            t = t0 + (np.arange(m) * block + 0.5 * block) / fs
            ax.fill_between(t, blocks.min(axis=1), blocks.max(axis=1), color="C0", lw=0, alpha=0.7)
            ax.plot(t, blocks.mean(axis=1), color="C0", lw=0.5)
        ax.set_ylabel(f"{name}\n[{unit}]", fontsize=8)
        ax.tick_params(labelsize=8)
        ax.grid(True, alpha=0.3)
    axes[0, 0].set_title(title)
    axes[-1, 0].set_xlabel("time [s]")
    return _finish(fig)


def spectra_figure(freq: np.ndarray, spectra: dict[str, tuple[np.ndarray, str]], valid: list[tuple[float, float]],
                   title: str) -> Figure:
    """Auto-spectra of a chirp test's input and outputs [dB re 1 unit^2/Hz] against frequency, valid runs shaded."""
    fig, ax = _subplots(figsize=(9, 4))
    pos = np.flatnonzero(freq > 0)
    pos = pos[plot_indices(freq[pos])]
    vspans(ax, valid, color="C2", alpha=0.08, label="valid bins (any FRF)")
    for name, (P, unit) in spectra.items():
        with np.errstate(divide="ignore"):
            ax.semilogx(freq[pos], 10 * np.log10(np.abs(P[pos])), lw=1.0, label=f"{name} [dB re 1 ({unit})^2/Hz]")
    ax.set(xlabel="frequency [Hz]", ylabel="auto-spectrum [dB]", title=title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    return _finish(fig)


def bode_figure(freq: np.ndarray, H: np.ndarray, model: np.ndarray, coherence: np.ndarray, valid: np.ndarray,
                band: tuple[float, float], threshold: float, title: str, unit: str,
                coherence_label: str = "coherence [-]", limits: list[tuple[float, str]] | None = None) -> Figure:
    """Bode plot of a measured FRF with the model overlaid, the error against it and the coherence below.

    Magnitude [dB] and phase [deg] of a measured FRF with the model overlaid; its error against the model (dB and
    degrees, on the valid bins); the coherence below. The valid bins inside ``band`` (those the table states and the
    fit uses) are shaded (their runs, not the band's hull) and the others drawn faint; the measured line is drawn
    over the model's. ``limits``: horizontal lines on the magnitude at |H| = value, with their labels (the
    requirements of Table 2 that apply to this FRF).
    """
    fig, (a1, a2, a4, a3) = _subplots(4, 1, figsize=(9, 9.6), sharex=True, pad={"right": 0.8},
                                         gridspec_kw={"height_ratios": [3, 2, 1.5, 1.3]})
    # the bins shaded and drawn as valid are those inside the band the table states (the fit's bins)
    valid = band_bins(freq, valid, band)
    pos = np.flatnonzero(freq > 0)
    pos = pos[plot_indices(freq[pos])]
    f, Hm, Hs, c, v = freq[pos], H[pos], model[pos], coherence[pos], valid[pos]
    db = 20 * np.log10(np.abs(Hm))
    ph = np.degrees(np.angle(Hm))
    runs = valid_runs(freq, valid)
    for ax in (a1, a2, a4, a3):
        # ids in the SVG (the magnitude's spans and valid line) let a reader or a test check the shading
        vspans(ax, runs, color="C2", alpha=0.10, label="valid bins" if ax is a1 else None,
               gid="valid-runs" if ax is a1 else None)
        ax.grid(True, which="both", alpha=0.3)
    a1.semilogx(f, 20 * np.log10(np.abs(Hs)), color="C3", lw=1.0, ls="--", label="model", zorder=2)
    a1.semilogx(f, np.where(v, np.nan, db), color="0.7", lw=0.8, label="measured (not valid)", zorder=3)
    a1.semilogx(f, np.where(v, db, np.nan), color="C0", lw=1.6, label="measured (valid)", zorder=4,
                gid="measured-valid")
    for value, label in limits or []:
        a1.axhline(20 * np.log10(value), color="k", lw=0.9, ls="-." if "dB" in label else ":",
                   label=f"{label} ({value:.3g})", zorder=5)
    a1.set(ylabel=f"magnitude [dB re 1 {unit}]", title=title)
    a1.legend(fontsize=8, loc="best")
    a2.semilogx(f, np.degrees(np.angle(Hs)), color="C3", lw=1.0, ls="--", zorder=2)
    a2.semilogx(f, np.where(v, np.nan, ph), color="0.7", lw=0.8, zorder=3)
    a2.semilogx(f, np.where(v, ph, np.nan), color="C0", lw=1.6, zorder=4)
    a2.set(ylabel="phase [deg]", ylim=(-185, 185), yticks=[-180, -90, 0, 90, 180])
    _error_panel(a4, f, Hm, Hs, db, v)
    # show up to three times the band's upper edge, and the magnitudes seen there (the model can fall to
    # -300 dB past the sensors' bandwidth, which would flatten everything else)
    f_hi = min(f[-1], 3.0 * band[1]) if np.isfinite(band[1]) and band[1] > 0 else f[-1]
    shown = f <= f_hi
    seen = np.concatenate([db[shown & v], 20 * np.log10(np.abs(Hs[shown]))])
    seen = seen[np.isfinite(seen)]
    if seen.size:
        a1.set_ylim(seen.min() - 10.0, seen.max() + 10.0)
    a3.set_xlim(f[0], f_hi)
    a3.semilogx(f, c, color="C1", lw=1.0)
    a3.axhline(threshold, color="k", lw=0.8, ls=":", label=f"threshold {threshold:.4g}")
    a3.set(xlabel="frequency [Hz]", ylabel=coherence_label, ylim=(0, 1.05))
    a3.legend(fontsize=8, loc="lower left")
    return _finish(fig)


def _error_panel(a4: Any, f: np.ndarray, Hm: np.ndarray, Hs: np.ndarray, db: np.ndarray, v: np.ndarray) -> None:
    """The error of the measured FRF ``Hm`` against the model ``Hs`` on the valid bins ``v``, on the panel ``a4``.

    In dB on ``a4`` (``db``: the measurement's magnitude [dB]), in degrees on its twin axis.
    """
    ok = v & (np.abs(Hs) > 0) & (np.abs(Hm) > 0)
    err_db = np.where(ok, db - 20 * np.log10(np.where(ok, np.abs(Hs), 1.0)), np.nan)
    err_deg = np.where(ok, np.degrees(np.angle(Hm / np.where(ok, Hs, 1.0))), np.nan)
    a4.semilogx(f, err_db, color="C0", lw=1.0, label="magnitude [dB]")
    a4.axhline(0.0, color="k", lw=0.6)
    a4.set(ylabel="error [dB]")
    twin = a4.twinx()
    twin.semilogx(f, err_deg, color="C4", lw=0.9, label="phase [deg]")
    twin.set_ylabel("error [deg]", color="C4")
    twin.tick_params(axis="y", colors="C4")
    # scaled to the largest error on the valid bins, so that no point leaves the axes (the table's worst is on it)
    if np.isfinite(err_db).any():
        lim = max(0.5, float(np.nanmax(np.abs(err_db))) * 1.1)
        a4.set_ylim(-lim, lim)
    if np.isfinite(err_deg).any():
        lim = max(2.0, float(np.nanmax(np.abs(err_deg))) * 1.1)
        twin.set_ylim(-lim, lim)
    a4.legend(handles=a4.get_lines()[:1] + twin.get_lines(), fontsize=8, loc="lower left",
              title="measured against model", title_fontsize=8)


def fit_figure(curves: list[tuple[str, np.ndarray, np.ndarray, np.ndarray, str]],
               dense: list[tuple[np.ndarray, np.ndarray] | None] | None = None) -> Figure:
    """Measured FRFs on the fitted bins against the fitted model, magnitude and phase.

    One row per (label, f, measured, fitted, unit): the measured points (at most about 500 fitted bins, evenly
    spaced in log frequency), and the fitted model drawn as a continuous line where ``dense`` gives it
    (frequency, model) on a fine grid, else at those bins.
    """
    n = len(curves)
    fig, axes = _subplots(n, 2, figsize=(10, 2.4 * n + 0.6), squeeze=False, pad={"hgap": 0.7, "wgap": 0.9},
                          gridspec_kw={"width_ratios": [3, 2]})
    for i, (label, f, meas, fit, unit) in enumerate(curves):
        k = plot_indices(f, 500)          # markers: 500 log-spaced bins show the fit as well as every bin
        f, meas, fit = f[k], meas[k], fit[k]
        given = dense[i] if dense else None
        fd, md = given if given is not None else (f, fit)
        am, ap = axes[i]
        am.semilogx(f, 20 * np.log10(np.abs(meas)), ".", ms=2.5, color="C0", label="measured (fitted bins)")
        am.semilogx(fd, 20 * np.log10(np.abs(md)), color="C3", lw=1.1, label="fitted model")
        am.set(ylabel=f"|H| [dB re 1 {unit}]", title=label)
        ap.semilogx(f, np.degrees(np.angle(meas)), ".", ms=2.5, color="C0")
        ap.semilogx(fd, np.degrees(np.angle(md)), color="C3", lw=1.1)
        ap.set(ylabel="phase [deg]", ylim=(-185, 185), yticks=[-180, -90, 0, 90, 180], title=f"{label}: phase")
        for ax in (am, ap):
            ax.grid(True, which="both", alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("frequency [Hz]")
    return _finish(fig)


def step_compare_figure(t: np.ndarray, measured: np.ndarray, simulated: np.ndarray, w_ref: np.ndarray,
                        title: str, metrics: dict[str, Any] | None = None) -> Figure:
    """A measured step response of theta6' against its simulation with the same input.

    ``metrics`` (the steps stage's of the measured theta6': ``t_step_s``, ``initial``, ``final``, ``rise_time``,
    ``settling_time``, ``peak_time``, ``overshoot_pct``, ``settling_band``) marks the settling band around the
    final value, the peak with its overshoot, and the rise and settling times.
    """
    fig, (a1, a2) = _subplots(2, 1, figsize=(9, 5.5), sharex=True,
                                 gridspec_kw={"height_ratios": [3, 1.4]})
    a1.plot(t, measured, color="C0", lw=0.9, label="measured theta6'")
    a1.plot(t, simulated, color="C3", lw=1.2, ls="--", label="simulated theta6' (model)")
    if np.isfinite(w_ref).any():
        a1.plot(t, w_ref, color="0.5", lw=0.9, label="reference")
    m = metrics or {}
    if all(isinstance(m.get(k), int | float) for k in ("t_step_s", "initial", "final", "settling_band")):
        t0, y0, y1, band = m["t_step_s"], m["initial"], m["final"], m["settling_band"]
        half = band * abs(y1 - y0)
        a1.axhspan(y1 - half, y1 + half, color="C2", alpha=0.15, lw=0, label=f"settling band ±{band:.0%} of the step")
        if isinstance(m.get("settling_time"), int | float):
            a1.axvline(t0 + m["settling_time"], color="0.3", ls="--", lw=0.9,
                       label=f"settled {m['settling_time']:.3g} s after the step")
        if isinstance(m.get("rise_time"), int | float) and y1 != y0:
            # the rise time runs from the 10 % to the 90 % crossing of the step: drawn between them
            z = (np.asarray(measured) - y0) / (y1 - y0)
            after = np.asarray(t) >= t0
            hits = [np.flatnonzero(after & (z >= q)) for q in (0.1, 0.9)]
            if all(h.size for h in hits):
                ta, tb = float(t[hits[0][0]]), float(t[hits[1][0]])
                ya = y0 + 0.5 * (y1 - y0)
                a1.annotate("", (tb, ya), (ta, ya), arrowprops={"arrowstyle": "<->", "color": "0.2", "lw": 1.0})
                a1.plot([], [], color="0.2", lw=1.0, label=f"rise (10-90 %) {m['rise_time']:.3g} s")
        if isinstance(m.get("peak_time"), int | float) and isinstance(m.get("overshoot_pct"), int | float):
            tp = t0 + m["peak_time"]
            yp = float(np.interp(tp, t, measured))
            a1.plot([tp], [yp], "v", color="k", ms=6, label=f"peak: overshoot {m['overshoot_pct']:.3g} %")
    a1.set(ylabel="speed [rad/s]", title=title)
    a1.legend(fontsize=8)
    a2.plot(t, measured - simulated, color="C1", lw=0.8)
    a2.set(xlabel="time [s]", ylabel="measured - model [rad/s]")
    for a in (a1, a2):
        a.grid(True, alpha=0.3)
    return _finish(fig)


def mode_shape_figure(rows: list[dict[str, Any]], title: str) -> Figure:
    """Mode shapes of the oscillating modes of one gear pair and loop.

    Mode shapes (|psi| with the sign of cos(phase), normalised) of the oscillating modes of one gear pair and loop,
    one bar group per inertia.
    """
    modes = [r for r in rows if r["kind"] == "oscillating"]
    fig, ax = _subplots(figsize=(9, 4))
    x = np.arange(1, 7)
    width = 0.8 / max(len(modes), 1)
    for k, r in enumerate(modes):
        amp = np.array([float(r[f"psi{i}_abs"]) * np.cos(np.radians(float(r[f"psi{i}_deg"]))) for i in x])
        amp = amp / (np.max(np.abs(amp)) or 1.0)
        ax.bar(x - 0.4 + (k + 0.5) * width, amp, width,
               label=f"mode {r['mode']}: {float(r['f_damped_hz']):.3g} Hz, zeta {float(r['damping_ratio']):.2g}")
    ax.set(xticks=x, xticklabels=["I1 M1+DMF", "I2 DMF+DCT", "I3 DCT diff.", "I4 brake disk", "I5 MT diff.", "I6 M2"],
           ylabel="normalised real shape [-]", title=title)
    ax.axhline(0, color="k", lw=0.6)
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(fontsize=8, ncol=2)
    return _finish(fig)


def signals_figure(t: np.ndarray, signals: dict[str, tuple[np.ndarray, str]], title: str,
                   phases: Any = ()) -> Figure:
    """Time histories of a test, one panel per signal (values, unit); ``phases``: (start [s], label) marked."""
    n = len(signals)
    fig, axes = _subplots(n, 1, figsize=(9, 1.8 * n + 0.8), sharex=True, squeeze=False,
                          pad={"top": 0.55 if phases else 0.4})
    for ax, (name, (y, unit)) in zip(axes[:, 0], signals.items(), strict=True):
        ax.plot(t, y, lw=0.9)
        ax.set(ylabel=f"{name} [{unit}]")
        ax.grid(True, alpha=0.3)
    axes[0, 0].set_title(title, pad=14 if phases else None)
    axes[-1, 0].set_xlabel("time [s]")
    _mark_phases(axes[:, 0], phases)
    return _finish(fig)


def modal_sweep_figures(rows: list[dict[str, Any]]) -> dict[str, Figure]:
    """The four sweep figures of the default modal table (open and closed loop, g2 and g1 swept), by file name."""
    return {f"modal_{loop}_{sweep}_sweep.svg": modal_sweep_figure(rows, sweep, fixed, loop)
            for loop in ("open", "closed") for sweep, fixed in (("g2", "g1"), ("g1", "g2"))}


def family_figures(families: list[Family]) -> dict[str, Figure]:
    """The figure of every sensitivity family, by file name."""
    return {f"sensitivity_{fam.parameter}.svg": family_figure(
        fam, f"closed-loop FRFs against {LABELS[fam.parameter]} (others: 5th/5th, Table 3)") for fam in families}


def bench_figure(bench: Bench, chosen: dict[str, str] | None = None, values: dict[str, Any] | None = None
                 ) -> Figure:
    """The campaign's bench as the stages model it (:func:`pipeline.report.benchfig.draw_bench`).

    Parameters
    ----------
    bench : Bench
        The bench description.
    chosen : dict, optional
        Stage -> gear label.
    values : dict, optional
        The campaign's parameter values.

    Returns
    -------
    Figure
    """
    from pipeline.report.benchfig import draw_bench

    return draw_bench(bench, chosen, values, width_in=PRINT_WIDTH_IN)
