"""The measurement chain of an FRF: held inputs, their sensors, commanded inputs."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from pipeline.errors import SignalError
from pipeline.model.frf import zoh_factor
from pipeline.signals.chain import MeasurementChain, held_sensor_response, sensor_response
from pipeline.signals.conditioning import to_si

FREQ = np.geomspace(0.5, 2000.0, 200)


def test_held_sensor_response_against_scipys_zoh_discretisation() -> None:
    hold, fc = 10_000.0, 1000.0
    tau = 1.0 / (2 * np.pi * fc)
    num, den, _ = scipy.signal.cont2discrete(([1.0], [tau, 1.0]), 1.0 / hold, method="zoh")
    _, h = scipy.signal.freqz(num.ravel(), den, worN=FREQ, fs=hold)
    np.testing.assert_allclose(held_sensor_response(fc, hold, FREQ) * zoh_factor(FREQ, hold), h, rtol=1e-10)
    # far below the hold rate it is the continuous meter; at 100 Hz the staircase's aliasing is 0.19 deg
    low = FREQ < 10.0
    np.testing.assert_allclose(held_sensor_response(fc, hold, FREQ[low]), sensor_response(fc, FREQ[low]), rtol=5e-4)
    r = held_sensor_response(fc, hold, np.array([100.0])) / sensor_response(fc, np.array([100.0]))
    assert np.degrees(np.angle(r[0])) == pytest.approx(-0.187, abs=0.005)
    assert np.all(held_sensor_response(None, hold, FREQ) == 1.0)


def test_the_hold_enters_only_through_a_commanded_input() -> None:
    chain = MeasurementChain(10_000.0, {"T6": 1000.0}, frozenset({"w_ref"}))
    assert chain.input_hold_hz("w_ref") == 10_000.0
    assert chain.input_hold_hz("T6") is None
    np.testing.assert_allclose(chain.response(FREQ, "w_ref", "w6"), zoh_factor(FREQ, 10_000.0))
    np.testing.assert_allclose(chain.response(FREQ, "T6", "w3"), 1.0 / held_sensor_response(1000.0, 10_000.0, FREQ))
    # without a hold rate the sensors are the continuous ones
    np.testing.assert_allclose(MeasurementChain(None, {"T6": 1000.0}).response(FREQ, "T6", "w3"),
                               1.0 / sensor_response(1000.0, FREQ))


def test_counts_of_an_interpolated_encoder() -> None:
    rad, kind = to_si(np.array([0.0, 614_400.0]), "counts", ppr=9600, interpolation=64)
    assert kind == "angle"
    assert rad[1] == pytest.approx(2 * np.pi)
    rad, _ = to_si(np.array([38_400.0]), "counts", ppr=9600, quadrature=4)
    assert rad[0] == pytest.approx(2 * np.pi)
    for bad in (0, 2.5, "64", True):
        with pytest.raises(SignalError, match=r"w3.*'interpolation'"):
            to_si(np.array([1.0]), "counts", ppr=9600, interpolation=bad, where="w3")


def test_decimation_is_flat_in_the_passband() -> None:
    """Sines decimated 10 kHz -> 1 kHz by ingest's resampling keep their amplitude to 1e-5 up to 300 Hz."""
    from pipeline.records import Channel
    from pipeline.signals.conditioning import resample

    fs, n = 10_000.0, 200_000
    t = np.arange(n) / fs
    for f in (10.0, 45.0, 100.0, 300.0):
        ch = resample(Channel("w6", 0.0, fs, np.sin(2 * np.pi * f * t), "rad/s", "test"), 1000.0, 0.0, n // 10)
        tt = np.arange(n // 10) / 1000.0
        m = slice(2000, -2000)
        a, b = np.linalg.lstsq(np.c_[np.sin(2 * np.pi * f * tt[m]), np.cos(2 * np.pi * f * tt[m])],
                               ch.values[m], rcond=None)[0]
        assert abs(np.hypot(a, b) - 1) < 1e-5, f
        assert abs(b) < 1e-6, f
    # and what would alias back into the band is 100 dB down (encoder quantisation noise grows with f^2)
    for f in (620.0, 700.0, 1300.0):
        ch = resample(Channel("w6", 0.0, fs, np.sin(2 * np.pi * f * t), "rad/s", "test"), 1000.0, 0.0, n // 10)
        assert np.max(np.abs(ch.values[2000:-2000])) < 1e-5, f


def test_decimation_ends_follow_the_local_trend() -> None:
    """An encoder speed (quantised counts, central differences, one-sided at the ends) decimated 10:1:
    its first and last samples stay within 2.5 times the interior's largest error.  Padded along the line
    through the end samples (scipy's padtype="line") they were off by up to 20 times (0.3 rad/s at the
    end, enough to leave a 2 % settling band)."""
    from pipeline.signals.conditioning import decimate, differentiate

    fs, cpr = 10_000.0, 16_384
    t = np.arange(60_000) / fs
    from pipeline.signals.conditioning import decimation_filter

    rng = np.random.default_rng(2)
    ours, scipys = [], []
    for _ in range(10):
        theta = 30.0 * t + rng.uniform(0, 1) + 0.01 * np.sin(2 * np.pi * 3 * t)
        w = differentiate(np.floor(theta * cpr / (2 * np.pi)) * 2 * np.pi / cpr, fs)
        true = 30.0 + 0.01 * 2 * np.pi * 3 * np.cos(2 * np.pi * 3 * t[::10])
        y = decimate(w, 1, 10)
        z = scipy.signal.resample_poly(w, 1, 10, window=decimation_filter(1, 10), padtype="line")
        assert y.size == true.size
        inside = np.max(np.abs(y - true)[100:-100])
        ours.append(max(np.max(np.abs(y - true)[:20]), np.max(np.abs(y - true)[-20:])) / inside)
        scipys.append(max(np.max(np.abs(z - true)[:20]), np.max(np.abs(z - true)[-20:])) / inside)
    assert max(ours) < 2.5
    assert max(scipys) > 4.0
    # a record too short to extend is still decimated to the right length
    assert decimate(np.r_[np.zeros(100), np.ones(100)], 1, 10).size == 20
