"""Brute-force PID calibration against the requirements (Sect. 4.2, Table 3), on one or many gear pairs.

A grid of (Kp, Ki, Kd, tF) is evaluated fully vectorised on every gear pair (the Table 2 metrics of
:mod:`pipeline.model.requirements`), then the best candidates are refined on zoomed local grids.
Modes: ``single`` (one gear pair), ``robust`` (one gain set for every chosen pair, maximising the worst
relative margin over pairs and requirements), ``scheduled`` (the best set per pair).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from pipeline.errors import ConfigError, ParameterError
from pipeline.model.benchfrf import BenchModel, StageGears, bench_plant
from pipeline.model.drive import IDEAL, Drive
from pipeline.model.frf import Plant, make_plant
from pipeline.model.params import BenchParameters, GearPair
from pipeline.model.requirements import TABLE2, Requirements, assess, requirement_metrics, requirement_metrics_each
from pipeline.tune import MODES
from pipeline.tune.cover import Cover, min_cover
from pipeline.tune.stepresp import time_metrics

#: Progress callback: (item, done, total).
Progress = Callable[[str, int, int], None]

GAIN_NAMES: tuple[str, ...] = ("kp", "ki", "kd", "tf")


@dataclass(frozen=True, slots=True)
class Axis:
    """One gain's range: ``n`` values from ``lo`` to ``hi``, log- or linearly spaced."""

    lo: float
    hi: float
    n: int
    scale: str = "log"

    def values(self) -> np.ndarray:
        """The grid values.

        Returns
        -------
        (n,) ndarray
            In the gain's unit.
        """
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


#: Significant digits of a gain the drive takes by default (its parameter resolution).
GAIN_DIGITS = 4


def round_gains(gains: np.ndarray, digits: int = GAIN_DIGITS) -> np.ndarray:
    """Gain sets rounded to ``digits`` significant digits, as a drive's parameters take them.

    The rounding is the decimal one of ``format(v, ".{digits}g")``, so that the value a report prints and the
    value the requirements were checked at are the same number.

    Parameters
    ----------
    gains : (..., 4) ndarray
        Rows [Kp, Ki, Kd, tF].
    digits : int
        Significant digits, at least 1.

    Returns
    -------
    ndarray
        Same shape.
    """
    if digits < 1:
        msg = f"gain digits: expected at least 1 significant digit, got {digits}"
        raise ParameterError(msg)
    g = np.asarray(gains, dtype=float)
    return np.array([float(f"{v:.{digits}g}") for v in g.ravel()]).reshape(g.shape)


#: The most gain sets a grid may hold (each evaluated over every pair's frequency grid).
MAX_GRID_SETS = 5_000_000


def grid_from_mapping(data: Mapping[str, Any], *, source: str = "grid") -> dict[str, Axis]:
    """A gain grid from a TOML mapping.

    A gain grid from a TOML mapping: ``[kp] min = .., max = .., n = .., scale = "log"|"lin"``; omitted gains take the
    default axis.

    Parameters
    ----------
    data : mapping
        Gain name -> its axis table.
    source : str
        The file, for the error messages.

    Returns
    -------
    dict of str to Axis
    """
    out = dict(DEFAULT_GRID)
    for key, spec in data.items():
        if key not in GAIN_NAMES:
            msg = f"{source}: unknown gain {key!r}; expected one of {', '.join(GAIN_NAMES)}"
            raise ParameterError(msg)
        if not isinstance(spec, Mapping) or not {"min", "max", "n"} <= set(spec):
            msg = f"{source}: [{key}] needs min, max and n (and optionally scale = 'log' or 'lin')"
            raise ParameterError(msg)
        raw = [spec["min"], spec["max"]]
        if not all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in raw) \
                or not isinstance(spec["n"], int) or isinstance(spec["n"], bool):
            msg = (f"{source}: [{key}] min and max must be finite numbers and n an integer, got "
                   f"min = {spec['min']!r}, max = {spec['max']!r}, n = {spec['n']!r}")
            raise ParameterError(msg)
        lo, hi, n, scale = float(spec["min"]), float(spec["max"]), int(spec["n"]), str(spec.get("scale", "log"))
        if scale not in ("log", "lin") or n < 1 or hi < lo or lo < 0 or (scale == "log" and lo <= 0):
            msg = f"{source}: [{key}] needs 0 <= min <= max (min > 0 on a log scale), n >= 1, scale log|lin"
            raise ParameterError(msg)
        if key == "tf" and lo <= 0:
            msg = f"{source}: [tf] min must be > 0 s"
            raise ParameterError(msg)
        out[key] = Axis(lo, hi, n, scale)
    total = math.prod(a.n for a in out.values())
    if total > MAX_GRID_SETS:
        msg = (f"{source}: the grid holds {total:,} gain sets, more than {MAX_GRID_SETS:,} (a refined grid of "
               "20 x 20 x 10 x 5 finds what a finer one does: benchcal tune refines around the best sets itself)")
        raise ParameterError(msg)
    return out


def grid_sets(grid: Mapping[str, Axis]) -> np.ndarray:
    """All combinations of the grid as rows [kp, ki, kd, tf] (n_sets, 4).

    Parameters
    ----------
    grid : mapping of str to Axis
        The axes of Kp, Ki, Kd and tF.

    Returns
    -------
    (n_sets, 4) ndarray
        Rows [Kp, Ki, Kd, tF], every combination.
    """
    mesh = np.meshgrid(*(grid[k].values() for k in GAIN_NAMES), indexing="ij")
    return np.column_stack([m.ravel() for m in mesh])


def relative_margins(metrics: Mapping[str, np.ndarray], req: Requirements) -> np.ndarray:
    """(n_req, n_sets) relative margins (positive = met) of the frequency-domain requirements (``req.limits()``).

    Parameters
    ----------
    metrics : mapping of str to (n_sets,) ndarray
        :func:`pipeline.model.requirements.requirement_metrics`.
    req : Requirements
        The limits.

    Returns
    -------
    (n_req, n_sets) ndarray
    """
    return np.stack([np.asarray(a.margin_rel, dtype=float) for a in assess(metrics, req)])


def time_margins(values: Mapping[str, np.ndarray], req: Requirements) -> np.ndarray:
    """(n_time_req, n_sets) relative margins (limit - value)/limit of the time-domain requirements that are set.

    Parameters
    ----------
    values : mapping of str to (n_sets,) ndarray
        The time-domain metrics.
    req : Requirements
        The limits.

    Returns
    -------
    (n_time_req, n_sets) ndarray
    """
    rows = [(lim - np.asarray(values[m], dtype=float)) / lim for m, _, lim in req.time_limits()]
    return np.stack(rows) if rows else np.zeros((0, next(iter(values.values())).size))


#: What the tuning calibrates: the paper's bench (Table 1, identified) in its gear pairs, or a described bench
#: (``docs/bench-format.md``) in selections of its stages' gears.
LoopModel = BenchParameters | BenchModel
Gears = GearPair | StageGears


def loop_plant(params: LoopModel, gp: Gears, drive: Drive = IDEAL) -> Plant:
    """The open loop the speed PID sees, on the paper's bench or on a described one.

    :func:`~pipeline.model.frf.make_plant` on the paper's bench, :func:`~pipeline.model.benchfrf.bench_plant`
    on a described one.

    Parameters
    ----------
    params : BenchParameters or BenchModel
        The bench.
    gp : GearPair or StageGears
        Its gears (a gear pair for the paper's bench, a selection for a described one).
    drive : Drive
        The drive around the PID.

    Returns
    -------
    Plant

    Raises
    ------
    ConfigError
        Gears of the other kind.
    """
    if isinstance(params, BenchModel) and isinstance(gp, StageGears):
        return bench_plant(params.bench, dict(gp.selection), params.values, drive)
    if isinstance(params, BenchParameters) and isinstance(gp, GearPair):
        return make_plant(params, gp, drive)
    msg = f"gears {gp}: not the gears of the bench tuned (a gear pair for the paper's, a selection for a described one)"
    raise ConfigError(msg)


def loop_time_metrics(params: LoopModel, gp: Gears, gains: np.ndarray, drive: Drive = IDEAL
                      ) -> dict[str, np.ndarray]:
    """:func:`~pipeline.tune.stepresp.time_metrics` of the paper's bench (a described one has none yet).

    Parameters
    ----------
    params : BenchParameters or BenchModel
        The bench.
    gp : GearPair or StageGears
        Its gears.
    gains : (n_sets, 4) ndarray
        Rows [Kp, Ki, Kd, tF].
    drive : Drive
        The drive around the PID.

    Returns
    -------
    dict of str to (n_sets,) ndarray

    Raises
    ------
    ConfigError
        On a described bench.
    """
    if isinstance(params, BenchModel) or not isinstance(gp, GearPair):
        msg = "time-domain requirements: evaluated on the paper's bench only (a described bench has Table 2's)"
        raise ConfigError(msg)
    return time_metrics(params, gp, gains, drive=drive)


def evaluate_pairs(params: LoopModel, pairs: Sequence[Gears], gains: np.ndarray,
                   req: Requirements = TABLE2, progress: Progress | None = None, drive: Drive = IDEAL) -> np.ndarray:
    """(n_pairs, n_req, n_sets) relative margins of every gain set on every pair, rows as ``req.names()``.

    The time-domain requirements (if any are set) are evaluated only on the sets that meet every
    frequency-domain one; elsewhere their margins are nan.

    Parameters
    ----------
    params : BenchParameters or BenchModel
        The model.
    pairs : sequence of GearPair or StageGears
        The gear pairs (a described bench's selections).
    gains : (n_sets, 4) ndarray
        Rows [Kp, Ki, Kd, tF].
    req : Requirements
        The limits.
    progress : callable, optional
        ``(item, done, total)``, per pair.
    drive : Drive
        The drive the loop closes through (:mod:`pipeline.model.drive`).

    Returns
    -------
    (n_pairs, n_req, n_sets) ndarray
        Relative margins, rows ``req.names()``.
    """
    n_f = len(req.limits())
    out = np.full((len(pairs), len(req.names()), gains.shape[0]), np.nan)
    for i, gp in enumerate(pairs):
        out[i, :n_f] = relative_margins(requirement_metrics(loop_plant(params, gp, drive), gains), req)
        if req.time_limits():
            ok = np.flatnonzero(out[i, :n_f].min(axis=0) >= 0.0)
            if ok.size:
                out[i, n_f:, ok] = time_margins(loop_time_metrics(params, gp, gains[ok], drive), req).T
        if progress is not None:
            progress(str(gp), i + 1, len(pairs))
    return out


def worst_of(margins: np.ndarray) -> np.ndarray:
    """The worst relative margin over the requirements (axis -2), ignoring the ones not evaluated (nan).

    Parameters
    ----------
    margins : (..., n_req, n_sets) ndarray
        Relative margins.

    Returns
    -------
    (..., n_sets) ndarray
    """
    return np.nanmin(margins, axis=-2)


#: ``(params, pairs, gains, requirements, progress=None) -> (n_pairs, n_req, n_sets)`` relative margins.
Evaluator = Callable[..., np.ndarray]


@dataclass(frozen=True)
class PairBest:
    """The best that the grid and its refinement reach on one gear pair alone.

    ``unreachable``: each requirement that no grid set meets on this pair, with the best margin any reaches.
    """

    pair: Gears
    gains: np.ndarray
    worst_margin: float
    binding: str
    feasible: bool
    unreachable: dict[str, float]


@dataclass
class TuneResult:
    """The outcome of a calibration: the gain sets chosen, which pair uses which, and every pair's best."""

    mode: str
    pairs: list[Gears]
    requirements: Requirements
    sets: list[np.ndarray]                    # the chosen gain sets, rows [kp, ki, kd, tf]
    assignment: dict[str, int]                # pair label -> index into ``sets``
    metrics: dict[str, dict[str, float]]      # pair label -> metric -> value at its set
    margins: dict[str, dict[str, float]]      # pair label -> requirement -> relative margin at its set
    worst_margin: dict[str, float]            # pair label -> worst relative margin at its set
    best: dict[str, PairBest]                 # pair label -> the best for that pair alone
    max_sets: int
    cover_size: int                           # fewest sets that pass every feasible pair
    cover_method: str
    feasible: bool                            # every pair passes with its set
    binding: str                              # the requirement with the smallest margin at the chosen sets
    grid: dict[str, Axis]
    grid_worst: np.ndarray                    # (n_sets,) worst margin over the pairs of the grid
    grid_sets: np.ndarray
    n_evaluated: int
    notes: list[str] = field(default_factory=list)
    edges: list[str] = field(default_factory=list)

    @property
    def gains(self) -> dict[str, np.ndarray]:
        """Pair label -> the gain set it uses."""
        return {label: self.sets[i] for label, i in self.assignment.items()}

    @property
    def feasible_pairs(self) -> list[str]:
        """The pairs some gain set of the grid (or its refinement) passes."""
        return [k for k, b in self.best.items() if b.feasible]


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


@dataclass
class _Search:
    """What the refinement needs: the model, the grid, the evaluator, and the count of evaluations."""

    params: LoopModel
    pairs: list[Gears]
    req: Requirements
    grid: dict[str, Axis]
    ev: Evaluator
    rounds: int
    n_eval: int = 0
    drive: Drive = IDEAL

    def margins(self, idx: list[int], gains: np.ndarray, progress: Progress | None = None) -> np.ndarray:
        self.n_eval += gains.shape[0] * len(idx)
        pairs = [self.pairs[i] for i in idx]
        kw: dict[str, Any] = {} if self.drive.ideal else {"drive": self.drive}   # an evaluator takes a drive
        if progress is None:                  # an evaluator need not take a progress callback
            return self.ev(self.params, pairs, gains, self.req, **kw)
        return self.ev(self.params, pairs, gains, self.req, progress=progress, **kw)

    def refine(self, idx: list[int], start: np.ndarray, value: float) -> tuple[np.ndarray, float]:
        """Zoomed local grids around ``start``, maximising the worst margin over the pairs ``idx``."""
        [(best, val)] = self._refine_all(idx, [start], [value])
        return best, val

    def _refine_all(self, idx: list[int], starts: list[np.ndarray], values: list[float]
                    ) -> list[tuple[np.ndarray, float]]:
        """:meth:`refine` from each start, every start's local grid of a round evaluated in one call."""
        cur, cur_val, factor = list(starts), list(values), 1.0
        for _ in range(self.rounds):
            local = [_zoom(c, self.grid, factor) for c in cur]
            m = worst_of(self.margins(idx, np.concatenate(local))).min(axis=0)
            for s, (sets, ms) in enumerate(zip(local, np.split(m, np.cumsum([len(x) for x in local])[:-1]),
                                               strict=True)):
                j = int(np.argmax(ms))
                if ms[j] > cur_val[s]:
                    cur[s], cur_val[s] = sets[j], float(ms[j])
            factor *= 0.5
        return list(zip(cur, cur_val, strict=True))

    def best_of(self, idx: list[int], objective: np.ndarray, sets: np.ndarray, starts: int
                ) -> tuple[np.ndarray, float]:
        """The best of the ``starts`` best grid sets after refinement (the first of equals)."""
        top = np.argsort(-objective)[:starts]
        refined = self._refine_all(idx, [sets[k] for k in top], [float(objective[k]) for k in top])
        return refined[int(np.argmax([v for _, v in refined]))]


def _pair_best(search: _Search, i: int, margins: np.ndarray, sets: np.ndarray, starts: int) -> PairBest:
    names = search.req.names()
    gains, val = search.best_of([i], worst_of(margins), sets, starts)
    at = search.margins([i], gains[None, :])[0, :, 0]
    if np.isnan(at).any():
        # the time-domain requirements the search leaves out where a frequency-domain one fails, evaluated at
        # the best: a pair no set meets is told its real worst margin and what binds there
        full = all_margins(search.params, search.pairs[i], gains[None, :], search.req)[:, 0]
        at = np.where(np.isnan(at), full, at)
        val = min(val, float(np.nanmin(at)))
    binding = names[int(np.nanargmin(at))]
    reach = np.nanmax(np.where(np.isnan(margins), -np.inf, margins), axis=1)
    reach = np.maximum(reach, np.nan_to_num(at, nan=-np.inf))
    unreachable = {n: float(r) for n, r in zip(names, reach, strict=True) if r < 0}
    return PairBest(search.pairs[i], gains, val, binding, val >= 0.0, unreachable)


def _edges(sets: list[np.ndarray], grid: Mapping[str, Axis]) -> list[str]:
    """A note for every chosen gain on the edge of its grid axis (kd = 0 is a natural bound, not an edge)."""
    out = []
    for k, g in enumerate(sets):
        for j, key in enumerate(GAIN_NAMES):
            ax = grid[key]
            if ax.n == 1 or ax.hi == ax.lo:
                continue
            for bound, side in ((ax.lo, "lower"), (ax.hi, "upper")):
                if key == "kd" and side == "lower" and bound == 0.0:
                    continue
                if math.isclose(g[j], bound, rel_tol=1e-9, abs_tol=1e-12):
                    out.append(f"set {k + 1}: {key} = {g[j]:.4g} sits on the grid's {side} bound; the optimum may "
                               f"lie beyond it (widen the grid: --widen, or a --grid file)")
    return out


def widen_grid(grid: Mapping[str, Axis], sets: list[np.ndarray]) -> tuple[dict[str, Axis], list[str]]:
    """The grid extended by half its points beyond every bound a chosen gain sits on, and what changed.

    Parameters
    ----------
    grid : mapping of str to Axis
        The grid.
    sets : list of (4,) ndarray
        The chosen gain sets.

    Returns
    -------
    grid : dict of str to Axis
    changed : list of str
        What was widened, in words.
    """
    out, changed = dict(grid), []
    for j, key in enumerate(GAIN_NAMES):
        ax = grid[key]
        if ax.n == 1 or ax.hi == ax.lo:
            continue
        add = max(2, ax.n // 2)
        lo, hi, n = ax.lo, ax.hi, ax.n
        on_lo = any(math.isclose(g[j], ax.lo, rel_tol=1e-9) for g in sets) and not (key == "kd" and ax.lo == 0.0)
        on_hi = any(math.isclose(g[j], ax.hi, rel_tol=1e-9) for g in sets)
        step = (ax.hi / ax.lo) ** (1.0 / (ax.n - 1)) if ax.scale == "log" else (ax.hi - ax.lo) / (ax.n - 1)
        if on_lo:
            lo = ax.lo / step**add if ax.scale == "log" else max(0.0 if key == "kd" else 1e-9, ax.lo - step * add)
            n += add
        if on_hi:
            hi = ax.hi * step**add if ax.scale == "log" else ax.hi + step * add
            n += add
        if (lo, hi) != (ax.lo, ax.hi):
            out[key] = Axis(lo, hi, n, ax.scale)
            changed.append(f"{key} [{ax.lo:.4g}, {ax.hi:.4g}] -> [{lo:.4g}, {hi:.4g}]")
    return out, changed


def _choose(search: _Search, table: np.ndarray, cand: np.ndarray, limit: int, sets: np.ndarray, starts: int
            ) -> tuple[list[np.ndarray], Cover]:
    """The gain sets for ``limit`` drive parameter sets: a minimum cover of the feasibility table, each refined."""
    everyone = list(range(len(search.pairs)))
    passes = table >= 0.0
    cover = min_cover(passes, limit, score=np.where(passes, table, np.inf).min(axis=0))
    if not cover.columns:                       # nothing is feasible: the set that fails least, over all pairs
        g, _ = search.best_of(everyone, table[:, : sets.shape[0]].min(axis=0), sets, starts)
        return [g], cover
    cols = list(cover.columns)
    sub = np.where(passes[:, cols], table[:, cols], -np.inf)
    owner = np.argmax(sub, axis=1)
    chosen = []
    for k, c in enumerate(cols):
        group = [i for i in everyone if cover.covered[i] and owner[i] == k]
        g, _ = search.refine(group, cand[c], float(table[group, c].min())) if group else (cand[c], 0.0)
        chosen.append(g)
    return chosen, cover


#: What the note on the pairs no gain set of the grid meets says (``benchcal tune`` prints them pair by pair).
INFEASIBLE_NOTE = "cannot meet every requirement with any gain set of the grid"


def tune(params: LoopModel, pairs: Sequence[Gears], *, mode: str = "robust", max_sets: int | None = None,
         requirements: Requirements = TABLE2, grid: Mapping[str, Axis] | None = None,
         evaluator: Evaluator | None = None, refine_rounds: int = 3, starts: int = 4, widen: int = 0,
         digits: int = GAIN_DIGITS, progress: Progress | None = None, drive: Drive = IDEAL) -> TuneResult:
    """Calibrate the M2 speed PID by brute force plus local refinement, for a drive with ``max_sets`` gain sets.

    Parameters
    ----------
    params : BenchParameters or BenchModel
        Bench model (Table 1 or identified), or a described bench (its frequency-domain requirements).
    pairs : sequence of GearPair or StageGears
        Gear pairs the requirements must hold on (one for ``single``); a described bench's selections.
    mode : {"single", "robust", "scheduled"}
        ``robust``: one gain set (``max_sets`` = 1); ``scheduled``: each pair its own best set.
    max_sets : int, optional
        The fewest gain sets, at most this many, that together pass every feasible pair (a minimum set
        cover of the grid's feasibility table, :mod:`pipeline.tune.cover`); overrides the mode's count.
    requirements : Requirements
        Table 2 and any time-domain limits.
    grid : dict of Axis, optional
        Default :data:`DEFAULT_GRID`.
    evaluator : callable, optional
        ``(params, pairs, gains, requirements, progress=None) -> (n_pairs, n_req, n_sets)`` margins; default
        :func:`evaluate_pairs` in this process (the CLI passes a parallel one).
    refine_rounds, starts : int
        Local zoom rounds, and how many of the best grid sets start one.
    widen : int
        Rounds of widening the grid where a chosen gain sits on its edge (:func:`widen_grid`).
    digits : int
        The drive's parameter resolution in significant digits: the chosen sets are rounded to it
        (:func:`round_gains`) before their margins are evaluated, so that every margin reported is the one of
        the gains the drive is given.
    progress : callable, optional
        ``(item, done, total)``, called as the grid's gear pairs and the refinements finish.
    drive : Drive
        The drive the loop closes through (:mod:`pipeline.model.drive`); the evaluator is given it.

    Returns
    -------
    TuneResult
        The chosen sets (rows [Kp, Ki, Kd, tF]), the pair each serves, every pair's worst relative margin and
        best alone, the binding requirements, notes.
    """
    _check_mode(mode, pairs)
    g = dict(DEFAULT_GRID if grid is None else grid)
    search = _Search(params, list(pairs), requirements, g, evaluator or evaluate_pairs, refine_rounds, drive=drive)
    everyone = list(range(len(pairs)))
    sets = grid_sets(g)
    margins = search.margins(everyone, sets, None if progress is None else
                             lambda n, d, t: progress(f"grid {n}", d, t))
    best = _best_per_pair(search, search.pairs, margins, sets, starts, progress)
    own = np.array([b.gains for b in best.values()])
    table = np.concatenate([worst_of(margins), worst_of(search.margins(everyone, own))], axis=1)
    cand = np.concatenate([sets, own])
    limit = max_sets if max_sets is not None else (len(pairs) if mode == "scheduled" else 1)
    if mode == "scheduled" and max_sets is None:
        chosen, cover = list(own), min_cover(table >= 0.0, len(pairs))
    else:
        chosen, cover = _choose(search, table, cand, limit, sets, starts)
    raw = chosen                                # the grid's edges are judged on the values searched
    chosen = list(round_gains(np.array(chosen), digits))
    res = _result(search, mode, best, chosen, cover, limit, scheduled=mode == "scheduled" and max_sets is None)
    res.edges = _edges(raw, search.grid)
    res.grid_sets = sets
    res.grid_worst = worst_of(margins)[[i for i, b in enumerate(best.values()) if b.feasible] or everyone].min(axis=0)
    if widen > 0 and res.edges:
        wider, changed = widen_grid(g, raw)
        if changed:
            out = tune(params, pairs, mode=mode, max_sets=max_sets, requirements=requirements, grid=wider,
                       evaluator=evaluator, refine_rounds=refine_rounds, starts=starts, widen=widen - 1,
                       digits=digits, progress=progress, drive=drive)
            out.notes.insert(0, "grid widened where a chosen gain sat on its edge: " + "; ".join(changed))
            out.n_evaluated += search.n_eval
            return out
    return res


def _check_mode(mode: str, pairs: Sequence[Gears]) -> None:
    """Raise ParameterError for an unknown mode, no gear pair, or ``single`` on other than one pair."""
    if mode not in MODES:
        msg = f"mode: expected one of {', '.join(MODES)}, got {mode!r}"
        raise ParameterError(msg)
    if not pairs:
        msg = "gears: no gear pair to tune on"
        raise ParameterError(msg)
    if mode == "single" and len(pairs) != 1:
        msg = f"mode 'single' tunes one gear pair, got {len(pairs)}; use robust or scheduled"
        raise ParameterError(msg)


def _best_per_pair(search: _Search, pairs: list[Gears], margins: np.ndarray, sets: np.ndarray, starts: int,
                   progress: Progress | None) -> dict[str, PairBest]:
    """Each pair's best gain set alone, refined from its ``starts`` best grid sets (margins: pairs x req x sets)."""
    best: dict[str, PairBest] = {}
    for i, gp in enumerate(pairs):
        best[str(gp)] = _pair_best(search, i, margins[i], sets, starts)
        if progress is not None:
            progress(f"best on {gp}", i + 1, len(pairs))
    return best


def _result(search: _Search, mode: str, best: dict[str, PairBest], chosen: list[np.ndarray], cover: Cover,
            limit: int, *, scheduled: bool) -> TuneResult:
    """Assign every pair its set (its own when scheduled, else the chosen set that passes it best) and report."""
    req, pairs = search.req, search.pairs
    names = req.names()
    at = np.stack([all_margins(search.params, gp, np.array(chosen), req, search.drive) for gp in pairs])
    w = worst_of(at)
    assign = list(range(len(pairs))) if scheduled else [int(np.argmax(w[i])) for i in range(len(pairs))]
    metrics, marg, worst = {}, {}, {}
    for i, gp in enumerate(pairs):
        k = assign[i]
        vals = requirement_metrics(loop_plant(search.params, gp, search.drive), chosen[k][None, :])
        if isinstance(search.params, BenchParameters):
            vals.update(loop_time_metrics(search.params, gp, chosen[k][None, :], search.drive))
        metrics[str(gp)] = {m: float(v[0]) for m, v in vals.items()}
        marg[str(gp)] = {n: float(at[i, r, k]) for r, n in enumerate(names)}
        worst[str(gp)] = float(w[i, k])
    flat = [(v, n) for d in marg.values() for n, v in d.items()]
    for i, gp in enumerate(pairs):              # a shared set's refinement may beat a pair's own local search
        k = int(np.argmax(w[i]))
        b = best[str(gp)]
        if w[i, k] > b.worst_margin:
            best[str(gp)] = replace(b, gains=chosen[k], worst_margin=float(w[i, k]), feasible=bool(w[i, k] >= 0),
                                    binding=names[int(np.nanargmin(at[i, :, k]))])
    infeasible = [b for b in best.values() if not b.feasible]
    notes = []
    if infeasible:
        notes.append(f"{len(infeasible)} of {len(pairs)} gear pairs {INFEASIBLE_NOTE}: "
                     + "; ".join(_why(b) for b in infeasible))
    if cover.minimal > limit:
        failing = [str(gp) for i, gp in enumerate(pairs) if best[str(gp)].feasible and w[i, assign[i]] < 0]
        notes.append(f"passing every feasible pair needs {cover.minimal} gain sets; with {limit}, these feasible "
                     f"pairs fail: {', '.join(failing)}")
    return TuneResult(mode=mode, pairs=list(pairs), requirements=req, sets=chosen,
                      assignment={str(gp): assign[i] for i, gp in enumerate(pairs)}, metrics=metrics, margins=marg,
                      worst_margin=worst, best=best, max_sets=limit, cover_size=cover.minimal,
                      cover_method=cover.method, feasible=min(worst.values()) >= 0.0, binding=min(flat)[1],
                      grid=search.grid, grid_worst=np.zeros(0), grid_sets=np.zeros((0, 4)),
                      n_evaluated=search.n_eval, notes=notes, edges=[])


def _why(b: PairBest) -> str:
    """Why a pair is infeasible: the requirements no grid set meets (with the best margin), or that none meets all."""
    if b.unreachable:
        return f"{b.pair} ({', '.join(f'{n} at best {v:+.3g}' for n, v in b.unreachable.items())})"
    return f"{b.pair} (each requirement alone can be met, not all at once: best worst margin {b.worst_margin:+.3g}, " \
           f"binding {b.binding})"


def all_margins(params: LoopModel, gp: Gears, gains: np.ndarray, req: Requirements,
                drive: Drive = IDEAL) -> np.ndarray:
    """(n_req, n_sets) relative margins of every requirement (time-domain ones on every set), rows ``req.names()``.

    Parameters
    ----------
    params : BenchParameters or BenchModel
        The model.
    gp : GearPair or StageGears
        The gear pair (a described bench's selection).
    gains : (n_sets, 4) ndarray
        Rows [Kp, Ki, Kd, tF].
    req : Requirements
        The limits.
    drive : Drive
        The drive the loop closes through.

    Returns
    -------
    (n_req, n_sets) ndarray
    """
    freq = relative_margins(requirement_metrics(loop_plant(params, gp, drive), gains), req)
    if not req.time_limits():
        return freq
    return np.concatenate([freq, time_margins(loop_time_metrics(params, gp, gains, drive), req)])


def margins_each(params_each: Sequence[BenchParameters], gp: GearPair, gains: np.ndarray, req: Requirements,
                 drive: Drive = IDEAL) -> np.ndarray:
    """(n_params, n_req, n_sets): :func:`all_margins` at each of several parameter sets (draws of the damping).

    The frequency-domain metrics of every (parameter set, gain set) are one vectorised evaluation
    (:func:`~pipeline.model.requirements.requirement_metrics_each`) instead of a call per parameter set.

    Parameters
    ----------
    params_each : sequence of BenchParameters
        The parameter sets.
    gp : GearPair
        The gear pair.
    gains : (n_sets, 4) ndarray
        Rows [Kp, Ki, Kd, tF].
    req : Requirements
        The limits.
    drive : Drive
        The drive the loop closes through.

    Returns
    -------
    (n_params, n_req, n_sets) ndarray
    """
    n_sets = gains.shape[0]
    plants = [make_plant(p, gp, drive) for p in params_each]
    rows = requirement_metrics_each([pl for pl in plants for _ in range(n_sets)], np.tile(gains, (len(plants), 1)))
    freq = relative_margins(rows, req).reshape(-1, len(plants), n_sets).transpose(1, 0, 2)
    if not req.time_limits():
        return freq
    return np.concatenate([freq, np.stack([time_margins(time_metrics(p, gp, gains, drive=drive), req)
                                           for p in params_each])], axis=1)
