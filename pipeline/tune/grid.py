"""Brute-force PID calibration against the requirements (Sect. 4.2, Table 3), on one or many gear pairs.

A grid of (Kp, Ki, Kd, tF) is evaluated fully vectorised on every gear pair (the Table 2 metrics of
:mod:`pipeline.model.requirements`), then the best candidates are refined on zoomed local grids.
Modes: ``single`` (one gear pair), ``robust`` (one gain set for every chosen pair, maximising the worst
relative margin over pairs and requirements), ``scheduled`` (the best set per pair).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pipeline.errors import ParameterError
from pipeline.model.frf import make_plant
from pipeline.model.params import BenchParameters, GearPair
from pipeline.model.requirements import METRICS, TABLE2, Requirements, assess, requirement_metrics

GAIN_NAMES: tuple[str, ...] = ("kp", "ki", "kd", "tf")
MODES: tuple[str, ...] = ("single", "robust", "scheduled")


@dataclass(frozen=True, slots=True)
class Axis:
    """One gain's range: ``n`` values from ``lo`` to ``hi``, log- or linearly spaced."""

    lo: float
    hi: float
    n: int
    scale: str = "log"

    def values(self) -> np.ndarray:
        """The grid values."""
        if self.n == 1:
            return np.array([self.lo])
        if self.scale == "log":
            return np.geomspace(self.lo, self.hi, self.n)
        return np.linspace(self.lo, self.hi, self.n)


#: Default grid: around Table 3 (Kp 1.5, Ki 75, Kd 0.75, tF 100), wide enough to hold the feasible region.
DEFAULT_GRID: dict[str, Axis] = {
    "kp": Axis(0.3, 10.0, 20), "ki": Axis(5.0, 400.0, 20), "kd": Axis(0.0, 3.0, 10, "lin"),
    "tf": Axis(0.01, 100.0, 5),
}


def grid_from_mapping(data: Mapping[str, Any], *, source: str = "grid") -> dict[str, Axis]:
    """A gain grid from a TOML mapping.

    A gain grid from a TOML mapping: ``[kp] min = .., max = .., n = .., scale = "log"|"lin"``; omitted gains take the
    default axis.
    """
    out = dict(DEFAULT_GRID)
    for key, spec in data.items():
        if key not in GAIN_NAMES:
            msg = f"{source}: unknown gain {key!r}; expected one of {', '.join(GAIN_NAMES)}"
            raise ParameterError(msg)
        if not isinstance(spec, Mapping) or not {"min", "max", "n"} <= set(spec):
            msg = f"{source}: [{key}] needs min, max and n (and optionally scale = 'log' or 'lin')"
            raise ParameterError(msg)
        lo, hi, n, scale = float(spec["min"]), float(spec["max"]), int(spec["n"]), str(spec.get("scale", "log"))
        if scale not in ("log", "lin") or n < 1 or hi < lo or lo < 0 or (scale == "log" and lo <= 0):
            msg = f"{source}: [{key}] needs 0 <= min <= max (min > 0 on a log scale), n >= 1, scale log|lin"
            raise ParameterError(msg)
        if key == "tf" and lo <= 0:
            msg = f"{source}: [tf] min must be > 0 s"
            raise ParameterError(msg)
        out[key] = Axis(lo, hi, n, scale)
    return out


def grid_sets(grid: Mapping[str, Axis]) -> np.ndarray:
    """All combinations of the grid as rows [kp, ki, kd, tf] (n_sets, 4)."""
    mesh = np.meshgrid(*(grid[k].values() for k in GAIN_NAMES), indexing="ij")
    return np.column_stack([m.ravel() for m in mesh])


def relative_margins(metrics: Mapping[str, np.ndarray], req: Requirements) -> np.ndarray:
    """(n_req, n_sets) relative margins (positive = met) in the order of ``req.limits()``."""
    return np.stack([np.asarray(a.margin_rel, dtype=float) for a in assess(metrics, req)])


def evaluate_pairs(params: BenchParameters, pairs: list[GearPair], gains: np.ndarray,
                   req: Requirements = TABLE2) -> np.ndarray:
    """(n_pairs, n_req, n_sets) relative margins of every gain set on every pair."""
    out = np.empty((len(pairs), len(req.limits()), gains.shape[0]))
    for i, gp in enumerate(pairs):
        out[i] = relative_margins(requirement_metrics(make_plant(params, gp), gains), req)
    return out


Evaluator = Callable[[BenchParameters, list[GearPair], np.ndarray, Requirements], np.ndarray]


@dataclass
class TuneResult:
    """The outcome of a calibration."""

    mode: str
    pairs: list[GearPair]
    requirements: Requirements
    gains: dict[str, np.ndarray]              # pair label ("robust": the one set of all pairs) -> [kp, ki, kd, tf]
    metrics: dict[str, dict[str, float]]      # pair label -> metric -> value (at the chosen gains)
    margins: dict[str, dict[str, float]]      # pair label -> requirement -> relative margin
    worst_margin: dict[str, float]            # pair label -> worst relative margin
    feasible: bool
    binding: str                              # the requirement with the smallest margin at the optimum
    grid: dict[str, Axis]
    grid_worst: np.ndarray                    # (n_sets,) worst margin over the objective's pairs
    grid_sets: np.ndarray
    n_evaluated: int
    notes: list[str] = field(default_factory=list)


def _zoom(best: np.ndarray, grid: Mapping[str, Axis], factor: float) -> np.ndarray:
    """A 5 x 5 x 3 x 3 local grid around ``best``, ``factor`` of a grid step wide (log steps for log axes)."""
    axes = []
    for j, key in enumerate(GAIN_NAMES):
        ax = grid[key]
        n = 5 if key in ("kp", "ki") else 3
        if ax.n == 1 or ax.hi == ax.lo:
            axes.append(np.array([best[j]]))
            continue
        if ax.scale == "log":
            step = np.log(ax.hi / ax.lo) / (ax.n - 1) * factor
            v = np.exp(np.log(best[j]) + np.linspace(-step, step, n))
        else:
            step = (ax.hi - ax.lo) / (ax.n - 1) * factor
            v = best[j] + np.linspace(-step, step, n)
        axes.append(np.clip(v, ax.lo if key != "kd" else 0.0, ax.hi))
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.unique(np.column_stack([m.ravel() for m in mesh]), axis=0)


def tune(params: BenchParameters, pairs: list[GearPair], *, mode: str = "robust",
         requirements: Requirements = TABLE2, grid: Mapping[str, Axis] | None = None,
         evaluator: Evaluator | None = None, refine_rounds: int = 3, starts: int = 4) -> TuneResult:
    """Calibrate the M2 speed PID by brute force plus local refinement.

    Parameters
    ----------
    params : BenchParameters
        Bench model (Table 1 or identified).
    pairs : list of GearPair
        Gear pairs the requirements must hold on (one for ``single``).
    mode : {"single", "robust", "scheduled"}
    requirements : Requirements
    grid : dict of Axis, optional
        Default :data:`DEFAULT_GRID`.
    evaluator : callable, optional
        ``(params, pairs, gains, requirements) -> (n_pairs, n_req, n_sets)`` margins; default
        :func:`evaluate_pairs` in this process (the CLI passes a parallel one).
    refine_rounds, starts : int
        Local zoom rounds, and how many of the best grid sets start one.
    """
    if mode not in MODES:
        msg = f"mode: expected one of {', '.join(MODES)}, got {mode!r}"
        raise ParameterError(msg)
    if not pairs:
        msg = "gears: no gear pair to tune on"
        raise ParameterError(msg)
    if mode == "single" and len(pairs) != 1:
        msg = f"mode 'single' tunes one gear pair, got {len(pairs)}; use robust or scheduled"
        raise ParameterError(msg)
    g = dict(DEFAULT_GRID if grid is None else grid)
    ev = evaluator or evaluate_pairs
    sets = grid_sets(g)
    margins = ev(params, pairs, sets, requirements)                  # (n_pairs, n_req, n_sets)
    worst_per_pair = margins.min(axis=1)                             # (n_pairs, n_sets)
    n_eval = sets.shape[0] * len(pairs)
    groups = [list(range(len(pairs)))] if mode != "scheduled" else [[i] for i in range(len(pairs))]
    chosen: dict[str, np.ndarray] = {}
    grid_worst = worst_per_pair.min(axis=0)
    for grp in groups:
        objective = worst_per_pair[grp].min(axis=0)
        top = np.argsort(-objective)[:starts]
        best_val, best_set = objective[top[0]], sets[top[0]]
        for k in top:
            cur, cur_val = sets[k], objective[k]
            factor = 1.0
            for _ in range(refine_rounds):
                local = _zoom(cur, g, factor)
                m = ev(params, [pairs[i] for i in grp], local, requirements).min(axis=1).min(axis=0)
                n_eval += local.shape[0] * len(grp)
                j = int(np.argmax(m))
                if m[j] > cur_val:
                    cur, cur_val = local[j], m[j]
                factor *= 0.5
            if cur_val > best_val:
                best_val, best_set = cur_val, cur
        label = "robust" if mode == "robust" else str(pairs[grp[0]])
        chosen[label] = best_set
    metrics: dict[str, dict[str, float]] = {}
    marg: dict[str, dict[str, float]] = {}
    worst: dict[str, float] = {}
    binding_over: list[tuple[float, str]] = []
    for gp in pairs:
        gset = chosen["robust"] if mode == "robust" else chosen[str(gp)]
        vals = requirement_metrics(make_plant(params, gp), gset[None, :])
        metrics[str(gp)] = {k: float(vals[k][0]) for k in METRICS}
        a = assess(vals, requirements)
        marg[str(gp)] = {f"{x.metric}_{x.kind}": float(x.margin_rel[0]) for x in a}
        worst[str(gp)] = min(marg[str(gp)].values())
        binding_over += [(v, k) for k, v in marg[str(gp)].items()]
    feasible = min(worst.values()) >= 0.0
    binding = min(binding_over)[1]
    notes = []
    if not feasible:
        notes.append(f"no gain set in the grid meets every requirement on every chosen gear pair; the binding "
                     f"requirement is {binding} (worst relative margin {min(worst.values()):.3g})")
    return TuneResult(mode=mode, pairs=list(pairs), requirements=requirements, gains=chosen, metrics=metrics,
                      margins=marg, worst_margin=worst, feasible=feasible, binding=binding, grid=g,
                      grid_worst=grid_worst, grid_sets=sets, n_evaluated=n_eval, notes=notes)
