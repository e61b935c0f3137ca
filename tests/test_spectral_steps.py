"""Welch FRF estimation (against scipy, conventions pinned) and step metrics (against MATLAB's stepinfo)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from pipeline.errors import ParameterError, SignalError
from pipeline.signals.spectral import WelchSettings, default_nperseg, validity_band, welch_frf
from pipeline.signals.stepinfo import disturbance_info, stepinfo


def test_welch_equals_scipy_csd_and_coherence_for_every_pair() -> None:
    rng = np.random.default_rng(0)
    n, fs = 200_000, 5000.0
    u = rng.normal(size=n)
    ys = [scipy.signal.lfilter([1, 0.3], [1, -0.8, 0.2], u) + 0.2 * rng.normal(size=n) for _ in range(3)]
    for ws in (WelchSettings(), WelchSettings(window="hamming", noverlap=1000, detrend="linear")):
        est = welch_frf(u, ys, fs, ws, nperseg=4096)
        kw = {"fs": fs, "nperseg": 4096, "window": ws.window, "noverlap": ws.noverlap, "detrend": ws.detrend}
        _, Puu = scipy.signal.welch(u, **kw)
        np.testing.assert_allclose(est.Puu, Puu, rtol=1e-12)
        for i, y in enumerate(ys):
            f, Puy = scipy.signal.csd(u, y, **kw)
            _, coh = scipy.signal.coherence(u, y, **kw)
            np.testing.assert_array_equal(est.freq, f)
            np.testing.assert_allclose(est.Puy[i], Puy, rtol=1e-12, atol=1e-12 * np.abs(Puy).max())
            np.testing.assert_allclose(est.coherence()[i], coh, rtol=1e-10, atol=1e-12)


def test_conjugation_convention_gives_a_delay_its_negative_phase() -> None:
    """y is u delayed by d samples: H1 must be exp(-j w d/fs), phase falling with frequency."""
    rng = np.random.default_rng(1)
    fs, d = 1000.0, 5
    u = rng.normal(size=100_000)
    y = np.concatenate([np.zeros(d), u[:-d]])
    est = welch_frf(u, [y], fs, nperseg=1024)
    f = est.freq[1:200]
    H = est.frf("H1")[0, 1:200]
    np.testing.assert_allclose(np.angle(H), np.angle(np.exp(-2j * np.pi * f * d / fs)), atol=0.02)


def test_h1_h2_hv_under_input_and_output_noise() -> None:
    """H1 is biased low by input noise, H2 high; Hv lies between; without input noise H1 is unbiased."""
    rng = np.random.default_rng(2)
    n, fs = 400_000, 1000.0
    u = rng.normal(size=n)
    y = 2.0 * u + 0.5 * rng.normal(size=n)
    um = u + 0.5 * rng.normal(size=n)
    est = welch_frf(um, [y], fs, nperseg=1024)
    h1, h2, hv = (np.median(np.abs(est.frf(e))) for e in ("H1", "H2", "Hv"))
    assert h1 == pytest.approx(2.0 / 1.25, rel=0.02)
    assert h2 > 2.0 > h1
    assert h1 < hv < h2
    clean = welch_frf(u, [y], fs, nperseg=1024)
    assert np.median(np.abs(clean.frf("H1"))) == pytest.approx(2.0, rel=0.01)
    with pytest.raises(ParameterError, match="estimator"):
        est.frf("H3")


def test_validity_band_and_default_segment() -> None:
    f = np.linspace(0, 100, 1001)
    coh = np.where((f > 2) & (f < 40), 0.99, 0.2)
    coh[300] = 0.5                                  # a single-bin dip inside is bridged
    mask, lo, hi = validity_band(f, coh, 0.9, 1.0, 80.0)
    assert not mask[300]
    assert lo == pytest.approx(2.1)
    assert hi == pytest.approx(39.9)
    _, lo2, _ = validity_band(f, coh, 0.9, 5.0, 80.0)        # the chirp band limits it too
    assert lo2 == pytest.approx(5.0)
    assert default_nperseg(600_000, 10_000.0, 0.5) == 65536
    assert default_nperseg(60_000, 1000.0, 0.2) == 8192      # capped to keep 8 segments


def test_stepinfo_against_matlab_documented_values() -> None:
    """MATLAB: stepinfo(tf([1 5 5],[1 1.65 5 6.5 2])): RiseTime 3.8456, SettlingTime 27.9762,
    Overshoot 7.4915, Peak 2.6873, PeakTime 8.0530 (MATLAB samples its response on its own grid, so the
    peak of the continuous response here is a little higher and later)."""
    t = np.linspace(0, 60, 600_001)
    _, y = scipy.signal.step(([1, 5, 5], [1, 1.65, 5, 6.5, 2]), T=t)
    s = stepinfo(t, y, yfinal=2.5)
    assert s.rise_time == pytest.approx(3.8456, abs=5e-3)
    assert s.settling_time == pytest.approx(27.9762, abs=1e-2)
    assert s.overshoot_pct == pytest.approx(7.4915, abs=0.03)
    assert s.peak == pytest.approx(2.6873, abs=1e-3)
    assert s.peak_time == pytest.approx(8.0530, abs=0.05)
    # a first-order lag: rise time ln(9) tau, settling ln(50) tau, no overshoot
    tau = 0.3
    y1 = 1 - np.exp(-t / tau)
    s1 = stepinfo(t, y1, yfinal=1.0)
    assert s1.rise_time == pytest.approx(np.log(9) * tau, rel=1e-4)
    assert s1.settling_time == pytest.approx(np.log(50) * tau, rel=1e-4)
    assert s1.overshoot_pct == 0.0
    with pytest.raises(SignalError, match="does not change"):
        stepinfo(t, np.ones_like(t))


def test_disturbance_metrics() -> None:
    t = np.linspace(-1, 3, 4001)
    y = 30 + np.where(t >= 0, 2.0 * (t / 0.2) * np.exp(1 - t / 0.2), 0.0)    # peak 2.0 at 0.2 s
    d = disturbance_info(t, y, band=0.1)
    assert d.level == pytest.approx(30.0)
    assert d.peak_deviation == pytest.approx(2.0, rel=1e-4)
    assert d.peak_deviation_pct == pytest.approx(100 * 2.0 / 30.0, rel=1e-4)
    assert d.peak_time == pytest.approx(0.2, abs=2e-3)
    assert 0.2 < d.recovery_time < 3.0
    assert abs(y[t >= d.recovery_time] - 30).max() <= 0.1


def _resonator(fs: float, f_n: float, zeta: float) -> tuple[np.ndarray, np.ndarray]:
    """A discrete (bilinear) second-order resonance: (b, a) for scipy.signal.lfilter."""
    w = 2 * np.pi * f_n
    return scipy.signal.bilinear([w * w], [1.0, 2 * zeta * w, w * w], fs)


def test_lpm_is_exact_on_a_swept_sine_where_welch_is_biased() -> None:
    """A lightly damped mode swept by a log chirp that ends while the mode still rings: the local
    polynomial method takes out the transient; Welch (50 %) is biased at the mode without any noise."""
    from pipeline.signals.excitation import LogChirp
    from pipeline.signals.spectral import lpm_frf

    fs, T = 1000.0, 40.0
    t = np.arange(int(fs * T)) / fs
    u = LogChirp(1.0, 100.0, T)(t)
    b, a = _resonator(fs, 30.0, 0.02)       # half-power band 1.2 Hz: wider than the 25-bin window (0.6 Hz)
    y = scipy.signal.lfilter(b, a, u)
    est = lpm_frf(u, [y], fs, 2.0, 90.0)
    _, H = scipy.signal.freqz(b, a, worN=est.freq, fs=fs)
    assert np.max(np.abs(est.H[0] / H - 1)) < 0.01
    w = welch_frf(u, [y], fs, nperseg=8192)
    sel = (w.freq > 2) & (w.freq < 90)
    _, Hw = scipy.signal.freqz(b, a, worN=w.freq[sel], fs=fs)
    assert np.max(np.abs(w.frf("H1")[0][sel] / Hw - 1)) > 0.05


def test_lpm_standard_error_is_calibrated() -> None:
    """With white output noise, about 95 % of the bins lie within 2 standard errors of the truth (|e|² of
    a circular complex error is exponential: P(|e| <= 2 sigma) = 1 - exp(-4) = 98 %)."""
    from pipeline.signals.spectral import lpm_frf

    rng = np.random.default_rng(3)
    fs, n = 1000.0, 60_000
    u = rng.normal(size=n)
    b, a = _resonator(fs, 40.0, 0.05)
    y = scipy.signal.lfilter(b, a, u) + 0.05 * rng.normal(size=n)
    est = lpm_frf(u, [y], fs, 5.0, 200.0)
    _, H = scipy.signal.freqz(b, a, worN=est.freq, fs=fs)
    z = np.abs(est.H[0] - H) / est.sigma[0]
    inside = np.mean(z <= 2.0)
    assert 0.95 < inside < 0.995, inside
    g = est.equivalent_coherence()[0]
    assert np.allclose(np.sqrt(g / (1 - g)), np.abs(est.H[0]) / (np.sqrt(2) * est.sigma[0]))
    with pytest.raises(ParameterError, match="no degree of freedom"):
        lpm_frf(u, [y], fs, 5.0, 200.0, half_width=2, order=2)
    with pytest.raises(ParameterError, match="holds no bin"):
        lpm_frf(u[:100], [y[:100]], fs, 5.0, 6.0)
