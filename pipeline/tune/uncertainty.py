"""The identified damping's uncertainty carried into the requirement margins.

The fit gives, for its identifiable parameters, 95 % intervals on the log scale and their correlation:
ln p ~ N(ln p_hat, S) with S = diag(s) R diag(s), s = ln(high/low)/(2 x 1.96).  For a gain set on a gear
pair this module gives

- the linearised spread of every requirement's relative margin: sigma_m^2 = g^T S g, with the gradient
  g taken by central differences of +-1 standard deviation along the columns of the Cholesky factor L of
  S (S = L L^T, so sigma_m^2 = sum_j ((m(+L_j) - m(-L_j))/2)^2: 2 d model evaluations);
- Monte Carlo: margins at draws of ln p from N(ln p_hat, S) and the probability of passing every
  requirement, or draws from inside the 95 % ellipsoid (Mahalanobis distance^2 <= chi2_0.95(d));
- the worst case over that ellipsoid, to first order m - k sigma_m with k = sqrt(chi2_0.95(d)) (the
  minimum of a linear function over the ellipsoid), which the tuning can maximise instead of m.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.stats import chi2

from pipeline.errors import FormatError
from pipeline.model.drive import DRIVE_TIME_CONSTANTS, IDEAL, Drive
from pipeline.model.params import BenchParameters, GearPair
from pipeline.model.requirements import Requirements
from pipeline.tune.grid import Evaluator, all_margins, margins_each, worst_of


@dataclass(frozen=True, eq=False)
class ParameterUncertainty:
    """A normal distribution of the log of the identifiable parameters.

    Attributes
    ----------
    names : tuple of str
        Bench parameter names (damping coefficients [N m s/rad]).
    cov : (d, d) ndarray
        Covariance of their natural logarithms.
    """

    names: tuple[str, ...]
    cov: np.ndarray

    @classmethod
    def from_fit(cls, arrays: Mapping[str, np.ndarray], attrs: Mapping[str, Any]) -> ParameterUncertainty | None:
        """From a fit's arrays and attributes (``model/fit.h5``): its identifiable parameters, or None if none.

        Parameters
        ----------
        arrays, attrs : mapping
            The fit file's datasets and attributes.

        Returns
        -------
        ParameterUncertainty or None

        Raises
        ------
        FormatError
            If the fit's intervals, correlation or identifiable flags are missing or do not match its ``free``.
        """
        missing = [k for k in ("ci_low", "ci_high", "correlation", "identifiable") if k not in arrays]
        if missing or "free" not in attrs:
            msg = f"fit: no {(missing or ['free'])[0]!r} in the fit file (expected benchcal's model/fit.h5)"
            raise FormatError(msg)
        free = [n.strip() for n in str(attrs.get("free", "")).split(",") if n.strip()]
        ok = np.asarray(arrays["identifiable"], dtype=bool)
        if ok.shape != (len(free),) or np.shape(arrays["correlation"]) != (len(free), len(free)):
            msg = f"fit: the intervals and correlation do not match its {len(free)} free parameters"
            raise FormatError(msg)
        # the drive's time constants (fit --drive-params) are not drawn: tune weighs the torque lag over a
        # range of its own (calibration.LAG_RANGE_S), and the marginal of the rest is their submatrix
        idx = [i for i in range(len(free)) if ok[i] and free[i] not in DRIVE_TIME_CONSTANTS]
        if not idx:
            return None
        lo, hi = np.asarray(arrays["ci_low"], dtype=float)[idx], np.asarray(arrays["ci_high"], dtype=float)[idx]
        sig = np.log(hi / lo) / (2.0 * 1.96)
        corr = np.nan_to_num(np.asarray(arrays["correlation"], dtype=float)[np.ix_(idx, idx)], nan=0.0)
        np.fill_diagonal(corr, 1.0)
        return cls(tuple(free[i] for i in idx), corr * np.outer(sig, sig))

    @property
    def dim(self) -> int:
        """Number of uncertain parameters."""
        return len(self.names)

    def factor(self) -> np.ndarray:
        """L with L L^T = cov (the covariance nudged to positive definite where round-off needs it).

        Returns
        -------
        (d, d) ndarray
        """
        w, v = np.linalg.eigh(self.cov)
        return v * np.sqrt(np.clip(w, 0.0, None))

    def k(self, level: float = 0.95) -> float:
        """The radius of the ``level`` ellipsoid in standard deviations: sqrt(chi2_level(d)).

        Parameters
        ----------
        level : float
            The probability inside the ellipsoid.

        Returns
        -------
        float
        """
        return float(np.sqrt(chi2.ppf(level, self.dim)))

    def offsets(self, n: int, *, seed: int = 0, region: float | None = None) -> np.ndarray:
        """``n`` draws of ln p - ln p_hat (n, d); with ``region``, only from inside that probability ellipsoid.

        Parameters
        ----------
        n : int
            Draws.
        seed : int
            Their seed.
        region : float, optional
            A probability: draw only inside its ellipsoid.

        Returns
        -------
        (n, d) ndarray
        """
        rng = np.random.default_rng(seed)
        L = self.factor()
        out: list[np.ndarray] = []
        r2 = None if region is None else chi2.ppf(region, self.dim)
        while sum(len(o) for o in out) < n:
            z = rng.standard_normal((2 * n, self.dim))
            if r2 is not None:
                z = z[np.sum(z * z, axis=1) <= r2]
            out.append(z)
        return np.concatenate(out)[:n] @ L.T

    def at(self, params: BenchParameters, offset: np.ndarray) -> BenchParameters:
        """The parameters moved by a log offset (d,).

        Parameters
        ----------
        params : BenchParameters
            The fitted parameters.
        offset : (d,) ndarray
            Log offsets.

        Returns
        -------
        BenchParameters
        """
        return params.with_values(**{n: float(getattr(params, n) * np.exp(o))
                                     for n, o in zip(self.names, offset, strict=True)})


def margin_sigma(params: BenchParameters, unc: ParameterUncertainty, gp: GearPair, gains: np.ndarray,
                 req: Requirements, drive: Drive = IDEAL) -> np.ndarray:
    """Linearised standard deviation (n_req, n_sets) of every relative margin (0 where a margin is not finite).

    The 2 d parameter sets are evaluated together (:func:`margins_each`) where the gain sets are few; where
    they are many, one parameter set at a time, vectorised over the gain sets (its plant shared by them).

    Parameters
    ----------
    params : BenchParameters
        The fitted parameters.
    unc : ParameterUncertainty
        Their covariance.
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
    (n_req, n_sets) ndarray
    """
    L = unc.factor()
    steps = [unc.at(params, s * L[:, j]) for j in range(unc.dim) for s in (1.0, -1.0)]
    if gains.shape[0] <= _FEW_SETS:
        m = margins_each(steps, gp, gains, req, drive)
    else:
        m = np.stack([all_margins(p, gp, gains, req, drive) for p in steps])
    half = 0.5 * (m[0::2] - m[1::2])                                  # (d, n_req, n_sets)
    return np.sqrt(np.sum(np.nan_to_num(half, nan=0.0, posinf=0.0, neginf=0.0) ** 2, axis=0))


#: Most gain sets for which :func:`margin_sigma` evaluates its parameter sets together (a plant per row).
_FEW_SETS = 8


def monte_carlo(params: BenchParameters, unc: ParameterUncertainty, gp: GearPair, gains: np.ndarray,
                req: Requirements, offsets: np.ndarray, drive: Drive = IDEAL) -> np.ndarray:
    """Relative margins (n_draws, n_req, n_sets) at every drawn parameter set.

    The frequency-domain margins of every draw are one vectorised evaluation (:func:`margins_each`); the
    time-domain ones, where set, are simulations, and the draws are then split over worker processes.

    Parameters
    ----------
    params : BenchParameters
        The fitted parameters.
    unc : ParameterUncertainty
        Their covariance.
    gp : GearPair
        The gear pair.
    gains : (n_sets, 4) ndarray
        Rows [Kp, Ki, Kd, tF].
    req : Requirements
        The limits.
    offsets : (n_draws, d) ndarray
        :meth:`ParameterUncertainty.offsets`.
    drive : Drive
        The drive the loop closes through.

    Returns
    -------
    (n_draws, n_req, n_sets) ndarray
    """
    from pipeline.parallel import default_workers, fork_results

    draws = [unc.at(params, o) for o in offsets]
    if not req.time_limits():
        return margins_each(draws, gp, gains, req, drive)
    chunks = np.array_split(np.arange(len(draws)), max(1, min(len(draws), default_workers())))
    return np.concatenate(fork_results(lambda k: margins_each([draws[i] for i in chunks[k]], gp, gains, req, drive),
                                       len(chunks)))


#: Most sets per pair and call whose worst case is computed although they fail at the point estimate.
_EXTRA = 256


def worst_case_evaluator(ev: Evaluator, unc: ParameterUncertainty, k: float) -> Evaluator:
    """An evaluator of the first-order worst margins over the k-sigma ellipsoid: m - k sigma_m.

    The correction is computed for every set that meets every requirement at the point estimate; its best
    worst case r* bounds the rest: a set whose point margin is below r* cannot do better, so only those at
    or above r* (the best :data:`_EXTRA` of them) are corrected too, and the others are held below r*.

    Parameters
    ----------
    ev : callable
        An evaluator of the margins.
    unc : ParameterUncertainty
        The covariance.
    k : float
        Standard deviations.

    Returns
    -------
    callable
        An evaluator of the same signature.
    """
    def evaluate(params: BenchParameters, pairs: list[GearPair], gains: np.ndarray, req: Requirements,
                 progress: Any = None, drive: Drive = IDEAL) -> np.ndarray:
        kw: dict[str, Any] = {} if drive.ideal else {"drive": drive}
        m = ev(params, pairs, gains, req, **kw) if progress is None else \
            ev(params, pairs, gains, req, progress=progress, **kw)
        for i, gp in enumerate(pairs):
            w = worst_of(m[i])
            first = np.flatnonzero(w >= 0.0)
            if first.size:
                m[i][:, first] -= k * margin_sigma(params, unc, gp, gains[first], req, drive)
            r = float(worst_of(m[i][:, first]).max()) if first.size else -np.inf
            rest = np.setdiff1d(np.flatnonzero(w >= r), first)
            rest = rest[np.argsort(-w[rest])][:_EXTRA]
            if rest.size:
                m[i][:, rest] -= k * margin_sigma(params, unc, gp, gains[rest], req, drive)
            r = float(worst_of(m[i][:, np.concatenate([first, rest])]).max()) if first.size + rest.size else r
            held = np.setdiff1d(np.arange(gains.shape[0]), np.concatenate([first, rest]))
            if held.size and np.isfinite(r):
                m[i][:, held] = np.minimum(m[i][:, held], r - 1e-9)
        return m

    return evaluate
