"""The Welch and LPM estimators pinned by exact cases: scipy's own spectra to round-off (odd and even
segments, every detrend, explicit overlaps), the estimators' definitions, the validity band's edges and
bridges, the default segment length, every refusal (``make mutation``; ``docs/testing.md``)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.signal

from pipeline.errors import ConfigError, ParameterError
from pipeline.signals.spectral import (
    SpectralEstimate,
    WelchSettings,
    default_nperseg,
    lpm_dof,
    lpm_frf,
    segment_ffts,
    validity_band,
    welch_frf,
)

RNG = np.random.default_rng(5)
U = RNG.standard_normal(4000)
B, A = scipy.signal.butter(2, 0.2)
Y = scipy.signal.lfilter(B, A, U) + 0.1 * RNG.standard_normal(U.size)
FS = 500.0


@pytest.mark.parametrize(("nperseg", "noverlap", "detrend", "window"), [
    (256, None, "constant", "hann"),
    (255, None, "constant", "hann"),          # odd: every bin but DC doubled
    (200, 150, "linear", "hamming"),
    (128, 0, False, "boxcar"),
])
def test_welch_spectra_are_scipys(nperseg: int, noverlap: int | None, detrend: str | bool, window: str) -> None:
    ws = WelchSettings(noverlap=noverlap, window=window, detrend=detrend)
    est = welch_frf(U, [Y, 2 * Y], FS, ws, nperseg=nperseg)
    kw = {"fs": FS, "nperseg": nperseg, "noverlap": noverlap, "window": window, "detrend": detrend}
    f, puu = scipy.signal.welch(U, **kw)
    _, pyy = scipy.signal.welch(Y, **kw)
    _, puy = scipy.signal.csd(U, Y, **kw)
    np.testing.assert_array_equal(est.freq, f)
    np.testing.assert_allclose(est.Puu, puu, rtol=1e-12)
    np.testing.assert_allclose(est.Pyy[0], pyy, rtol=1e-12)
    np.testing.assert_allclose(est.Pyy[1], 4 * pyy, rtol=1e-12)
    np.testing.assert_allclose(est.Puy[0], puy, rtol=1e-12, atol=1e-15)
    step = nperseg - (nperseg // 2 if noverlap is None else noverlap)
    assert est.n_segments == (U.size - nperseg) // step + 1
    assert est.nperseg == nperseg


def test_the_estimators_are_their_definitions() -> None:
    puu = np.array([2.0, 4.0])
    pyy = np.array([[8.0, 1.0]])
    puy = np.array([[2.0 + 2.0j, 1.0j]])
    est = SpectralEstimate(np.array([1.0, 2.0]), puu, pyy, puy, 16, 3)
    h1 = puy / puu
    h2 = pyy / np.conj(puy)
    np.testing.assert_allclose(est.frf("H1"), h1, rtol=1e-15)
    np.testing.assert_allclose(est.frf(), h1, rtol=1e-15)
    np.testing.assert_allclose(est.frf("H2"), h2, rtol=1e-15)
    hv = est.frf("Hv")
    np.testing.assert_allclose(np.abs(hv), np.sqrt(np.abs(h1) * np.abs(h2)), rtol=1e-15)
    np.testing.assert_allclose(np.angle(hv), np.angle(h1), rtol=1e-15)
    np.testing.assert_allclose(est.coherence(), np.abs(puy) ** 2 / (puu * pyy), rtol=1e-15)
    assert est.coherence()[0, 0] == pytest.approx(0.5, abs=1e-15)
    with pytest.raises(ParameterError, match=r"^estimator: expected one of H1, H2, Hv, got 'H3'$"):
        est.frf("H3")


def test_h1_of_a_known_filter_and_its_phase_sign() -> None:
    est = welch_frf(U, [scipy.signal.lfilter(B, A, U)], FS, WelchSettings(), nperseg=512)
    _, h = scipy.signal.freqz(B, A, worN=est.freq, fs=FS)
    good = est.freq < 0.3 * FS / 2
    np.testing.assert_allclose(est.frf("H1")[0][good], h[good], rtol=0.05, atol=0.02)
    assert np.all(np.angle(est.frf("H1")[0][5:40]) < 0)               # a low-pass lags


@pytest.mark.parametrize(("n", "fs", "f_low", "want"), [
    (10_000, 1000.0, 1.0, 2048),       # longest 2222 -> 2048; 2 fs / f_low = 2000 -> 2048
    (10_000, 1000.0, None, 2048),
    (10_000, 1000.0, 10.0, 256),
    (10_000, 1000.0, 100.0, 32),       # 20 -> 32
    (10_000, 1000.0, 1000.0, 16),      # at least 16
    (50, 1000.0, 1.0, 16),             # a short record: 16
])
def test_the_default_segment_length(n: int, fs: float, f_low: float | None, want: int) -> None:
    assert default_nperseg(n, fs, f_low) == want


@pytest.mark.parametrize(("kwargs", "needle"), [
    ({"nperseg": 7}, r"^nperseg: expected at least 8 samples per segment, got 7$"),
    ({"nperseg": 16, "noverlap": 16}, r"^noverlap: expected 0 <= noverlap < nperseg, got 16$"),
    ({"noverlap": -1}, r"^noverlap: expected 0 <= noverlap < nperseg, got -1$"),
    ({"window": "nope"}, r"^window: 'nope' is not a window scipy.signal.get_window knows"),
    ({"detrend": "quadratic"}, r"^detrend: expected 'constant', 'linear' or false, got 'quadratic'$"),
    ({"average": "mode"}, r"^average: expected 'mean' or 'median', got 'mode'$"),
])
def test_welch_settings_that_make_no_sense_are_refused(kwargs: dict[str, object], needle: str) -> None:
    with pytest.raises(ConfigError, match=needle):
        WelchSettings(**kwargs)             # type: ignore[arg-type]


def test_the_boundaries_of_the_welch_settings_are_allowed() -> None:
    assert WelchSettings(nperseg=8, noverlap=7).nperseg == 8
    assert WelchSettings(noverlap=0).noverlap == 0
    assert WelchSettings(noverlap=500).noverlap == 500          # no nperseg yet: checked against it later


def test_segment_refusals() -> None:
    with pytest.raises(ParameterError, match=r"^noverlap: expected 0 <= noverlap < nperseg \(64\), got 64$"):
        segment_ffts(U, FS, WelchSettings(noverlap=64), 64)
    with pytest.raises(ParameterError, match=r"^nperseg: 5000 is longer than the record \(4000 samples\)$"):
        segment_ffts(U, FS, WelchSettings(), 5000)
    _, X, scale = segment_ffts(U, FS, WelchSettings(), 4000)                 # exactly the record: one segment
    assert X.shape == (1, 2001)
    assert scale == pytest.approx(1.0 / (FS * np.sum(scipy.signal.get_window("hann", 4000) ** 2)), rel=1e-15)
    with pytest.raises(ParameterError, match=r"^average: only 'mean' is supported by the shared-FFT estimator$"):
        welch_frf(U, [Y], FS, WelchSettings(average="median"), nperseg=256)
    from pipeline.signals.spectral import _average

    with pytest.raises(ParameterError, match=r"""^average must be "mean", got 'mode'$"""):
        _average(np.ones((2, 3)), "mode")
    # settings made without their checks: "none" is no detrend, anything else is refused
    from types import SimpleNamespace

    raw = SimpleNamespace(noverlap=None, window="hann", detrend="none")
    _, X0, _ = segment_ffts(U, FS, raw, 64)                                     # type: ignore[arg-type]
    _, X1, _ = segment_ffts(U, FS, WelchSettings(detrend=False), 64)
    np.testing.assert_array_equal(X0, X1)
    with pytest.raises(ParameterError, match=r"^detrend: expected 'constant', 'linear' or False, got 'cubic'$"):
        segment_ffts(U, FS, SimpleNamespace(noverlap=None, window="hann", detrend="cubic"), 64)  # type: ignore[arg-type]
    with pytest.raises(ParameterError, match=r"^nperseg: give a segment length$"):
        welch_frf(U, [Y], FS, WelchSettings())


def test_the_validity_band_is_the_widest_group_of_valid_bins() -> None:
    f = np.array([0.0, 1.0, 1.1, 1.2, 2.0, 2.1, 2.2, 2.3, 8.0, 9.0])
    coh = np.array([1.0, 0.95, 0.9, 0.95, 0.95, 0.95, 0.95, 0.95, 0.99, 0.99])
    mask, lo, hi = validity_band(f, coh, 0.9)
    np.testing.assert_array_equal(mask, [False, True, True, True, True, True, True, True, True, True])  # DC out
    assert (lo, hi) == (1.0, 1.2)                  # 1.2 -> 2.0 and 2.3 -> 8 break; log(1.2/1) is the widest
    # on the threshold is valid, and the excitation band's ends are inclusive
    mask, lo, hi = validity_band(f, coh, 0.95, f_lo=2.0, f_hi=2.2)
    np.testing.assert_array_equal(np.flatnonzero(mask), [4, 5, 6])
    assert (lo, hi) == (2.0, 2.2)
    # a wider bridge joins the groups
    _, lo, hi = validity_band(f, coh, 0.9, bridge=5.0)
    assert (lo, hi) == (1.0, 9.0)
    mask, lo, hi = validity_band(f, coh, 0.999)
    assert not mask.any()
    assert math.isnan(lo)
    assert math.isnan(hi)


@pytest.mark.parametrize(("f", "want"), [
    ([1.0, 2.0, 10.0, 12.0, 16.0, 20.0], (10.0, 20.0)),     # 1-2 (2 bins) and 10-20 (4 bins): log 2 either way
    ([1.0, 1.2, 1.6, 2.0, 10.0, 20.0], (1.0, 2.0)),        # 1-2 (4 bins) and 10-20 (2 bins)
])
def test_equal_groups_the_one_with_more_bins_wins(f: list[float], want: tuple[float, float]) -> None:
    _, lo, hi = validity_band(np.array(f), np.ones(6), 0.5, bridge=2.5)
    assert (lo, hi) == want


def test_a_gap_of_exactly_the_bridge_does_not_split() -> None:
    f = np.array([1.0, 1.15, 5.0])
    assert f[1] / f[0] == 1.15
    _, lo, hi = validity_band(f, np.ones(3), 0.5, bridge=1.15)
    assert (lo, hi) == (1.0, 1.15)


def test_empty_bins_give_inf_and_nan_without_a_warning() -> None:
    est = SpectralEstimate(np.array([1.0, 2.0, 3.0]), np.array([0.0, 0.0, 1.0]), np.array([[1.0, 0.0, 1.0]]),
                           np.array([[1.0 + 0j, 0j, 1.0 + 0j]]), 16, 3)
    for name in ("H1", "H2", "Hv"):
        h = est.frf(name)
        assert np.isfinite(h[0, 2])
        assert not np.isfinite(h[0, 1])                             # 0 / 0
        assert np.isfinite(h[0, 0]) == (name == "H2")               # 1 / Puu = 0: H1 (and Hv) only
    c = est.coherence()
    assert np.isinf(c[0, 0])
    assert np.isnan(c[0, 1])
    assert c[0, 2] == 1.0
    from pipeline.signals.spectral import LpmEstimate

    lp = LpmEstimate(np.array([1.0, 2.0]), np.array([[0j, 0j]]), np.array([[1.0, 0.0]]), np.ones(2), np.ones((1, 2)),
                     3, 2, 1)
    eq = lp.equivalent_coherence()
    assert eq[0, 0] == 0.0                          # sigma / 0 = inf: no coherence
    assert np.isnan(eq[0, 1])                       # 0 / 0


def test_lpm_degrees_of_freedom() -> None:
    assert lpm_dof(12, 2) == 19
    assert lpm_dof(3, 2) == 1
    assert lpm_dof(2, 2) == -1


def test_lpm_is_exact_on_a_noise_free_periodic_response() -> None:
    n = 2048
    t = np.arange(n)
    u = np.sin(2 * np.pi * 37 * t / n) + RNG.standard_normal(n)
    U_ = np.fft.rfft(u - u.mean())
    k = np.arange(U_.size)
    h = 2.0 * np.exp(-1j * 2 * np.pi * k * 3 / n)               # a pure 3-sample delay: H is smooth in k
    y = np.fft.irfft(U_ * h, n)
    est = lpm_frf(u, [y], 1000.0, 10.0, 200.0, half_width=6, order=2)
    kk = np.round(est.freq * n / 1000.0).astype(int)
    np.testing.assert_allclose(est.H[0], h[kk], rtol=2e-5)     # a quadratic over 13 bins of a phase ramp
    assert np.all(est.sigma[0] < 1e-4)
    assert est.dof == 7
    assert est.half_width == 6
    assert est.order == 2
    assert est.freq[0] >= 10.0
    assert est.freq[-1] <= 200.0
    np.testing.assert_allclose(est.Puu, np.abs(U_[kk]) ** 2 * 2.0 / (1000.0 * n), rtol=1e-12)
    np.testing.assert_allclose(est.Pyy[0], np.abs(np.fft.rfft(y - y.mean())[kk]) ** 2 * 2.0 / (1000.0 * n),
                               rtol=1e-12)
    coh = est.equivalent_coherence()
    assert np.all(coh[0] > 1 - 1e-8)


def _lpm_at(u: np.ndarray, y: np.ndarray, k: int, n: int, order: int) -> tuple[complex, float]:
    """The LPM at one bin, by a least-squares solve written here: Y(k+r) = H(r) U(k+r) + T(r) for r = -n..n."""
    Uf, Yf = np.fft.rfft(u - u.mean()), np.fft.rfft(y - y.mean())
    r = np.arange(-n, n + 1)
    cols = [Uf[k + r] * r ** q for q in range(order + 1)] + [r.astype(complex) ** q for q in range(order + 1)]
    A_ = np.stack(cols, axis=1)
    theta, *_ = np.linalg.lstsq(A_, Yf[k + r], rcond=None)
    res = Yf[k + r] - A_ @ theta
    s2 = np.sum(np.abs(res) ** 2) / (2 * n + 1 - 2 * (order + 1))
    return complex(theta[0]), float(np.sqrt(s2 * np.linalg.inv(A_.conj().T @ A_)[0, 0].real))


def test_lpm_is_the_local_least_squares_fit_with_its_error() -> None:
    rng = np.random.default_rng(9)
    u = rng.standard_normal(1024)
    y = scipy.signal.lfilter(B, A, u) + 0.2 * rng.standard_normal(1024)
    est = lpm_frf(u, [y], 1024.0, 1.0, 511.0)                   # the defaults: half width 12, order 2
    assert (est.half_width, est.order, est.dof) == (12, 2, 19)
    assert est.freq[0] == 13.0                                 # the first bin with 12 on either side
    assert est.freq[-1] == 513.0 - 13.0                        # the last: 12 bins below the Nyquist bin 512
    for k in (13, 100, 250, 500):
        h, s = _lpm_at(u, y, k, 12, 2)
        assert est.H[0, k - 13] == pytest.approx(h, rel=1e-9)
        assert est.sigma[0, k - 13] == pytest.approx(s, rel=1e-9)
    one = lpm_frf(u, [y], 1024.0, 40.0, 40.0, half_width=3, order=2)        # one bin, one degree of freedom
    assert one.freq.tolist() == [40.0]
    assert one.dof == 1
    h, s = _lpm_at(u, y, 40, 3, 2)
    assert one.H[0, 0] == pytest.approx(h, rel=1e-9)
    assert one.sigma[0, 0] == pytest.approx(s, rel=1e-9)


def test_lpm_refusals() -> None:
    with pytest.raises(ParameterError, match=r"^lpm: half_width 2 leaves no degree of freedom for the noise"):
        lpm_frf(U, [Y], FS, 1.0, 100.0, half_width=2, order=2)
    with pytest.raises(ParameterError, match=r"^lpm: the band 300-400 Hz holds no bin of a 8 s record$"):
        lpm_frf(U, [Y], FS, 300.0, 400.0)
