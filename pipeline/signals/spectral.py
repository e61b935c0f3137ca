"""Welch estimates of FRFs and coherence, with every channel's segment FFTs computed once.

Conventions are scipy.signal's (``csd``, ``welch``, ``coherence``): periodic Hann window by default,
``detrend="constant"`` per segment, one-sided density scaling, mean over segments, and the cross
spectrum ``Pxy = conj(X) Y`` so that ``H1 = Pxy / Pxx`` is the response of y to x (a sign slip in the
conjugation would flip the phase; a test pins it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.signal

from pipeline.errors import ConfigError, ParameterError

ESTIMATORS = ("H1", "H2", "Hv")


@dataclass(frozen=True, slots=True)
class WelchSettings:
    """Welch parameters (scipy's names). ``nperseg=None`` picks a default from the record and chirp."""

    nperseg: int | None = None
    noverlap: int | None = None
    window: str = "hann"
    detrend: str | bool = "constant"
    average: str = "mean"

    def __post_init__(self) -> None:
        """Check the segment length (at least 8 samples), the overlap, the window (a scipy name) and the rest."""
        if self.nperseg is not None and self.nperseg < 8:
            msg = f"nperseg: expected at least 8 samples per segment, got {self.nperseg}"
            raise ConfigError(msg)
        if self.noverlap is not None and not (0 <= self.noverlap and (self.nperseg is None or
                                                                      self.noverlap < self.nperseg)):
            msg = f"noverlap: expected 0 <= noverlap < nperseg, got {self.noverlap}"
            raise ConfigError(msg)
        try:
            scipy.signal.get_window(self.window, 16)
        except (ValueError, TypeError) as err:
            msg = f"window: {self.window!r} is not a window scipy.signal.get_window knows ({err})"
            raise ConfigError(msg) from None
        if self.detrend not in ("constant", "linear", False):
            msg = f"detrend: expected 'constant', 'linear' or false, got {self.detrend!r}"
            raise ConfigError(msg)
        if self.average not in ("mean", "median"):
            msg = f"average: expected 'mean' or 'median', got {self.average!r}"
            raise ConfigError(msg)


def default_nperseg(n: int, fs: float, f_low: float | None) -> int:
    """The default Welch segment length of a chirp record [samples].

    A power of two that resolves half the chirp's start frequency where the record allows, keeping at least 8 segments
    (50 % overlap).

    Parameters
    ----------
    n : int
        Record length [samples].
    fs : float
        Sample rate [Hz].
    f_low : float or None
        The chirp's start frequency [Hz] (None: unknown).

    Returns
    -------
    int
    """
    longest = max(16, int(2 * n / 9))
    want = 2.0 * fs / f_low if f_low else longest
    p = 1 << int(np.floor(np.log2(longest)))
    q = 1 << int(np.ceil(np.log2(max(want, 16))))
    return int(min(p, q))


def segment_ffts(x: np.ndarray, fs: float, ws: WelchSettings, nperseg: int) -> tuple[np.ndarray, np.ndarray, float]:
    """(freq [Hz], FFTs of the windowed, detrended segments (n_seg, n_freq), density scale).

    Parameters
    ----------
    x : (n,) ndarray
        Samples.
    fs : float
        Sample rate [Hz].
    ws : WelchSettings
        Window and overlap.
    nperseg : int
        Segment length [samples].

    Returns
    -------
    freq : (nperseg // 2 + 1,) ndarray
        [Hz]
    ffts : (n_seg, nperseg // 2 + 1) complex ndarray
        The segments' one-sided FFTs.
    scale : float
        The density scale of a cross-spectrum [1/Hz].
    """
    noverlap = nperseg // 2 if ws.noverlap is None else ws.noverlap
    if not 0 <= noverlap < nperseg:
        msg = f"noverlap: expected 0 <= noverlap < nperseg ({nperseg}), got {noverlap}"
        raise ParameterError(msg)
    if x.size < nperseg:
        msg = f"nperseg: {nperseg} is longer than the record ({x.size} samples)"
        raise ParameterError(msg)
    win = scipy.signal.get_window(ws.window, nperseg)
    step = nperseg - noverlap
    segs = np.lib.stride_tricks.sliding_window_view(x, nperseg)[::step]
    if ws.detrend == "constant":
        segs = segs - segs.mean(axis=1, keepdims=True)
    elif ws.detrend == "linear":
        segs = scipy.signal.detrend(segs, axis=1, type="linear")
    elif ws.detrend not in (False, None, "none"):
        msg = f"detrend: expected 'constant', 'linear' or False, got {ws.detrend!r}"
        raise ParameterError(msg)
    X = np.fft.rfft(segs * win, axis=1)
    scale = 1.0 / (fs * (win * win).sum())
    return np.fft.rfftfreq(nperseg, 1.0 / fs), X, scale


def _average(P: np.ndarray, how: str) -> np.ndarray:
    if how == "mean":
        return P.mean(axis=0)
    if how == "median":
        msg = "average: only 'mean' is supported by the shared-FFT estimator"
        raise ParameterError(msg)
    msg = f'average must be "mean", got {how!r}'
    raise ParameterError(msg)


def _one_sided(P: np.ndarray, nperseg: int) -> np.ndarray:
    P = P.copy()
    if nperseg % 2:
        P[1:] *= 2.0
    else:
        P[1:-1] *= 2.0
    return P


@dataclass(frozen=True, eq=False)
class SpectralEstimate:
    """Welch spectra of one input against several outputs (one-sided densities)."""

    freq: np.ndarray          # (n_f,) Hz
    Puu: np.ndarray           # (n_f,) input auto-spectrum
    Pyy: np.ndarray           # (n_out, n_f)
    Puy: np.ndarray           # (n_out, n_f) cross-spectra conj(U) Y
    nperseg: int
    n_segments: int

    def frf(self, estimator: str = "H1") -> np.ndarray:
        """(n_out, n_f) FRF estimate: H1 = Puy/Puu, H2 = Pyy/Pyu, Hv = geometric mean with H1's phase.

        Parameters
        ----------
        estimator : {"H1", "H2", "Hv"}
            The estimator.

        Returns
        -------
        (n_out, n_f) complex ndarray
            In the outputs' units per unit of the input.
        """
        if estimator not in ESTIMATORS:
            msg = f"estimator: expected one of {', '.join(ESTIMATORS)}, got {estimator!r}"
            raise ParameterError(msg)
        with np.errstate(divide="ignore", invalid="ignore"):
            H1 = self.Puy / self.Puu
            if estimator == "H1":
                return H1
            H2 = self.Pyy / np.conj(self.Puy)
            if estimator == "H2":
                return H2
            return np.sqrt(np.abs(H1) * np.abs(H2)) * np.exp(1j * np.angle(H1))

    def coherence(self) -> np.ndarray:
        """(n_out, n_f) magnitude-squared coherence |Puy|^2 / (Puu Pyy).

        Returns
        -------
        (n_out, n_f) ndarray
            In [0, 1].
        """
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.abs(self.Puy) ** 2 / (self.Puu * self.Pyy)


def welch_frf(u: np.ndarray, ys: list[np.ndarray], fs: float, ws: WelchSettings = WelchSettings(), *,
              nperseg: int | None = None) -> SpectralEstimate:
    """Welch spectra of input ``u`` against each of ``ys`` (same length, sampled at ``fs`` [Hz]).

    Each channel's segment FFTs are computed once and reused for every pair.

    Parameters
    ----------
    u : (n,) ndarray
        Input samples.
    ys : list of (n,) ndarray
        Output samples.
    fs : float
        Sample rate [Hz].
    ws : WelchSettings
        Window, overlap, detrending.
    nperseg : int, optional
        Segment length [samples] (default from the settings or the record).

    Returns
    -------
    SpectralEstimate
        Frequencies [Hz], auto- and cross-spectra, averages.
    """
    nper = nperseg or ws.nperseg
    if nper is None:
        msg = "nperseg: give a segment length"
        raise ParameterError(msg)
    f, U, scale = segment_ffts(np.asarray(u, dtype=float), fs, ws, nper)
    Puu = _one_sided(_average((U.conj() * U).real, ws.average) * scale, nper)
    Pyy, Puy = [], []
    for y in ys:
        _, Y, _ = segment_ffts(np.asarray(y, dtype=float), fs, ws, nper)
        Pyy.append(_one_sided(_average((Y.conj() * Y).real, ws.average) * scale, nper))
        Puy.append(_one_sided(_average(U.conj() * Y, ws.average) * scale, nper))
    return SpectralEstimate(freq=f, Puu=Puu, Pyy=np.array(Pyy), Puy=np.array(Puy), nperseg=nper,
                            n_segments=U.shape[0])


def validity_band(freq: np.ndarray, coh: np.ndarray, threshold: float, f_lo: float | None = None,
                  f_hi: float | None = None, *, bridge: float = 1.15) -> tuple[np.ndarray, float, float]:
    """(mask, f_low, f_high) of an FRF's validity.

    ``mask``: the bins with coherence >= ``threshold`` inside the excitation band ``[f_lo, f_hi]``.
    The band is the widest group of valid bins, where a dip (an anti-resonance, a notch of the
    excitation) narrower than a factor ``bridge`` in frequency does not split a group; the bins of such a
    dip stay out of ``mask``.  (nan, nan) if no bin is valid.

    Parameters
    ----------
    freq : (n,) ndarray
        Bin frequencies [Hz].
    coh : (n,) ndarray
        Coherence, or an equivalent coherence.
    threshold : float
        The lowest coherence of a valid bin.
    f_lo, f_hi : float, optional
        The excitation band [Hz].
    bridge : float
        The widest dip ratio that does not split the band.

    Returns
    -------
    mask : (n,) bool ndarray
    f_low, f_high : float
        The band's edges [Hz].
    """
    mask = coh >= threshold
    if f_lo is not None:
        mask &= freq >= f_lo
    if f_hi is not None:
        mask &= freq <= f_hi
    mask &= freq > 0
    idx = np.flatnonzero(mask)
    if idx.size == 0:
        return mask, float("nan"), float("nan")
    f = freq[idx]
    breaks = np.flatnonzero(f[1:] / f[:-1] > bridge)
    starts = np.concatenate([[0], breaks + 1])
    stops = np.concatenate([breaks, [idx.size - 1]])
    k = int(np.argmax(np.log(f[stops] / f[starts]) + 1e-12 * (stops - starts)))
    return mask, float(f[starts[k]]), float(f[stops[k]])


def band_bins(freq: np.ndarray, valid: np.ndarray, band: tuple[float, float] | np.ndarray) -> np.ndarray:
    """The valid bins inside a validity band: those an FRF's table states, its figure shades and the fit uses.

    Parameters
    ----------
    freq : (n,) ndarray
        Bin frequencies [Hz].
    valid : (n,) bool ndarray
        The valid bins (:func:`validity_band`'s mask).
    band : (float, float)
        The band's edges [Hz] (nan: none, and no bin).

    Returns
    -------
    (n,) bool ndarray
    """
    return valid & (freq >= band[0]) & (freq <= band[1])


def band_reasons(freq: np.ndarray, coh: np.ndarray, threshold: float, band: tuple[float, float],
                 f_lo: float | None = None, f_hi: float | None = None, *, bridge: float = 1.15) -> tuple[str, str]:
    """What sets each edge of a validity band (:func:`validity_band`): the cause, in words.

    Below the low edge (above the high edge) the next bin is outside the excitation band; or its coherence is
    below ``threshold``; or it is valid but too far in frequency to join the band (the next bin is more than
    a factor ``bridge`` away: the frequency resolution, at the lowest bins); or there is no bin beyond.

    Parameters
    ----------
    freq : (n,) ndarray
        Bin frequencies [Hz].
    coh : (n,) ndarray
        Coherence (or equivalent coherence) of the FRF.
    threshold : float
        The validity threshold it was held to.
    band : (float, float)
        The band's edges [Hz], bins of ``freq``.
    f_lo, f_hi : float, optional
        The excitation band the estimate's bins were held to [Hz].
    bridge : float
        :func:`validity_band`'s bridge.

    Returns
    -------
    low, high : str
    """
    lo, hi = band
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return "no valid bin", "no valid bin"
    df = float(freq[1] - freq[0]) if freq.size > 1 else float("nan")
    i, j = int(np.argmin(np.abs(freq - lo))), int(np.argmin(np.abs(freq - hi)))

    def cause(k: int, edge: float, limit: float | None, below: bool) -> str:
        if k < 0 or k >= freq.size or freq[k] <= 0:
            return (f"the lowest bin (the frequency resolution, {df:.3g} Hz)" if below else
                    "the highest bin of the estimate")
        if limit is not None and (freq[k] < limit if below else freq[k] > limit):
            return f"the excitation's band ({'from' if below else 'to'} {limit:.3g} Hz)"
        if coh[k] < threshold:
            return f"the coherence, below {threshold:.3g} ({coh[k]:.3g} at {freq[k]:.3g} Hz)"
        return (f"the frequency resolution (the next bin, {freq[k]:.3g} Hz, is more than {bridge:g} times "
                f"{'below' if below else 'above'} {edge:.3g} Hz)")

    return cause(i - 1, lo, f_lo, True), cause(j + 1, hi, f_hi, False)


@dataclass(frozen=True, eq=False)
class LpmEstimate:
    """FRFs by the local polynomial method, with the standard error of each bin.

    ``H`` and ``sigma`` are (n_out, n_f); ``sigma`` is the standard deviation of the complex estimate
    (circular: the magnitude and the phase each have about ``sigma/sqrt 2``); ``dof`` is the noise
    estimate's degrees of freedom per bin.
    """

    freq: np.ndarray
    H: np.ndarray
    sigma: np.ndarray
    Puu: np.ndarray
    Pyy: np.ndarray
    half_width: int
    order: int
    dof: int

    def equivalent_coherence(self) -> np.ndarray:
        """The coherence a one-average estimate with this random error would have.

        1/(1 + 2 (sigma/|H|)^2): the coherence a one-average estimate with this random error would have, so that
        coherence thresholds and the fit's weights sqrt(g/(1-g)) = |H|/(sqrt 2 sigma) carry over.

        Returns
        -------
        (n_out, n_f) ndarray
            In [0, 1].
        """
        with np.errstate(divide="ignore", invalid="ignore"):
            rel = self.sigma / np.abs(self.H)
        return 1.0 / (1.0 + 2.0 * rel * rel)


def lpm_dof(half_width: int, order: int) -> int:
    """Degrees of freedom left to the noise at one bin of :func:`lpm_frf`.

    Degrees of freedom left to the noise at one bin of :func:`lpm_frf`: 2n+1 bins less the 2(R+1) coefficients of the
    FRF's and the transient's polynomials.

    Parameters
    ----------
    half_width : int
        n, the local window's half width [bins].
    order : int
        R, the polynomials' degree.

    Returns
    -------
    int
    """
    return 2 * int(half_width) + 1 - 2 * (int(order) + 1)


def lpm_frf(u: np.ndarray, ys: list[np.ndarray], fs: float, f_lo: float, f_hi: float, *, half_width: int = 12,
            order: int = 2) -> LpmEstimate:
    """FRFs of ``ys`` to ``u`` by the local polynomial method (Pintelon and Schoukens) on the full record.

    At each DFT bin k of the band ``[f_lo, f_hi]`` [Hz], the 2n+1 bins k-n..k+n (n = ``half_width``) are
    fitted by least squares with ``Y(k+r) = H(k+r) U(k+r) + T(k+r)``, where H and the transient T (the
    leakage of whatever starts or stops inside the record, such as a mode still ringing at its end) are
    polynomials of degree ``order`` in r.  H(k) is the constant term of H's polynomial.  The residual
    gives the noise variance with 2n+1 - 2(order+1) degrees of freedom, and with it the standard error of
    H(k).  Unlike Welch's, the estimate has no windowing bias on a swept excitation, and its error bar is
    estimated from the record itself rather than implied by a coherence of a few effective averages.

    Parameters
    ----------
    u : (N,) ndarray
        Input samples.
    ys : list of (N,) ndarray
        Output samples.
    fs : float
        Sample rate [Hz].
    f_lo, f_hi : float
        The band estimated [Hz].
    half_width : int
        n [bins].
    order : int
        R.

    Returns
    -------
    LpmEstimate
        Frequencies [Hz], H (n_out, n_f), its standard error, degrees of freedom.
    """
    u = np.asarray(u, dtype=float)
    n, R = int(half_width), int(order)
    dof = lpm_dof(n, R)
    if dof < 1:
        msg = f"lpm: half_width {n} leaves no degree of freedom for the noise with order {R}"
        raise ParameterError(msg)
    N = u.size
    U = np.fft.rfft(u - u.mean())
    f = np.fft.rfftfreq(N, 1.0 / fs)
    k0 = max(n + 1, int(np.ceil(f_lo * N / fs)))
    k1 = min(f.size - n - 1, int(np.floor(f_hi * N / fs)))
    if k1 < k0:
        msg = f"lpm: the band {f_lo:g}-{f_hi:g} Hz holds no bin of a {N / fs:g} s record"
        raise ParameterError(msg)
    ks = np.arange(k0, k1 + 1)
    r = np.arange(-n, n + 1)
    idx = ks[:, None] + r[None, :]                                   # (K, 2n+1)
    powers = (r[:, None] / n) ** np.arange(R + 1)[None, :]         # (2n+1, R+1), scaled for conditioning
    A = np.concatenate([U[idx][:, :, None] * powers[None], np.broadcast_to(powers[None], (ks.size, *powers.shape))],
                       axis=2)                                       # (K, 2n+1, 2R+2)
    AH = np.conj(np.swapaxes(A, 1, 2))
    Ginv = np.linalg.inv(AH @ A)                                     # (K, 2R+2, 2R+2)
    P = Ginv @ AH                                                    # the least-squares solution operator
    scale = 2.0 / (fs * N)                                           # one-sided density of a rectangular window
    Hs, sig, Pyy = [], [], []
    for y in ys:
        Y = np.fft.rfft(np.asarray(y, dtype=float) - np.mean(y))
        Yr = Y[idx]
        theta = np.einsum("kij,kj->ki", P, Yr)
        res = Yr - np.einsum("kij,kj->ki", A, theta)
        s2 = np.sum(np.abs(res) ** 2, axis=1) / dof
        Hs.append(theta[:, 0])
        sig.append(np.sqrt(s2 * np.maximum(Ginv[:, 0, 0].real, 0.0)))
        Pyy.append(np.abs(Y[ks]) ** 2 * scale)
    return LpmEstimate(freq=f[ks], H=np.array(Hs), sigma=np.array(sig), Puu=np.abs(U[ks]) ** 2 * scale,
                       Pyy=np.array(Pyy), half_width=n, order=R, dof=dof)
