"""Matplotlib figures from result objects: sensitivity families, modal sweeps, tuning maps, step responses."""

from __future__ import annotations

from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from pipeline.tune.analysis import Family  # noqa: E402

LABELS = {"g1": "DCT gear g1", "g2": "MT gear g2", "kp": "Kp [N m/(rad/s)]", "ki": "Ki [N m/rad]",
          "kd": "Kd [N m/(rad/s^2)]", "tf": "tF [s]"}


def family_figure(fam: Family, title: str) -> Figure:
    """|G4_RST|, |G6_RST|, |G4_DR|, |G6_DR| in dB against frequency, one curve per parameter value."""
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True, constrained_layout=True)
    for ax, name in zip(axes.ravel(), ("G6_RST", "G4_RST", "G6_DR", "G4_DR"), strict=True):
        for v, h in zip(fam.values, fam.curves[name], strict=True):
            ax.semilogx(fam.freq, 20 * np.log10(np.abs(h)), label=f"{fam.parameter} = {v}")
        unit = "dB" if "RST" in name else "dB re 1 (rad/s)/(N m)"
        ax.set(title=name, ylabel=f"|{name}| [{unit}]")
        ax.grid(True, which="both", alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("frequency [Hz]")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(title)
    return fig


def modal_sweep_figure(rows: list[dict[str, Any]], sweep: str, fixed: str, loop: str) -> Figure:
    """Natural frequency and damping ratio of each oscillating mode against the swept gear (Fig. 7/9/11/13)."""
    sel = [r for r in rows if r["loop"] == loop and r["kind"] == "oscillating" and r[fixed] == "5"]
    gears = sorted({r[sweep] for r in sel})
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True)
    by_mode: dict[int, list[tuple[str, float, float]]] = {}
    for r in sel:
        by_mode.setdefault(int(r["mode"]), []).append((r[sweep], r["f_natural_hz"], r["damping_ratio"]))
    for mode, pts in sorted(by_mode.items()):
        pts.sort()
        a1.semilogy([p[0] for p in pts], [p[1] for p in pts], "o-", label=f"mode {mode}")
        a2.plot([p[0] for p in pts], [p[2] for p in pts], "o-", label=f"mode {mode}")
    a1.set(xlabel=LABELS[sweep], ylabel="natural frequency [Hz]", title=f"{loop} loop, {fixed} = 5th")
    a2.set(xlabel=LABELS[sweep], ylabel="damping ratio [-]", title=f"{loop} loop, {fixed} = 5th")
    for a in (a1, a2):
        a.grid(True, alpha=0.3)
    a1.legend(fontsize=8)
    del gears
    return fig


def tuning_map_figure(sets: np.ndarray, worst: np.ndarray, chosen: np.ndarray, title: str) -> Figure:
    """Worst relative margin over the Kp-Ki plane (best over Kd, tF at each point); feasible where >= 0."""
    kp, ki = np.unique(sets[:, 0]), np.unique(sets[:, 1])
    Z = np.full((ki.size, kp.size), -np.inf)
    ip, ii = np.searchsorted(kp, sets[:, 0]), np.searchsorted(ki, sets[:, 1])
    np.maximum.at(Z, (ii, ip), worst)
    fig, ax = plt.subplots(figsize=(7, 5.5), constrained_layout=True)
    m = ax.pcolormesh(kp, ki, np.clip(Z, -1, 1), shading="nearest", cmap="RdYlGn", vmin=-1, vmax=1)
    ax.contour(kp, ki, Z, levels=[0.0], colors="k", linewidths=1.5)
    ax.plot(chosen[0], chosen[1], "k*", ms=14, label="chosen")
    ax.set(xscale="log", yscale="log", xlabel=LABELS["kp"], ylabel=LABELS["ki"], title=title)
    fig.colorbar(m, ax=ax, label="worst relative margin (best over Kd, tF)")
    ax.legend()
    return fig


def step_figure(t: np.ndarray, w6: np.ndarray, w4: np.ndarray, T6: np.ndarray, title: str) -> Figure:
    """theta6' and tau2 theta4' (and T6) of the delayed-step check (Fig. 24)."""
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True, constrained_layout=True)
    a1.plot(t, w6, label="theta6' (M2)")
    a1.plot(t, w4, label="tau2 theta4' (brake disk, reduced to M2)")
    a1.set(ylabel="speed [rad/s]", title=title)
    a1.legend()
    a2.plot(t, T6, color="C2")
    a2.set(xlabel="time [s]", ylabel="T6 [N m]")
    for a in (a1, a2):
        a.grid(True, alpha=0.3)
    return fig


def maneuver_figure(r: Any, title: str) -> Figure:
    """Pedal, engine torque, speeds and the MT output torque (T2) of a HiL manoeuvre."""
    fig, axes = plt.subplots(4, 1, figsize=(9, 9), sharex=True, constrained_layout=True)
    axes[0].plot(r.t, r.pedal)
    axes[0].set(ylabel="pedal [-]", title=title)
    axes[1].plot(r.t, r.T1)
    axes[1].set(ylabel="engine torque T1 [N m]")
    axes[2].plot(r.t, r.omega[:, 0] * 60 / (2 * np.pi), label="engine (theta1')")
    axes[2].plot(r.t, r.omega[:, 5] * 60 / (2 * np.pi), label="M2 (theta6')")
    axes[2].set(ylabel="speed [rpm]")
    axes[2].legend()
    axes[3].plot(r.t, r.wheel_torque)
    axes[3].set(xlabel="time [s]", ylabel="MT output torque [N m]")
    for a in axes:
        a.grid(True, alpha=0.3)
    return fig
