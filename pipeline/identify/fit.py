"""Identification of the bench model's damping (and any freed parameter) from measured FRFs (Sect. 3).

Joint weighted least squares over every FRF of every selected test, each inside its validity band:
residuals are the log-magnitude and the phase differences between the model (seen through the same
measurement chain) and the estimate, weighted by sqrt(gamma^2 / (1 - gamma^2)).  Parameters are fitted
as logarithms (positive by construction) within bounds; a global stage (random starts over a decade on
either side) precedes the local trust-region fits.  Uncertainty: the 95 % interval from the Jacobian at
the optimum (on the log scale, so asymmetric) with a covariance that allows for residuals correlated
along frequency (:func:`correlated_covariance`), the correlation matrix, and a flag for the parameters the data
cannot identify.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, fields, replace
from typing import Any, Generic, TypeVar

import numpy as np
from scipy.optimize import least_squares

from pipeline.errors import ParameterError
from pipeline.model.benchfrf import BenchModel, Selection, bench_response_sensitivity
from pipeline.model.drive import DRIVE_TIME_CONSTANTS, IDEAL, Drive
from pipeline.model.params import DAMPING_KEYS, BenchParameters, Gains, GearPair
from pipeline.model.responses import (
    AFFINE_PREFIXES,
    CHIRP_FRFS,
    affine_derivatives,
    model_response,
    response_sensitivity,
)
from pipeline.signals.conditioning import longest_run

#: The FRFs the fit knows by name alone, as (loop, input, output): every default FRF of a chirp kind
#: (:data:`~pipeline.model.responses.CHIRP_FRFS`) and G4_DR.  Any other FRF gives its loop, input and output.
KNOWN_FRFS: dict[str, tuple[str, str, str]] = {
    **{n: (c.loop, c.input, o) for c in CHIRP_FRFS.values() for o, n in zip(c.outputs, c.names, strict=True)},
    "G4_DR": ("closed", "T1", "w4"),
}
#: What the fit varies: the paper's bench (Eq. 1, Table 1) or a described one (``docs/bench-format.md``).
Model = TypeVar("Model", BenchParameters, BenchModel)
_BOUNDS = (1e-6, 1e7)            # any parameter [SI]; the log is fitted
LOWER_BOUND = _BOUNDS[0]
FLOOR = 1e-4                     # start value for a parameter that is zero in the base set
#: The start of a drive time constant that is zero in the campaign's drive [s] (a current loop's lag, a
#: speed loop's delay are of the order of a millisecond).
DRIVE_START_S = 1e-3
#: The step of the central differences of the residuals in the log of a drive time constant.
DRIVE_STEP = 1e-4


@dataclass(frozen=True, eq=False)
class FitData:
    """One measured FRF restricted to its valid bins.

    ``chain`` multiplies the model FRF (input hold, sensor responses) so that both are seen the same way.
    ``gears`` is the paper's gear pair, or a described bench's selection of gears ((stage, label) pairs).
    """

    test_id: str
    name: str
    gears: GearPair | Selection
    gains: Gains | None
    freq: np.ndarray
    H: np.ndarray
    coherence: np.ndarray
    chain: np.ndarray
    #: how many neighbouring bins share data with each bin, the reach of the residuals' correlation along
    #: frequency for the intervals (:func:`correlated_covariance`): 10 covers a Hann-windowed Welch
    #: estimate's, 2n + 1 the local polynomial method's
    correlated_bins: int = 10
    #: the loop (``open``/``closed``), input and output signal the FRF was measured with; taken from
    #: :data:`KNOWN_FRFS` by ``name`` when not given
    loop: str = ""
    input: str = ""
    output: str = ""
    #: the drive a closed-loop FRF was measured through (:mod:`pipeline.model.drive`; the campaign's)
    drive: Drive = IDEAL

    def __post_init__(self) -> None:
        """Fill the loop, input and output of a known name; refuse an FRF with no valid bin."""
        if not (self.loop and self.input and self.output):
            if self.name not in KNOWN_FRFS:
                msg = (f"test {self.test_id!r}: the fit does not know an FRF named {self.name!r} "
                       f"({', '.join(KNOWN_FRFS)}); give its loop, input and output")
                raise ParameterError(msg)
            for key, value in zip(("loop", "input", "output"), KNOWN_FRFS[self.name], strict=True):
                object.__setattr__(self, key, value)
        if self.freq.size == 0:
            msg = f"test {self.test_id!r}: FRF {self.name!r} has no valid bin left (coherence below the threshold)"
            raise ParameterError(msg)


def model_of(params: BenchParameters | BenchModel, d: FitData) -> np.ndarray:
    """The model FRF of ``d`` for ``params`` (times its measurement chain), on ``d.freq``.

    Parameters
    ----------
    params : BenchParameters or BenchModel
        The model: the paper's bench, or a described one (``d.gears`` then its selection of gears).
    d : FitData
        An FRF's fit data.

    Returns
    -------
    (n,) complex ndarray
    """
    if d.loop == "closed" and d.gains is None:
        msg = f"test {d.test_id!r}: a closed-loop FRF needs the drive's gains"
        raise ParameterError(msg)
    if isinstance(params, BenchModel):
        if isinstance(d.gears, GearPair):
            msg = f"test {d.test_id!r}: a described bench's FRF names its gears by stage, not as a gear pair"
            raise ParameterError(msg)
        H = params.response(d.loop, d.input, (d.output,), d.gears, d.gains, d.freq, d.drive)[0]
    elif isinstance(d.gears, GearPair):
        H = model_response(params, d.loop, d.input, (d.output,), d.gears, d.gains, d.freq, d.drive)[0]
    else:
        msg = f"test {d.test_id!r}: the paper's bench needs a gear pair, got the selection {d.gears!r}"
        raise ParameterError(msg)
    return H * d.chain


def _check_free(free: tuple[str, ...], data: list[FitData], base: BenchParameters | BenchModel) -> None:
    if isinstance(base, BenchModel):
        known, what = set(base.scalar_names), f"a scalar parameter of bench {base.bench.name!r}"
    else:
        known = {f.name for f in fields(BenchParameters)} - {"k_GB1", "tau_G1", "tau_G2"}
        what = "a scalar Table 1 parameter"
    for name in free:
        if name not in known and name not in DRIVE_TIME_CONSTANTS:
            msg = (f"free parameter {name!r}: not {what} ({', '.join(sorted(known))}) or a "
                   f"drive time constant ({', '.join(DRIVE_TIME_CONSTANTS)})")
            raise ParameterError(msg)
    if len(set(free)) != len(free):
        msg = "free parameters: a name is repeated"
        raise ParameterError(msg)
    drive_keys = [n for n in free if n in DRIVE_TIME_CONSTANTS]
    if drive_keys and not any(d.loop == "closed" for d in data):
        msg = (f"drive parameter {drive_keys[0]!r}: only a closed-loop FRF (rst_chirp, dr_chirp) sees the drive, "
               f"and none is fitted")
        raise ParameterError(msg)


def campaign_drive(data: list[FitData]) -> Drive:
    """The drive the closed-loop FRFs of ``data`` were measured through (the ideal drive if none is closed-loop).

    Parameters
    ----------
    data : list of FitData
        The FRFs.

    Returns
    -------
    Drive
    """
    return next((d.drive for d in data if d.loop == "closed"), IDEAL)


def start_value(name: str, base: BenchParameters | BenchModel, drive: Drive) -> float:
    """The centre of the global stage for a free parameter: its value in ``base`` (or ``drive``), or a floor.

    A bench parameter at zero starts at :data:`FLOOR`, a drive time constant at zero at :data:`DRIVE_START_S`.

    Parameters
    ----------
    name : str
        The free parameter.
    base : BenchParameters or BenchModel
        The bench's values.
    drive : Drive
        The drive's values.

    Returns
    -------
    float
        [SI]
    """
    return max(base_value(name, base, drive), DRIVE_START_S if name in DRIVE_TIME_CONSTANTS else FLOOR)


def base_value(name: str, base: BenchParameters | BenchModel, drive: Drive) -> float:
    """A free parameter's value before the fit: in ``base``, or for a drive time constant in ``drive``.

    Parameters
    ----------
    name : str
        The free parameter.
    base : BenchParameters or BenchModel
        The bench's values.
    drive : Drive
        The drive's values.

    Returns
    -------
    float
        [SI]
    """
    if name in DRIVE_TIME_CONSTANTS:
        return float(getattr(drive, name))
    return base.value(name) if isinstance(base, BenchModel) else float(getattr(base, name))


@dataclass
class FitResult(Generic[Model]):
    """The identified parameters with their uncertainty and the fit's record."""

    free: tuple[str, ...]
    params: Model
    values: np.ndarray                # identified values [SI]
    ci_low: np.ndarray                # 95 % interval [SI]
    ci_high: np.ndarray
    correlation: np.ndarray
    identifiable: np.ndarray          # bool per free parameter
    sensitivity: np.ndarray           # RMS d(residual)/d(ln p) over the data, per free parameter
    cost: float
    n_residuals: int
    n_evaluations: int
    starts: list[dict] = field(default_factory=list)
    per_frf: list[dict] = field(default_factory=list)
    #: (n_free, 2) profile: the cost's relative rise when the parameter is divided and multiplied by 10
    #: and the others refitted (nan where not computed)
    profile: np.ndarray | None = None
    #: the drive with its free time constants at their fitted values (the data's drive when none is free)
    drive: Drive = IDEAL

    @property
    def log_sigma(self) -> np.ndarray:
        """The standard deviation of each ln estimate, from its 95 % interval (inf where it is unbounded)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return (np.log(self.ci_high) - np.log(self.ci_low)) / (2.0 * Z95)

    @property
    def precise(self) -> np.ndarray:
        """Identifiable to within :data:`PRECISE_HALF_WIDTH`: both ends of its 95 % interval that close to its value."""
        return precise(self.values, self.ci_low, self.ci_high, self.identifiable)


#: An identifiable parameter whose 95 % interval reaches no further than this fraction either side of its
#: value is identified *precisely* (the fit's note counts them).  A wider one is identified, with its
#: interval, but its value is often more than 10 % off (the coverage study, docs/plan.md).
PRECISE_HALF_WIDTH = 0.10


def precise(values: np.ndarray, ci_low: np.ndarray, ci_high: np.ndarray, identifiable: np.ndarray) -> np.ndarray:
    """Which parameters are identified to within :data:`PRECISE_HALF_WIDTH` (the 95 % interval's both ends).

    Parameters
    ----------
    values, ci_low, ci_high : (n,) ndarray
        The values and their 95 % intervals [SI] (nan where not identified).
    identifiable : (n,) bool ndarray
        The fit's flags.

    Returns
    -------
    (n,) bool ndarray
    """
    v, lo, hi = (np.asarray(x, dtype=float) for x in (values, ci_low, ci_high))
    with np.errstate(divide="ignore", invalid="ignore"):
        near = (hi <= v * (1.0 + PRECISE_HALF_WIDTH)) & (lo >= v / (1.0 + PRECISE_HALF_WIDTH))
    return np.asarray(identifiable, dtype=bool) & near


def _weights(coh: np.ndarray) -> np.ndarray:
    c = np.clip(coh, 0.0, 0.999)
    return np.sqrt(c / (1.0 - c))


def residuals(params: BenchParameters | BenchModel, data: list[FitData]) -> np.ndarray:
    """Weighted log-magnitude and phase residuals of every FRF, concatenated.

    Parameters
    ----------
    params : BenchParameters or BenchModel
        The model.
    data : list of FitData
        The FRFs.

    Returns
    -------
    (sum of 2 n_bins,) ndarray
        Dimensionless (log magnitude, phase in rad, each times its weight).
    """
    out = []
    for d in data:
        r = np.log(model_of(params, d) / d.H)            # ln|Hm/H| + j angle(Hm/H), wrapped
        w = _weights(d.coherence)
        out += [w * r.real, w * r.imag]
    return np.concatenate(out)


def resonance_agreement(freq: np.ndarray, measured: np.ndarray, model: np.ndarray, *,
                        prominence_db: float = 3.0) -> list[dict[str, float]]:
    """Measured resonance peaks against the model's, with the frequency shift.

    Measured resonance peaks (|H| maxima standing ``prominence_db`` above their surroundings) with the nearest peak of
    the model over the same bins, and the frequency shift [%] between them.

    Parameters
    ----------
    freq : (n,) ndarray
        [Hz]
    measured, model : (n,) complex ndarray
        The FRFs.
    prominence_db : float
        How far a peak stands above its surroundings [dB].

    Returns
    -------
    list of dict
        Per peak: both frequencies [Hz] and the shift [%].
    """
    from scipy.signal import find_peaks

    def peaks(h: np.ndarray) -> np.ndarray:
        idx, _ = find_peaks(20 * np.log10(np.abs(h)), prominence=prominence_db)
        return idx

    pm, pf = peaks(measured), peaks(model)
    out = []
    for i in pm:
        if pf.size == 0:
            break
        j = pf[np.argmin(np.abs(np.log(freq[pf] / freq[i])))]
        out.append({"measured_hz": float(freq[i]), "model_hz": float(freq[j]),
                    "shift_pct": float(100.0 * (freq[j] / freq[i] - 1.0))})
    return out


#: The standard normal's 97.5 % quantile: a 95 % interval is +-Z95 standard deviations.
Z95 = 1.959963984540054
#: A parameter is not identified when its sensitivity is below this fraction of the largest one, or its 95 %
#: interval wider than this factor either way.
SENSITIVITY_FLOOR = 1e-3
MAX_INTERVAL_FACTOR = 3.0

#: A parameter whose tenfold change (either way, the others refitted) raises the cost by less than this
#: fraction is not identified: the data barely see it, whatever its Jacobian interval says.
PROFILE_THRESHOLD = 0.05


def correlated_meat(J: np.ndarray, r: np.ndarray, sizes: list[int], lags: int | list[int] = 10) -> np.ndarray:
    """The middle of :func:`correlated_covariance`'s sandwich, S = J' Sigma J from the residuals' own correlation.

    Parameters
    ----------
    J : (m, p) ndarray
        The Jacobian.
    r : (m,) ndarray
        The residuals.
    sizes : list of int
        The blocks' lengths.
    lags : int or list of int
        L, per block or for all.

    Returns
    -------
    (p, p) ndarray
    """
    m, p = J.shape
    if sum(sizes) != m or r.shape != (m,):
        msg = f"covariance: blocks of {sum(sizes)} residuals for a {m}-row Jacobian and {r.size} residuals"
        raise ParameterError(msg)
    S = np.zeros((p, p))
    start = 0
    reach = [lags] * len(sizes) if isinstance(lags, int) else list(lags)
    for n, L in zip(sizes, reach, strict=True):
        Jb, rb = J[start:start + n], r[start:start + n]
        start += n
        ss = float(rb @ rb)
        if n < 2 or ss == 0.0:
            S += (ss / max(n, 1)) * (Jb.T @ Jb)
            continue
        Sb = Jb.T @ Jb
        for lag in range(1, min(L, n - 1) + 1):
            rho = float(rb[:-lag] @ rb[lag:]) / ss
            G = Jb[:-lag].T @ Jb[lag:]
            Sb += (1.0 - lag / (L + 1.0)) * rho * (G + G.T)
        S += (ss / n) * Sb
    return S


def correlated_covariance(J: np.ndarray, r: np.ndarray, sizes: list[int], lags: int | list[int] = 10) -> np.ndarray:
    """Covariance of least-squares parameters whose residuals ``r`` are correlated along frequency.

    (J'J)^-1 S (J'J)^-1, where S is J' Sigma J for residuals of a variance s_b^2 and an autocorrelation
    rho_b(l) of their own in each block (``sizes``: one block per FRF and part, in the order of ``r``):
    S = sum_b s_b^2 [J_b'J_b + sum_{l=1..L} w_l rho_b(l) (J_b[:-l]'J_b[l:] + its transpose)], with
    Bartlett weights w_l = 1 - l/(L+1) and L = ``lags`` bins (one number, or one per block)
    (:func:`correlated_meat`).  Neighbouring bins of one estimate share data
    (a Hann window spreads each frequency over four bins; adjacent residuals correlate by about 0.5 on the
    synthetic campaign), and the small errors left by the model and the chain are smooth in frequency:
    assuming independent residuals makes the interval too narrow by a factor of about 1.5.  A parameter
    whose sensitivity is smooth along frequency gains the most.  With uncorrelated residuals of one
    variance s^2 this is s^2 (J'J)^-1.

    Parameters
    ----------
    J : (m, p) ndarray
        The Jacobian of the residuals in the log parameters.
    r : (m,) ndarray
        The residuals.
    sizes : list of int
        The blocks' lengths (sum m).
    lags : int or list of int
        L.

    Returns
    -------
    (p, p) ndarray
        The covariance of the log parameters.
    """
    m, p = J.shape
    S = correlated_meat(J, r, sizes, lags)
    inv = np.linalg.pinv(J.T @ J, rcond=1e-12)
    return m / max(m - p, 1) * inv @ S @ inv


@dataclass
class Objective(Generic[Model]):
    """The weighted residuals as a function of the log of the free parameters, counting its evaluations.

    A free drive time constant (:data:`DRIVE_TIME_CONSTANTS`) sets that key of every closed-loop FRF's drive.
    """

    data: list[FitData]
    base: Model
    free: tuple[str, ...]
    n_eval: int = 0
    _dA: list[np.ndarray] | None = None

    @property
    def _bench(self) -> list[int]:
        return [i for i, n in enumerate(self.free) if n not in DRIVE_TIME_CONSTANTS]

    @property
    def _drive(self) -> list[int]:
        return [i for i, n in enumerate(self.free) if n in DRIVE_TIME_CONSTANTS]

    def params_at(self, theta: np.ndarray) -> Model:
        """The base parameters with the free bench parameters at exp(``theta``).

        Parameters
        ----------
        theta : (n_free,) ndarray
            Log values.

        Returns
        -------
        BenchParameters or BenchModel
            As ``base``.
        """
        return self.base.with_values(**{self.free[i]: float(np.exp(theta[i])) for i in self._bench})

    def drive_at(self, theta: np.ndarray) -> Drive:
        """The data's drive with the free drive time constants at exp(``theta``) [s].

        Parameters
        ----------
        theta : (n_free,) ndarray
            Log values.

        Returns
        -------
        Drive
        """
        drive = campaign_drive(self.data)
        keys: dict[str, Any] = {self.free[i]: float(np.exp(theta[i])) for i in self._drive}
        return replace(drive, **keys) if keys else drive

    def data_at(self, theta: np.ndarray) -> list[FitData]:
        """The FRFs, each closed-loop one through :meth:`drive_at` when a drive time constant is free.

        Parameters
        ----------
        theta : (n_free,) ndarray
            Log values.

        Returns
        -------
        list of FitData
        """
        if not self._drive:
            return self.data
        drive = self.drive_at(theta)
        return [replace(d, drive=drive) if d.loop == "closed" else d for d in self.data]

    def __call__(self, theta: np.ndarray) -> np.ndarray:
        """The weighted residuals at the log parameters ``theta``."""
        self.n_eval += 1
        return residuals(self.params_at(theta), self.data_at(theta))

    @property
    def analytic(self) -> bool:
        """Whether the Jacobian is analytic: every free bench parameter a damping or stiffness coefficient.

        A drive time constant's column is a central difference of the residuals either way; through a
        sampled drive (no continuous state space) every column is a difference.
        """
        sampled = any(d.drive.sampled for d in self.data if d.loop == "closed")   # no state space to differentiate
        if isinstance(self.base, BenchModel):      # a described bench: its dampings that C is affine in
            affine = self.base.bench.affine_damping_names
            return not sampled and all(self.free[i] in affine for i in self._bench)
        return not sampled and all(self.free[i].startswith(AFFINE_PREFIXES) for i in self._bench)

    def jac(self, theta: np.ndarray) -> np.ndarray:
        """d(residuals)/d(ln p): w Re and w Im of p (dH/dp)/H per FRF (:func:`response_sensitivity`).

        The columns of drive time constants are central differences (step :data:`DRIVE_STEP` in the log),
        and so is every column where the Jacobian is not :attr:`analytic`.

        Parameters
        ----------
        theta : (n_free,) ndarray
            Log values.

        Returns
        -------
        (n_residuals, n_free) ndarray
        """
        params, data = self.params_at(theta), self.data_at(theta)
        bench = self._bench if self.analytic else []
        rows = self._analytic_rows(params, data, theta, bench) if bench else []
        differenced = sorted(set(range(len(self.free))) - set(bench))
        if not differenced:               # every column analytic: the Jacobian as it is (its memory too)
            return np.concatenate(rows)
        J = np.zeros((sum(2 * d.freq.size for d in data), len(self.free)))
        if rows:
            J[:, bench] = np.concatenate(rows)
        for i in differenced:
            step = np.zeros_like(theta)
            step[i] = DRIVE_STEP
            J[:, i] = (self(theta + step) - self(theta - step)) / (2.0 * DRIVE_STEP)
        return J

    def _analytic_rows(self, params: BenchParameters | BenchModel, data: list[FitData], theta: np.ndarray,
                       bench: list[int]) -> list[np.ndarray]:
        """The analytic columns of the free bench parameters ``bench``: per FRF, w Re and w Im of d ln H / d ln p."""
        names = tuple(self.free[i] for i in bench)
        p = np.exp(theta[bench])
        rows = []
        for k, d in enumerate(data):
            H, dH = self._sensitivity(params, data, k, names)
            g = (dH * p[:, None] / H[None, :]).T                     # (n_f, n_bench) d ln H / d ln p
            w = _weights(d.coherence)[:, None]
            rows += [w * g.real, w * g.imag]
        return rows

    def _sensitivity(self, params: BenchParameters | BenchModel, data: list[FitData], k: int, names: tuple[str, ...]
                     ) -> tuple[np.ndarray, np.ndarray]:
        """FRF ``k``'s model response and its derivatives by the ``names``: the paper's bench's or a described one's."""
        d = data[k]
        if isinstance(params, BenchModel) and not isinstance(d.gears, GearPair):
            return bench_response_sensitivity(params.bench, d.loop, d.input, d.output, dict(d.gears), d.gains, d.freq,
                                              names, params.values, d.drive)
        if not (isinstance(params, BenchParameters) and isinstance(d.gears, GearPair)):
            msg = f"test {d.test_id!r}: the FRF's gears {d.gears!r} do not belong to the fitted bench"
            raise ParameterError(msg)
        if self._dA is None:              # dA/dp does not depend on the free parameters' values: once per fit
            self._dA = [affine_derivatives(params, e.loop, e.gears, e.gains, names, e.drive)
                        if isinstance(e.gears, GearPair) else np.empty(0) for e in data]
        return response_sensitivity(params, d.loop, d.input, d.output, d.gears, d.gains, d.freq, names, self._dA[k],
                                    d.drive)

    def jac_arg(self) -> Any:
        """What least_squares takes as ``jac``: the analytic Jacobian where there is one, else differences.

        Returns
        -------
        callable or str
            The Jacobian, or ``"2-point"``.
        """
        return self.jac if self.analytic else "2-point"


def _multistart(fun: Objective, centre: np.ndarray, n_starts: int, seed: int, lo: float, hi: float,
                progress: Callable[[int, int], None] | None) -> tuple[Any, list[dict[str, Any]]]:
    """The global stage (random starts a decade either side of ``centre``) and local fits from the best three."""
    n_free = len(fun.free)
    rng = np.random.default_rng(seed)
    cands = [np.log(centre)] + [np.clip(np.log(centre) + rng.uniform(-np.log(10), np.log(10), n_free), lo, hi)
                                for _ in range(max(0, n_starts - 1))]
    costs = [0.5 * float(np.sum(fun(c) ** 2)) for c in cands]
    order = np.argsort(costs)[:3]
    best = None
    record = []
    for k, i in enumerate(order):
        if progress:
            progress(k, len(order))
        sol = least_squares(fun, cands[i], jac=fun.jac_arg(), bounds=(lo, hi), method="trf", x_scale="jac",
                            xtol=1e-10,
                            ftol=1e-12, gtol=1e-12, max_nfev=200 * (n_free + 1))
        record.append({"start": np.exp(cands[i]).tolist(), "cost": float(sol.cost), "nfev": int(sol.nfev),
                       "status": int(sol.status), "message": str(sol.message)})
        if best is None or sol.cost < best.cost:
            best = sol
    if best is None:
        msg = "fit: no local fit ran (no start)"
        raise ParameterError(msg)
    return best, record


def _mixed_jacobian(best: Any, lo: float, prior: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """The Jacobian with each parameter pinned at the lower bound whose prior is not zero on the linear scale.

    Its column becomes dr/d(c/c_prior) = (c_prior/c) dr/d ln c (see :func:`_uncertainty`); also the mask
    of those parameters.
    """
    theta, J = best.x, best.jac
    linear = (theta <= lo + 1e-6) & (np.zeros(theta.size, dtype=bool) if prior is None else prior > 0)
    if linear.any() and prior is not None:
        J = J.copy()
        J[:, linear] *= prior[linear] / np.exp(theta[linear])
    return J, linear


def _covariance(J: np.ndarray, r: np.ndarray, data: list[FitData]) -> np.ndarray:
    """:func:`correlated_covariance` of the fit's blocks (each FRF's magnitude and phase).

    One variance per block, from its residuals.  (Each bin's own variance, the mean square over 17 bins around
    it, was measured on the coverage study and rejected: 94 % of the intervals covered against 96 %.)
    """
    return correlated_covariance(J, r, [d.freq.size for d in data for _ in range(2)],
                                 [d.correlated_bins for d in data for _ in range(2)])


def _uncertainty(best: Any, data: list[FitData], lo: float, hi: float, prior: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Standard deviations of the log parameters, their correlation, the sensitivities and the identifiable flags.

    Unidentifiable: no sensitivity inside the valid bands, a 95 % interval wider than a factor 3 either
    way, or pinned at a bound.

    A parameter pinned at the lower bound whose ``prior`` is not zero (the data drove it there, the
    parameter file says it is not zero) enters the covariance on the linear scale, relative to its prior:
    on the log scale its column vanishes at the bound (dr/d ln c = c dr/dc), so that its partners' intervals
    would be those given it is zero, however much of them it could take.  Its own interval is unbounded.
    """
    theta = best.x
    sens = np.sqrt(np.sum(best.jac**2, axis=0) / best.jac.shape[0])
    J, linear = _mixed_jacobian(best, lo, prior)
    cov = _covariance(J, best.fun, data)
    sig = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(sig, sig)
    sig[linear] = np.inf
    at_bound = (theta <= lo + 1e-6) | (theta >= hi - 1e-6)
    identifiable = (sens > SENSITIVITY_FLOOR * sens.max()) & (Z95 * sig < np.log(MAX_INTERVAL_FACTOR)) & ~at_bound
    return sig, corr, sens, identifiable


def _fit_rest(fun: Objective, theta: np.ndarray, rest: np.ndarray, lo: float, hi: float, **tol: Any
              ) -> tuple[Any, np.ndarray]:
    """The local fit of the parameters ``rest`` from ``theta``, the others held at ``theta``'s values.

    ``tol``: least_squares' tolerances and evaluation budget.  Returns the solution and the full parameter
    vector at it.
    """
    def full(t: np.ndarray) -> np.ndarray:
        out = theta.copy()
        out[rest] = t
        return out

    def jac(t: np.ndarray) -> np.ndarray:
        return fun.jac(full(t))[:, rest]

    sol = least_squares(lambda t: fun(full(t)), theta[rest], jac=jac if fun.analytic else "2-point", bounds=(lo, hi),
                        method="trf", x_scale="jac", **tol)
    return sol, full(sol.x)


def _refit_given(fun: Objective, best: Any, fixed: np.ndarray, lo: float, hi: float) -> Any:
    """The local fit from ``best`` with the ``fixed`` parameters at the lower bound ``lo``, the others free."""
    from scipy.optimize import OptimizeResult

    theta = best.x.copy()
    theta[fixed] = lo
    rest = np.flatnonzero(~fixed)
    sol, x = _fit_rest(fun, theta, rest, lo, hi, xtol=1e-10, ftol=1e-12, gtol=1e-12, max_nfev=200 * (rest.size + 1))
    return OptimizeResult(x=x, cost=float(sol.cost), fun=sol.fun, jac=fun.jac(x) if fun.analytic else best.jac,
                          nfev=best.nfev + sol.nfev, status=sol.status, message=sol.message)


def _given_zero(best: Any, data: list[FitData], keep: np.ndarray, sig: np.ndarray, corr: np.ndarray,
                lo: float = -np.inf, prior: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The standard deviations and correlation of the ``keep`` parameters, the others fixed.

    The others are the coefficients the parameter file holds at zero that the data do not see: the file
    keeps their zero, the rest are refitted given it (:func:`_refit_given`), and their intervals are those
    given it.  Left free instead, an identified coefficient's value and interval would depend on where its
    unseen partner happened to end: c2's interval is twice as wide when c_GB1, which acts on the same
    inertia, ends at 0.01 instead of the lower bound (where its column is too small for the covariance's
    pseudo-inverse to count), and its value is off by what c_GB1 took.  An unseen coefficient with a value
    (c3) stays free: fixing it at its prior when the truth differs made a fifth of the intervals miss over
    the coverage study's campaigns.
    """
    if keep.all() or not keep.any():
        return sig, corr
    J, linear = _mixed_jacobian(best, lo, prior)
    cov = _covariance(J[:, keep], best.fun, data)
    s = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    sig, corr = sig.copy(), corr.copy()
    with np.errstate(invalid="ignore", divide="ignore"):
        corr[np.ix_(keep, keep)] = cov / np.outer(s, s)
    s[linear[keep]] = np.inf
    sig[keep] = s
    return sig, corr


def profile_costs(fun: Objective, theta: np.ndarray, mask: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """The cost with each parameter of ``mask`` fixed a decade down and up from ``theta``, the others refitted.

    Returns the (n_free, 2) costs (nan where not computed).  The Jacobian interval assumes independent
    residuals; correlated and systematic ones (bins of one estimate, a noisy channel) make it far too
    narrow, the profile does not.

    Parameters
    ----------
    fun : Objective
        The objective.
    theta : (n_free,) ndarray
        The optimum (log values).
    mask : (n_free,) bool ndarray
        The parameters to profile.
    lo, hi : float
        Bounds of the log values.

    Returns
    -------
    (n_free, 2) ndarray
        Cost units.
    """
    from pipeline.parallel import fork_results

    n_free = len(fun.free)
    prof = np.full((n_free, 2), np.nan)
    tasks = [(int(i), j) for i in np.flatnonzero(mask) for j in range(2)]
    if tasks and fun.analytic:
        fun.jac(theta)                  # dA/dp once, here, for every worker to inherit
    for task, (cost, used) in zip(tasks, fork_results(lambda k: _profile_point(fun, theta, *tasks[k], lo, hi),
                                                     len(tasks)), strict=True):
        prof[task] = cost
        fun.n_eval += used
    return prof


def _profile_point(fun: Objective, theta: np.ndarray, i: int, j: int, lo: float, hi: float) -> tuple[float, int]:
    """The refitted cost with parameter ``i`` a decade down (``j`` 0) or up (1), and the evaluations it took."""
    n_free = len(fun.free)
    at = theta.copy()
    at[i] = float(np.clip(theta[i] + (-1.0, 1.0)[j] * np.log(10.0), lo, hi))
    start = fun.n_eval
    # the rise is compared with a 5 % threshold: a per-mille of cost is precision enough
    sol, _ = _fit_rest(fun, at, np.delete(np.arange(n_free), i), lo, hi, ftol=1e-4, xtol=1e-4, max_nfev=20 * n_free)
    used, fun.n_eval = fun.n_eval - start, start        # the caller counts them, wherever this ran
    return float(sol.cost), used


def _profile(fun: Objective, best: Any, identifiable: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """The cost's relative rise with each identifiable parameter fixed a decade down and up (:func:`profile_costs`)."""
    costs = profile_costs(fun, best.x, identifiable, lo, hi)
    return (costs - best.cost) / best.cost if best.cost > 0 else np.where(np.isnan(costs), np.nan, np.inf)


#: Bins of the moving average that takes a residual's systematic part out of its noise (:func:`systematic_misfit`).
MISFIT_BINS = 21
#: The smoothed residual is systematic where it exceeds this many standard deviations of what the noise
#: alone leaves after the smoothing, and :data:`MISFIT_DB` (magnitude) or :data:`MISFIT_DEG` (phase), over at
#: least :data:`MISFIT_BINS` bins in a row.
MISFIT_SIGMAS = 4.0
MISFIT_DB = 0.5
MISFIT_DEG = 3.0


def _moving_mean(x: np.ndarray, k: int) -> np.ndarray:
    kernel = np.ones(k)
    return np.convolve(x, kernel, mode="same") / np.convolve(np.ones(x.size), kernel, mode="same")


def systematic_misfit(freq: np.ndarray, r: np.ndarray, weights: np.ndarray, lags: int) -> dict[str, Any] | None:
    """The band where one FRF's residuals are systematic, beyond what its noise explains, or None.

    Each part of the residual (log magnitude, phase) is split into a smooth part (the moving mean over
    :data:`MISFIT_BINS` bins) and the rest.  The weighted rest's variance and correlation along frequency
    (to ``lags`` bins) give the standard deviation the smoothing leaves of noise alone.  Where the weighted
    smooth part exceeds :data:`MISFIT_SIGMAS` of them and the unweighted one :data:`MISFIT_DB` or
    :data:`MISFIT_DEG`, over :data:`MISFIT_BINS` bins in a row, the model does not explain the data: the
    longest such run is reported.  (The noise of a chirp's estimate is correlated over more bins than the
    rest shows, so the statistical test alone would flag a few hundredths of a dB; the size test keeps to
    what matters for a requirement.)

    Parameters
    ----------
    freq : (n,) ndarray
        The bins [Hz].
    r : (n,) complex ndarray
        ln(model/measured): log-magnitude residual (real) and phase residual [rad] (imaginary).
    weights : (n,) ndarray
        The fit's weights.
    lags : int
        The bins over which the noise is correlated (:attr:`FitData.correlated_bins`).

    Returns
    -------
    dict or None
        ``f_low_hz``, ``f_high_hz``, ``bins``, ``rms_db``, ``rms_deg`` (unweighted, over the band) and
        ``ratio``: the weighted smooth part's largest size there, in the noise's standard deviations.
    """
    n, k = freq.size, MISFIT_BINS
    if n < 2 * k:
        return None
    flag = np.zeros(n, dtype=bool)
    z_max = np.zeros(n)
    for part, size in ((r.real, np.log(10.0) / 20.0 * MISFIT_DB), (r.imag, np.radians(MISFIT_DEG))):
        x = weights * part
        smooth = _moving_mean(x, k)
        noise = x - smooth
        var = float(np.mean(noise**2))
        if var <= 0.0:
            continue
        rho = [float(np.clip(noise[:-lag] @ noise[lag:] / (var * n), 0.0, 1.0))
               for lag in range(1, min(lags, k - 1) + 1)]
        sd = np.sqrt(var / k * (1.0 + 2.0 * sum((1.0 - (i + 1) / k) * p for i, p in enumerate(rho))))
        z = np.abs(smooth) / sd
        flag |= (z > MISFIT_SIGMAS) & (np.abs(_moving_mean(part, k)) > size)
        z_max = np.maximum(z_max, z)
    run, a, b = longest_run(flag)
    if run < k:
        return None
    band = slice(a, b + 1)
    return {"f_low_hz": float(freq[a]), "f_high_hz": float(freq[b]), "bins": run,
            "rms_db": float(20.0 / np.log(10.0) * np.sqrt(np.mean(r.real[band] ** 2))),
            "rms_deg": float(np.degrees(np.sqrt(np.mean(r.imag[band] ** 2)))), "ratio": float(z_max[band].max())}


def misfit_band(m: dict[str, Any] | None) -> str:
    """A misfit's band as a table cell: ``39.7-55.3 Hz``, or ``none``.

    Parameters
    ----------
    m : dict or None
        :func:`systematic_misfit`'s result.

    Returns
    -------
    str
    """
    return f"{m['f_low_hz']:.3g}-{m['f_high_hz']:.3g} Hz" if m else "none"


def misfit_text(name: str, m: dict[str, Any]) -> str:
    """One line saying where FRF ``name``'s fit leaves a systematic misfit ``m`` (:func:`systematic_misfit`).

    Parameters
    ----------
    name : str
        The FRF.
    m : dict
        The misfit.

    Returns
    -------
    str
    """
    return (f"{name}: the model does not explain the data between {m['f_low_hz']:.3g} and {m['f_high_hz']:.3g} Hz "
            f"(residuals {m['rms_db']:.2g} dB and {m['rms_deg']:.2g} deg RMS, {m['ratio']:.0f} times what the "
            f"noise leaves): the intervals assume a model that fits; look at the drive model, the sensors and "
            f"the modes there")


def _per_frf(params: BenchParameters | BenchModel, data: list[FitData]) -> list[dict[str, Any]]:
    """The fit's quality per FRF: RMS residuals, the weighted residual, the peaks, a systematic misfit."""
    per = []
    for d in data:
        Hm = model_of(params, d)
        r = np.log(Hm / d.H)
        w = _weights(d.coherence)
        pk = resonance_agreement(d.freq, d.H, Hm)
        per.append({"test_id": d.test_id, "name": d.name, "bins": int(d.freq.size),
                    "rms_log_mag": float(np.sqrt(np.mean(r.real**2))),
                    "rms_phase_deg": float(np.degrees(np.sqrt(np.mean(r.imag**2)))),
                    "normalised_residual": float(np.sqrt(np.mean((w * r.real) ** 2 + (w * r.imag) ** 2))),
                    "peaks": pk,
                    "worst_peak_shift_pct": max((abs(p["shift_pct"]) for p in pk), default=0.0),
                    "misfit": systematic_misfit(d.freq, r, w, d.correlated_bins)})
    return per


def fit_damping(data: list[FitData], base: Model, free: tuple[str, ...] = DAMPING_KEYS, *,
                start: dict[str, float] | None = None, n_starts: int = 12, seed: int = 0,
                progress: Callable[[int, int], None] | None = None, profile: bool = True) -> FitResult[Model]:
    """Fit the ``free`` parameters of ``base`` to the measured FRFs ``data``.

    Parameters
    ----------
    data : list of FitData
        The measured FRFs on their valid bins.
    base : BenchParameters or BenchModel
        Values of everything not freed (and the start of the global stage): the paper's bench, or a
        described one (:class:`~pipeline.model.benchfrf.BenchModel`, its FRFs' gears selections of its stages).
    free : tuple of str
        Scalar Table 1 names to fit (default: the eleven damping coefficients) or, on a described bench, its
        scalar parameters (:attr:`~pipeline.model.bench.Bench.damping_names`), and any of the drive's time
        constants :data:`DRIVE_TIME_CONSTANTS` (set on every closed-loop FRF's drive).
    start : dict, optional
        Start values overriding ``base`` for the global stage's centre.
    n_starts : int
        Random starts of the global stage (log-uniform over a decade either side of the centre); the
        best three go on to local fits.
    seed : int
        Seed of the random starts.
    progress : callable, optional
        Called with (local fits done, local fits in all).
    profile : bool
        Whether to profile the identifiable parameters (a decade down and up, the others refitted).

    Returns
    -------
    FitResult
        Values (``params`` of ``base``'s type), 95 % intervals, correlation, identifiability, sensitivities,
        profile and per-FRF quality.
    """
    if not data:
        msg = "fit: no FRF to fit"
        raise ParameterError(msg)
    _check_free(free, data, base)
    drive = campaign_drive(data)
    centre = np.array([max(float((start or {})[n]), FLOOR) if n in (start or {}) else start_value(n, base, drive)
                       for n in free])
    lo, hi = np.log(_BOUNDS[0]), np.log(_BOUNDS[1])
    fun = Objective(data, base, free)
    best, record = _multistart(fun, centre, n_starts, seed, lo, hi, progress)
    theta = best.x
    prior = np.array([base_value(n, base, drive) for n in free])
    sig, corr, sens, identifiable = _uncertainty(best, data, lo, hi, prior)
    prof = np.full((len(free), 2), np.nan)
    if profile and len(free) > 1:
        prof = _profile(fun, best, identifiable, lo, hi)
        identifiable &= np.min(np.where(np.isnan(prof), np.inf, prof), axis=1) >= PROFILE_THRESHOLD
    # a coefficient the file holds at zero that the data do not see stays zero: the rest are refitted given it
    unseen_zero = np.array([base_value(n, base, drive) == 0.0 for n in free]) & ~identifiable
    if unseen_zero.any() and (~unseen_zero).any():
        best = _refit_given(fun, best, unseen_zero, lo, hi)
        theta = best.x
        sig, corr, sens, _ = _uncertainty(best, data, lo, hi, prior)
        sig, corr = _given_zero(best, data, ~unseen_zero, sig, corr, lo, prior)
    params = fun.params_at(theta)
    with np.errstate(over="ignore"):     # an unidentifiable parameter's interval is (0, inf)
        ci_low, ci_high = np.exp(theta - Z95 * sig), np.exp(theta + Z95 * sig)
    return FitResult(free=tuple(free), params=params, values=np.exp(theta), ci_low=ci_low,
                     ci_high=ci_high, correlation=corr, identifiable=identifiable,
                     sensitivity=sens, cost=float(best.cost), n_residuals=int(best.jac.shape[0]),
                     n_evaluations=fun.n_eval, starts=record, per_frf=_per_frf(params, fun.data_at(theta)),
                     profile=prof, drive=fun.drive_at(theta))


def bootstrap(data: list[FitData], result: FitResult[Model], n: int, *, seed: int = 0) -> np.ndarray:
    """Bootstrap over FRFs: refit ``n`` times on FRFs drawn with replacement, starting from the optimum.

    Returns the (n, n_free) refitted values; their 2.5 and 97.5 percentiles are a 95 % interval that
    carries the spread between tests and gear pairs, which the Jacobian interval does not see.

    Parameters
    ----------
    data : list of FitData
        The FRFs.
    result : FitResult
        The fit.
    n : int
        Resamples.
    seed : int
        The draws' seed.

    Returns
    -------
    (n, n_free) ndarray
        SI.
    """
    if n < 1:
        msg = f"bootstrap: expected at least 1 resample, got {n}"
        raise ParameterError(msg)
    rng = np.random.default_rng(seed)
    start = dict(zip(result.free, result.values, strict=True))
    out = np.empty((n, len(result.free)))
    for b in range(n):
        sample = [data[i] for i in rng.integers(0, len(data), len(data))]
        out[b] = fit_damping(sample, result.params, result.free, start=start, n_starts=1, profile=False).values
    return out
