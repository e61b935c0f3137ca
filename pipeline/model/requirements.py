"""Requirement metrics of Table 2 for one or many PID gain sets, and their assessment against limits.

Metrics (all from the closed-loop FRFs of Eq. 12-13):

- ``G6_RST_peak``, ``G4_RST_peak``: max |G| (dimensionless);
- ``G6_RST_bandwidth_hz``: the first frequency where |G6_RST| falls below -3 dB (1/sqrt 2) [Hz];
- ``G6_DR_band_low_hz``, ``G6_DR_band_high_hz``, ``G6_DR_band_width_hz``: the half-power band around the
  main peak of |G6_DR|, where |G| >= peak/sqrt 2 [Hz];
- ``G6_DR_peak``: max |G6_DR| [(rad/s)/(N m)].

The curves are sampled on a log grid joined with the open-loop modal frequencies (the lightly damped
modes near 58 Hz and 100 Hz are narrower than any practical grid), then every peak is refined by a
golden-section search inside its grid bracket (finished by one parabolic step) and every crossing by
bisection, all vectorised over gain sets: a finer grid cannot raise a peak by more than round-off.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from pipeline.errors import ParameterError
from pipeline.model.drive import IDEAL, Drive
from pipeline.model.frf import (
    CURVE_CHANNELS,
    Plant,
    closed_loop_curve,
    loop_terms,
    pid_response,
    pulse_values,
    sampled_terms,
)


@dataclass(frozen=True)
class Metric:
    """One requirement metric: what it is, in which unit, how it is measured and how a figure draws its limit.

    This table (:data:`METRIC_TABLE`) is the one place a metric is declared; the requirement keys of
    :class:`Requirements`, :data:`METRICS`, :data:`METRIC_UNITS`, the limits a figure draws and the docs' list
    follow it (``tests/test_requirements.py`` checks that they agree).

    Attributes
    ----------
    name : str
        The metric, ``FRF_quantity[_unit]``.
    unit : str
        Its unit ("-" for a ratio of magnitudes).
    curve : str
        The FRF it is measured on (``G6_RST``, ...), or the time response (``step``: theta6' after a reference
        step; ``disturbance``: after a T1 step).
    measured : str
        How, in a few words.
    kind : {"max", "min"} or None
        The requirement a limit puts on it (the key is ``name_kind``); None: a metric without a requirement.
    table2 : float or None
        Table 2's limit, the default; None: no default (an optional time-domain limit).
    drawn : {"level", "band"} or None
        How a figure of ``curve`` draws the limit: ``level``, a horizontal line at |G| = limit on the
        magnitude; ``band``, the half-power band shaded with its width's limit in the legend; None: not drawn.
    """

    name: str
    unit: str
    curve: str
    measured: str
    kind: str | None = None
    table2: float | None = None
    drawn: str | None = None

    @property
    def key(self) -> str | None:
        """The requirement's key (``G6_RST_peak_max``), or None for a metric without a requirement."""
        return None if self.kind is None else f"{self.name}_{self.kind}"

    @property
    def time_domain(self) -> bool:
        """Whether it is measured on a time response (a simulation), not on an FRF."""
        return self.curve in ("step", "disturbance")


#: Every requirement metric, frequency domain (Table 2, measured on the closed-loop FRFs) first.
METRIC_TABLE: tuple[Metric, ...] = (
    Metric("G6_RST_peak", "-", "G6_RST", "the largest magnitude of G6_RST", "max", 1.3, "level"),
    Metric("G4_RST_peak", "-", "G4_RST", "the largest magnitude of G4_RST", "max", 1.5, "level"),
    Metric("G6_RST_bandwidth_hz", "Hz", "G6_RST", "the lowest frequency where G6_RST falls to -3 dB", "min", 2.0),
    Metric("G6_DR_band_low_hz", "Hz", "G6_DR", "the lower edge of the half-power band around the main peak"),
    Metric("G6_DR_band_high_hz", "Hz", "G6_DR", "the upper edge of that band"),
    Metric("G6_DR_band_width_hz", "Hz", "G6_DR", "the width of that band", "max", 4.0, "band"),
    Metric("G6_DR_peak", "(rad/s)/(N m)", "G6_DR", "the largest magnitude of G6_DR", "max", 0.25, "level"),
    Metric("step_overshoot_pct", "%", "step", "the overshoot of theta6' over its final value", "max"),
    Metric("step_rise_time_s", "s", "step", "the 10-90 % rise time of theta6'", "max"),
    Metric("step_settling_time_s", "s", "step", "the time theta6' takes to stay within 2 % of its final value",
           "max"),
    Metric("dist_peak_deviation_pct", "% of the speed", "disturbance", "the largest deviation of theta6'", "max"),
    Metric("dist_recovery_time_s", "s", "disturbance", "the time until theta6' is back inside the band", "max"),
)
METRIC_BY_NAME: dict[str, Metric] = {m.name: m for m in METRIC_TABLE}
#: The frequency-domain metrics, which :func:`requirement_metrics` evaluates.
METRICS: tuple[str, ...] = tuple(m.name for m in METRIC_TABLE if not m.time_domain)
METRIC_UNITS: dict[str, str] = {m.name: m.unit for m in METRIC_TABLE}
#: The closed-loop curves the frequency-domain metrics are measured on.
_FREQUENCY_CURVES: tuple[str, ...] = tuple(dict.fromkeys(m.curve for m in METRIC_TABLE if not m.time_domain))


def limit_lines(curve: str, limits: Mapping[str, float | None]) -> list[tuple[float, str, str]]:
    """The limits a figure of FRF ``curve`` draws on its magnitude: (|G| value, label, style) each.

    ``limits``: the requirements in force, by key (a missing key: Table 2's).  ``level`` limits are drawn at
    their value (style ``limit``); the -3 dB line of a bandwidth requirement on ``curve`` at 1/sqrt(2)
    (style ``-3dB``).

    Parameters
    ----------
    curve : str
        The FRF (``G6_RST``, ``G4_RST``, ``G6_DR``, ``G4_DR``).
    limits : mapping of str to float or None
        Requirement key -> limit.

    Returns
    -------
    list of (float, str, str)
    """
    out = []
    for m in METRIC_TABLE:
        if m.curve != curve or m.key is None:
            continue
        if m.drawn == "level":
            value = limits.get(m.key, m.table2)
            if value is not None:
                out.append((float(value), "peak limit", "limit"))
        elif m.name.endswith("_bandwidth_hz"):
            out.append((1.0 / math.sqrt(2.0), "-3 dB (bandwidth)", "-3dB"))
    return out


_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0
_PEAK_ITER = 14          # golden steps: the bracket shrinks by 0.618**14 = 1.2e-3, then one parabolic step
_BISECT_ITER = 28       # bracket shrinks by 2**-28 = 4e-9 (of a 1.8 % grid step: 7e-11 in frequency)
_CANDIDATES = 3          # grid local maxima refined per curve and gain set
_CHUNK = 2048            # gain sets per vectorised block (fewer, larger numpy calls: 26 % faster than 512)
_ROWS_CHUNK = 128        # rows per block when each has its own plant (its grid is (rows, n_f, 2n) floats)


@dataclass(frozen=True, slots=True)
class Requirements:
    """Limits of Table 2 (TOML keys are the attribute names).

    Attributes
    ----------
    G6_RST_peak_max : float
        Upper limit of max |G6_RST| (-).
    G4_RST_peak_max : float
        Upper limit of max |G4_RST| (-).
    G6_RST_bandwidth_hz_min : float
        Lower limit of the -3 dB bandwidth of G6_RST [Hz].
    G6_DR_band_width_hz_max : float
        Upper limit of the half-power band width of G6_DR [Hz].
    G6_DR_peak_max : float
        Upper limit of max |G6_DR| [(rad/s)/(N m)].
    step_overshoot_pct_max, step_rise_time_s_max, step_settling_time_s_max : float or None
        Optional limits on the reference step of theta6' in the Fig. 24 check: overshoot [%], 10-90 % rise
        time [s], 2 % settling time [s] (:mod:`pipeline.tune.stepresp`).  None: not required.
    dist_peak_deviation_pct_max, dist_recovery_time_s_max : float or None
        Optional limits on the T1 step of the same check: the largest speed deviation [% of the speed] and
        the time until the speed is back inside the band [s].
    """

    G6_RST_peak_max: float = 1.3
    G4_RST_peak_max: float = 1.5
    G6_RST_bandwidth_hz_min: float = 2.0
    G6_DR_band_width_hz_max: float = 4.0
    G6_DR_peak_max: float = 0.25
    step_overshoot_pct_max: float | None = None
    step_rise_time_s_max: float | None = None
    step_settling_time_s_max: float | None = None
    dist_peak_deviation_pct_max: float | None = None
    dist_recovery_time_s_max: float | None = None

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if v is None and f.name in _TIME_FIELDS:
                continue
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v <= 0:
                msg = f"requirement {f.name!r}: expected a positive number, got {v!r}"
                raise ParameterError(msg)
            object.__setattr__(self, f.name, float(v))

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], *, source: str = "requirements") -> Requirements:
        """Build from a mapping; omitted keys take Table 2 values, unknown keys are an error.

        Parameters
        ----------
        data : mapping
            Requirement key -> limit (``G6_RST_peak_max``, ...).
        source : str
            The file, for the error messages.

        Returns
        -------
        Requirements

        Raises
        ------
        ParameterError
            An unknown key, or a limit that is not a positive number.
        """
        known = [f.name for f in fields(cls)]
        unknown = sorted(set(data) - set(known))
        if unknown:
            msg = f"{source}: unknown requirement {unknown[0]!r}; expected one of {', '.join(known)}"
            raise ParameterError(msg)
        try:
            return cls(**dict(data))
        except ParameterError as err:
            msg = f"{source}: {err}"
            raise ParameterError(msg) from None

    def limits(self) -> list[tuple[str, str, float]]:
        """(metric, 'max'|'min', limit) for every frequency-domain requirement (Table 2).

        Returns
        -------
        list of (str, str, float)
            The limit in the metric's unit (:data:`METRIC_UNITS`).
        """
        return [(*split_requirement(f.name), getattr(self, f.name)) for f in fields(self) if f.name not in _TIME_FIELDS]

    def time_limits(self) -> list[tuple[str, str, float]]:
        """(metric, 'max', limit) for every time-domain requirement that is set.

        Returns
        -------
        list of (str, str, float)
        """
        return [(*split_requirement(name), getattr(self, name)) for name in _TIME_FIELDS
                if getattr(self, name) is not None]

    def frequency_only(self) -> Requirements:
        """These requirements without their time-domain limits (Table 2's part)."""
        none: dict[str, Any] = dict.fromkeys(_TIME_FIELDS)
        return replace(self, **none)

    def names(self) -> list[str]:
        """Every requirement's name (``metric_kind``), frequency-domain first: the rows of a margin table.

        Returns
        -------
        list of str
        """
        return [f"{m}_{k}" for m, k, _ in (*self.limits(), *self.time_limits())]


_TIME_FIELDS = tuple(m.key for m in METRIC_TABLE if m.time_domain and m.key is not None)


def split_requirement(name: str) -> tuple[str, str]:
    """A requirement's name as (metric, kind): ``G6_RST_peak_max`` -> (``G6_RST_peak``, ``max``).

    Parameters
    ----------
    name : str
        ``<metric>_<kind>``, as :meth:`Requirements.names` gives it.

    Returns
    -------
    (str, str)
    """
    metric, _, kind = name.rpartition("_")
    return metric, kind


TABLE2 = Requirements()


@dataclass(frozen=True, eq=False)
class Assessment:
    """One requirement evaluated: the metric value, its limit and the margin (positive = met).

    ``margin`` is in the metric's unit (limit - value for a maximum, value - limit for a minimum);
    ``margin_rel`` is ``margin / limit``.  Arrays for a batch of gain sets, floats for one.
    """

    metric: str
    kind: str
    limit: float
    value: np.ndarray
    margin: np.ndarray
    margin_rel: np.ndarray
    passed: np.ndarray


def margin(value: Any, limit: float, kind: str) -> Any:
    """A requirement's margin in the metric's unit: limit - value for a maximum, value - limit for a minimum.

    Parameters
    ----------
    value : float or ndarray
        The metric.
    limit : float
        The requirement's limit, in the metric's unit.
    kind : {"max", "min"}
        Which side is met.

    Returns
    -------
    float or ndarray
        Positive when met, in the metric's unit.
    """
    return limit - value if kind == "max" else value - limit


def assess(metrics: Mapping[str, np.ndarray], requirements: Requirements = TABLE2) -> list[Assessment]:
    """Compare metric values with the limits of ``requirements``.

    Parameters
    ----------
    metrics : mapping of str to ndarray
        Metric -> values (n_sets,), as :func:`requirement_metrics` gives them.
    requirements : Requirements
        The limits.

    Returns
    -------
    list of Assessment
        One per frequency-domain requirement: values, limit, margin, relative margin, passed (each (n_sets,)).
    """
    out = []
    for metric, kind, limit in requirements.limits():
        v = np.asarray(metrics[metric], dtype=float)
        m = margin(v, limit, kind)
        out.append(Assessment(metric, kind, limit, v, m, m / limit, m >= 0.0))
    return out


def worst_margin(assessments: list[Assessment]) -> np.ndarray:
    """The smallest relative margin over the requirements (per gain set).

    Parameters
    ----------
    assessments : list of Assessment
        From :func:`assess`.

    Returns
    -------
    (n_sets,) ndarray
    """
    return np.min(np.stack([np.asarray(a.margin_rel, dtype=float) for a in assessments]), axis=0)


def metric_grid(plant: Plant, f_min: float = 0.05, f_max: float = 300.0, points: int = 500) -> np.ndarray:
    """Angular-frequency grid [rad/s] used for the metrics: log grid plus the open-loop modal frequencies.

    Parameters
    ----------
    plant : Plant
        The plant of a gear pair.
    f_min, f_max : float
        The log grid's ends [Hz].
    points : int
        Its points.

    Returns
    -------
    (n,) ndarray
        [rad/s], sorted.
    """
    f = np.geomspace(f_min, f_max, points)
    extra = plant.ol_freq_hz[(plant.ol_freq_hz > f_min) & (plant.ol_freq_hz < f_max)]
    return 2.0 * np.pi * np.unique(np.concatenate([f, extra]))


@dataclass(frozen=True)
class _Bench:
    """The plant(s) a block of rows is evaluated on, in the real arithmetic of the metrics.

    Every array has a leading axis of 1 (one plant shared by every row, the gain sets of a grid) or of
    the rows (row i on its own plant: Monte Carlo draws of the parameters).
    """

    lr: np.ndarray                  # (p, n) real parts of the poles [rad/s]
    li: np.ndarray                  # (p, n) imaginary parts [rad/s]
    M: dict[str, np.ndarray]        # curve name -> (p, 2n, 2c): [Re, Im] of 1/(jw - lam) -> [Re P, Im P] per channel
    tau2: np.ndarray                # (p, 1) speed ratio of the second stage
    drive: Drive = IDEAL            # the drive the loop closes through (one for every plant)
    pulse: tuple[np.ndarray, ...] | None = None   # a sampled loop's PulseForms stacked: mu, g0, g1 (p, ...)

    @classmethod
    def of(cls, plants: Sequence[Plant]) -> _Bench:
        """The plants stacked (each must have as many poles as the first)."""
        lam = np.stack([p.modal.lam for p in plants])
        R = np.stack([p.modal.R for p in plants])                # (p, 2, 2, n)
        n = lam.shape[1]
        M = {}
        for name in _FREQUENCY_CURVES:
            m = np.empty((len(plants), 2 * n, 2 * len(CURVE_CHANNELS[name])))
            for c, (o, i) in enumerate(CURVE_CHANNELS[name]):
                r = R[:, o, i, :]
                m[:, :n, 2 * c], m[:, n:, 2 * c] = r.real, -r.imag
                m[:, :n, 2 * c + 1], m[:, n:, 2 * c + 1] = r.imag, r.real
            M[name] = m
        drives = {p.drive for p in plants}
        if len(drives) > 1:
            msg = "plants: every plant of one evaluation must close its loop through the same drive"
            raise ParameterError(msg)
        pulse = None
        if plants[0].drive.sampled:
            forms = [p.pulse for p in plants]
            if any(f is None or f.mu.shape != forms[0].mu.shape for f in forms):   # type: ignore[union-attr]
                msg = "plants: a sampled loop's plants must each have its pulse form, of one pole count"
                raise ParameterError(msg)
            pulse = tuple(np.stack([getattr(f, k) for f in forms]) for k in ("mu", "g0", "g1"))
        return cls(lam.real, lam.imag, M, np.array([[p.tau2] for p in plants]), plants[0].drive, pulse)

    def _pulse(self, omega: np.ndarray) -> np.ndarray:
        """The stacked pulse forms (:class:`~pipeline.model.frf.PulseForm`) at ``omega`` -> (2, rows, k)."""
        assert self.pulse is not None
        mu, g0, g1 = self.pulse
        return pulse_values(mu, g0, g1, self.drive.delay_samples()[0], self.drive.sample_time_s, omega)

    def curves(self, gains: np.ndarray, names: tuple[str, ...], omega: np.ndarray) -> list[np.ndarray]:
        """|closed-loop curves ``names``| (rows, k) at angular frequencies ``omega`` (rows or 1, k) [rad/s]."""
        lr = self.lr[:, None, :]
        d = omega[..., None] - self.li[:, None, :]
        inv = 1.0 / (lr * lr + d * d)
        T = np.concatenate([-lr * inv, -d * inv], axis=-1)    # [Re, Im] of 1/(jw - lam), (rows, k, 2n)
        L = None
        if self.drive.ideal:
            Cs, Cref = pid_response(gains, omega), None
        elif self.drive.sampled:
            Cs, Cref, L = sampled_terms(gains, omega, self.drive, self._pulse(omega))
        else:
            Cs, Cref = loop_terms(gains, omega, self.drive)
        out = []
        for name in names:
            M = self.M[name]
            # one real product for every channel: columns [Re P, Im P] per channel
            PQ = (T.reshape(-1, T.shape[-1]) @ M[0]).reshape(*T.shape[:-1], M.shape[-1]) if M.shape[0] == 1 \
                else T @ M
            P = [PQ[..., 2 * c] + 1j * PQ[..., 2 * c + 1] for c in range(M.shape[-1] // 2)]
            out.append(np.abs(closed_loop_curve(name, P, Cs, self.tau2, Cref, L)))
        return out

    def curve(self, gains: np.ndarray, name: str, omega: np.ndarray) -> np.ndarray:
        """|closed-loop curve ``name``| (rows, k) at angular frequencies ``omega`` (rows or 1, k) [rad/s]."""
        return self.curves(gains, (name,), omega)[0]


def _take(w: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """``w`` (rows or 1, n_f) at per-row grid indices ``idx`` (rows, k) -> (rows, k)."""
    return np.take_along_axis(w, idx, axis=1)


def _at(w: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """``w`` (rows or 1, n_f) at one grid index per row (rows,) -> (rows,)."""
    return np.take_along_axis(w, idx[:, None], axis=1)[:, 0]


def _grid_extrema(z: np.ndarray, allowed: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """The grid indices of the highest local maxima of each row of ``z`` (n_sets, n_f), at most ``_CANDIDATES``.

    Returns the indices (n_sets, k) and whether each exists (a row may have fewer maxima, or none ``allowed``).
    """
    n_sets, n_f = z.shape
    ok = np.ones((n_sets, n_f), dtype=bool)
    ok[:, 1:] &= z[:, 1:] >= z[:, :-1]
    ok[:, :-1] &= z[:, :-1] >= z[:, 1:]
    if allowed is not None:
        ok &= allowed
    k = min(_CANDIDATES, n_f)
    # the k highest local extrema of each row: sort the (few) extrema by row, then by value
    rows, cols = np.nonzero(ok)
    vals = z[rows, cols]
    order = np.lexsort((-vals, rows))
    rows, cols = rows[order], cols[order]
    first = np.searchsorted(rows, np.arange(n_sets))
    rank = np.arange(rows.size) - first[rows]
    keep = rank < k
    cand = np.zeros((n_sets, k), dtype=np.intp)
    exists = np.zeros((n_sets, k), dtype=bool)
    cand[rows[keep], rank[keep]] = cols[keep]
    exists[rows[keep], rank[keep]] = True
    return cand, exists


def _refine_candidates(bench: _Bench, gains: np.ndarray, name: str, w: np.ndarray, mag: np.ndarray,
                       sign: float = 1.0, allowed: np.ndarray | None = None
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Refine the highest grid maxima (``sign`` = 1) or the lowest minima (-1) of each row of ``mag``.

    Candidates are the grid's local extrema (where ``allowed``, if given); each is refined by a
    golden-section search inside its grid bracket and a final parabolic step.
    Returns, per row and candidate (n_sets, k), the
    refined value (of |G|, not signed), its angular frequency and the candidate's grid index; candidates
    that do not exist have value nan.
    """
    n_f = mag.shape[1]
    z = sign * mag
    cand, exists = _grid_extrema(z, allowed)
    if not exists.any():
        return np.full(cand.shape, np.nan), _take(w, cand), cand
    a = _take(w, np.maximum(cand - 1, 0))
    b = _take(w, np.minimum(cand + 1, n_f - 1))
    c = b - _GOLDEN * (b - a)
    d = a + _GOLDEN * (b - a)
    fc = sign * bench.curve(gains, name, c)
    fd = sign * bench.curve(gains, name, d)
    for _ in range(_PEAK_ITER):
        go_right = fc < fd
        a = np.where(go_right, c, a)
        b = np.where(go_right, b, d)
        c_new = np.where(go_right, d, b - _GOLDEN * (b - a))
        d_new = np.where(go_right, a + _GOLDEN * (b - a), c)
        f_new = sign * bench.curve(gains, name, np.where(go_right, d_new, c_new))
        fc, fd = np.where(go_right, fd, f_new), np.where(go_right, f_new, fc)
        c, d = c_new, d_new
    # a parabola through c, the midpoint m and d, and the curve at its vertex: near a smooth maximum the
    # vertex is within O(h^3) of it, so 16 evaluations reach what 30 golden steps alone would
    m = 0.5 * (c + d)
    fm = sign * bench.curve(gains, name, m)
    den = (m - c) * (fm - fd) - (m - d) * (fm - fc)
    num = (m - c) ** 2 * (fm - fd) - (m - d) ** 2 * (fm - fc)
    with np.errstate(divide="ignore", invalid="ignore"):
        v = m - 0.5 * num / den
    v = np.where(np.isfinite(v) & (v > a) & (v < b), v, m)
    fv = sign * bench.curve(gains, name, v)
    pts = np.stack([c, d, m, v])
    vals = np.stack([fc, fd, fm, fv])
    i = np.argmax(vals, axis=0)
    best = np.take_along_axis(vals, i[None], axis=0)[0]
    best_w = np.take_along_axis(pts, i[None], axis=0)[0]
    # the refined value can never be worse than the grid sample it started from
    grid_val = np.take_along_axis(z, cand, axis=1)
    best_w = np.where(grid_val > best, _take(w, cand), best_w)
    best = np.maximum(best, grid_val)
    return np.where(exists, sign * best, np.nan), best_w, cand


def _refine_max(bench: _Bench, gains: np.ndarray, name: str, w: np.ndarray, mag: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The refined global maximum of each row: value, angular frequency, grid index of its candidate."""
    vals, ws, cand = _refine_candidates(bench, gains, name, w, mag)
    j = np.nanargmax(vals, axis=1)
    rows = np.arange(mag.shape[0])
    return vals[rows, j], ws[rows, j], cand[rows, j]


def _bisect(bench: _Bench, gains: np.ndarray, name: str, lo: np.ndarray, hi: np.ndarray,
            level: np.ndarray, lo_above: bool) -> np.ndarray:
    """Crossing of |curve| = level between ``lo`` and ``hi`` (per set); ``lo_above``: |G(lo)| >= level."""
    for _ in range(_BISECT_ITER):
        mid = 0.5 * (lo + hi)
        above = bench.curve(gains, name, mid[:, None])[:, 0] >= level
        move_lo = above == lo_above
        lo = np.where(move_lo, mid, lo)
        hi = np.where(move_lo, hi, mid)
    return 0.5 * (lo + hi)


def _metrics_chunk(bench: _Bench, gains: np.ndarray, w: np.ndarray) -> dict[str, np.ndarray]:
    """The metrics of a block of rows: ``gains`` (rows, 4) on ``bench``, sampled on ``w`` (rows or 1, n_f)."""
    n_sets, n_f = gains.shape[0], w.shape[1]
    mags = dict(zip(_FREQUENCY_CURVES, bench.curves(gains, _FREQUENCY_CURVES, w), strict=True))
    out: dict[str, np.ndarray] = {}
    for name in ("G6_RST", "G4_RST"):
        out[f"{name}_peak"] = _refine_max(bench, gains, name, w, mags[name])[0]
    # -3 dB bandwidth of G6_RST: first grid point below 1/sqrt2, then bisection in its bracket
    thr = 1.0 / math.sqrt(2.0)
    mag6 = mags["G6_RST"]
    below = mag6 < thr
    has = below.any(axis=1)
    i = np.argmax(below, axis=1)
    lo = _at(w, np.maximum(i - 1, 0))
    hi = _at(w, i)
    # a dip below -3 dB between grid points before the first grid point below: the true first crossing
    before = np.arange(n_f)[None, :] < np.where(has, i, n_f)[:, None]
    dips, w_dip, c_dip = _refine_candidates(bench, gains, "G6_RST", w, mag6, sign=-1.0, allowed=before)
    deep = np.nan_to_num(dips, nan=np.inf) < thr
    first = np.where(deep, c_dip, n_f)
    j = np.argmin(first, axis=1)
    rows = np.arange(n_sets)
    dipped = deep[rows, j]
    lo = np.where(dipped, _at(w, np.maximum(c_dip[rows, j] - 1, 0)), lo)
    hi = np.where(dipped, w_dip[rows, j], hi)
    has = has | dipped
    # below at the grid's first point (i = 0): lo = hi = w[0], and the bisection returns w[0] itself
    bw = _bisect(bench, gains, "G6_RST", lo, hi, np.full(n_sets, thr), lo_above=True)
    out["G6_RST_bandwidth_hz"] = np.where(has, bw, np.inf) / (2.0 * np.pi)
    # half-power band around the main peak of G6_DR
    mag = mags["G6_DR"]
    peak, w_peak, _ = _refine_max(bench, gains, "G6_DR", w, mag)
    out["G6_DR_peak"] = peak
    level = peak / math.sqrt(2.0)
    low_mask = (mag < level[:, None]) & (w < w_peak[:, None])
    has_low = low_mask.any(axis=1)
    i_low = n_f - 1 - np.argmax(low_mask[:, ::-1], axis=1)            # last grid point below, left of peak
    lo = _at(w, i_low)
    hi = np.minimum(_at(w, np.minimum(i_low + 1, n_f - 1)), w_peak)
    edge_lo = _bisect(bench, gains, "G6_DR", lo, hi, level, lo_above=False)
    edge_lo = np.where(has_low, edge_lo, w[:, 0])
    high_mask = (mag < level[:, None]) & (w > w_peak[:, None])
    has_high = high_mask.any(axis=1)
    i_high = np.argmax(high_mask, axis=1)                              # first grid point below, right of peak
    lo = np.maximum(_at(w, np.maximum(i_high - 1, 0)), w_peak)
    hi = _at(w, i_high)
    edge_hi = _bisect(bench, gains, "G6_DR", lo, hi, level, lo_above=True)
    edge_hi = np.where(has_high, edge_hi, w[:, -1])
    out["G6_DR_band_low_hz"] = edge_lo / (2.0 * np.pi)
    out["G6_DR_band_high_hz"] = edge_hi / (2.0 * np.pi)
    out["G6_DR_band_width_hz"] = (edge_hi - edge_lo) / (2.0 * np.pi)
    return out


def _gain_rows(gains: np.ndarray) -> np.ndarray:
    """``gains`` as checked (n, 4) rows of [kp, ki, kd, tf]."""
    g = np.atleast_2d(np.asarray(gains, dtype=float))
    if g.ndim != 2 or g.shape[1] != 4:
        msg = f"gains: expected an (n, 4) array of [kp, ki, kd, tf], got shape {g.shape}"
        raise ParameterError(msg)
    if np.any(g < 0) or np.any(g[:, 3] <= 0) or not np.all(np.isfinite(g)):
        msg = "gains: kp, ki, kd must be >= 0 and tf > 0 (finite)"
        raise ParameterError(msg)
    return g


def requirement_metrics(plant: Plant, gains: np.ndarray, *, omega: np.ndarray | None = None
                        ) -> dict[str, np.ndarray]:
    """Table 2 metrics for a batch of gain sets on one gear pair.

    Parameters
    ----------
    plant : Plant
        The open-loop bench of the gear pair (:func:`pipeline.model.frf.make_plant`).
    gains : (n_sets, 4) array_like
        Rows of [kp, ki, kd, tf] in N m/(rad/s), N m/rad, N m/(rad/s^2), s.
    omega : (n_f,) ndarray, optional
        Sampling grid [rad/s]; default :func:`metric_grid`.

    Returns
    -------
    dict of str to (n_sets,) ndarray
        Every metric of :data:`METRICS`; frequencies in Hz.  A bandwidth that never falls below -3 dB
        inside the grid is ``inf``; a half-power edge beyond the grid is the grid end.
    """
    g = _gain_rows(gains)
    w = (metric_grid(plant) if omega is None else np.asarray(omega, dtype=float))[None, :]
    bench = _Bench.of([plant])
    parts = [_metrics_chunk(bench, g[s : s + _CHUNK], w) for s in range(0, g.shape[0], _CHUNK)]
    return {k: np.concatenate([p[k] for p in parts]) for k in METRICS}


def requirement_metrics_each(plants: Sequence[Plant], gains: np.ndarray) -> dict[str, np.ndarray]:
    """Table 2 metrics of row i of ``gains`` (n, 4) on ``plants[i]``, each on its own :func:`metric_grid`.

    The same numbers as ``requirement_metrics(plants[i], gains[i])`` for every i, in one vectorised
    evaluation over the rows (Monte Carlo draws of the parameters: a plant each) instead of a call each.

    Parameters
    ----------
    plants : sequence of Plant
        One per row.
    gains : (n, 4) ndarray
        Rows [Kp, Ki, Kd, tF].

    Returns
    -------
    dict of str to (n,) ndarray
        :data:`METRICS`, in their units.
    """
    g = _gain_rows(gains)
    if g.shape[0] != len(plants):
        msg = f"gains: expected one row per plant ({len(plants)}), got {g.shape[0]}"
        raise ParameterError(msg)
    grids = [metric_grid(p) for p in plants]
    out = {k: np.empty(len(plants)) for k in METRICS}
    shape = np.array([(w.size, p.modal.lam.size) for w, p in zip(grids, plants, strict=True)]).reshape(-1, 2)
    for key in np.unique(shape, axis=0):           # rows stack where their grids and pole counts agree
        rows = np.flatnonzero(np.all(shape == key, axis=1))
        for s in range(0, rows.size, _ROWS_CHUNK):
            sel = rows[s : s + _ROWS_CHUNK]
            part = _metrics_chunk(_Bench.of([plants[i] for i in sel]), g[sel], np.stack([grids[i] for i in sel]))
            for k in METRICS:
                out[k][sel] = part[k]
    return out


def requirements_doc(gears: str, gains: Mapping[str, float], metrics: Mapping[str, float],
                     checks: list[Assessment]) -> dict[str, Any]:
    """One gain set's metrics and requirement checks as a document (``benchcal model requirements --format json``).

    Parameters
    ----------
    gears : str
        The pair's label.
    gains : mapping
        ``kp``, ``ki``, ``kd``, ``tf``.
    metrics : mapping of str to float
        The metrics.
    checks : list of Assessment
        The assessment of one gain set.

    Returns
    -------
    dict
        The JSON document of ``benchcal model requirements --format json``.
    """
    doc: dict[str, Any] = {"gears": gears, "gains": dict(gains), **metrics}
    doc["requirements"] = {
        f"{a.metric}_{a.kind}": {"metric": a.metric, "limit": a.limit, "value": float(a.value[0]),
                                  "margin": float(a.margin[0]), "margin_rel": float(a.margin_rel[0]),
                                  "pass": bool(a.passed[0])}
        for a in checks
    }
    doc["pass"] = all(bool(a.passed[0]) for a in checks)
    return doc
