"""Excitations (Eq. 10-11, 14-15) and the sensor models (Sect. 2.1)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import scipy.signal

from pipeline.errors import ParameterError
from pipeline.signals.excitation import Constant, LogChirp, Step
from pipeline.signals.sensors import (
    ED,
    EM2,
    T1_METER,
    Encoder,
    arrival_times_ns,
    drop_mask,
    speed_from_counts,
)


def test_log_chirp_instantaneous_frequency_is_eq11() -> None:
    ch = LogChirp(f0=0.5, f1=250.0, t1=20.0, mean=3.0, amplitude=2.0, t_start=1.0)
    t = np.linspace(1.0, 21.0, 2_000_001)
    f_inst = np.gradient(ch.phase(t), t) / (2 * np.pi)
    expected = 0.5 * (250.0 / 0.5) ** ((t - 1.0) / 20.0)
    np.testing.assert_allclose(f_inst[1:-1], expected[1:-1], rtol=1e-6)
    y = ch(t)
    assert y.max() == pytest.approx(5.0, abs=1e-6)
    assert y.min() == pytest.approx(1.0, abs=1e-6)
    np.testing.assert_array_equal(ch(np.array([0.0, 0.5, 30.0])), 3.0)   # the mean outside the sweep


def test_steps_and_constant() -> None:
    t = np.array([0.0, 0.999, 1.0, 5.0])
    np.testing.assert_array_equal(Step(1.0, 10.0, 20.0)(t), [20.0, 20.0, 30.0, 30.0])
    np.testing.assert_array_equal(Constant(4.0)(t), 4.0)
    with pytest.raises(ParameterError, match="f0"):
        LogChirp(f0=0.0, f1=10.0, t1=1.0)


def test_encoder_counts_are_integers_with_the_right_resolution() -> None:
    dt = 1e-4
    t = np.arange(0, 1.0, dt)
    omega = 20.0
    theta = 0.3 + omega * t
    for enc in (EM2, ED, Encoder("x", 1024, quadrature=1)):
        c = enc.counts(theta)
        assert c.dtype == np.int64
        assert c[0] == 0
        assert c[-1] == np.floor(omega * t[-1] * enc.counts_per_rev / (2 * np.pi))
        window = 10
        w = speed_from_counts(c, enc.counts_per_rev, dt, window)[window:]
        step = enc.resolution(window * dt)
        assert step == pytest.approx(2 * np.pi / (enc.counts_per_rev * window * dt))
        levels = np.unique(np.round(w / step, 6))
        np.testing.assert_allclose(levels, np.round(levels))          # multiples of the resolution
        assert np.all(np.abs(w - omega) <= step * (1 + 1e-9))          # within one count of the truth
        assert abs(w.mean() - omega) < step / 10                        # and unbiased on average


def test_an_encoder_zeroed_past_an_edge_counts_its_first_edge_sooner() -> None:
    """``phase``: the counter was zeroed that fraction of a count past an edge, so the first count comes
    after 1 - phase of a count's angle; the counts start at zero and stay within one count of the
    edge-zeroed counter's."""
    q = 2 * np.pi / 4096
    enc = Encoder("x", 1024)                                   # 4096 counts/rev in quadrature
    theta = 1.7 + q * np.array([0.0, 0.24, 0.26, 0.99, 1.01, 1.26, 100.3])
    np.testing.assert_array_equal(enc.counts(theta), [0, 0, 0, 0, 1, 1, 100])
    np.testing.assert_array_equal(replace(enc, phase=0.75).counts(theta), [0, 0, 1, 1, 1, 2, 101])
    rng = np.random.default_rng(5)
    walk = 1.7 + np.cumsum(rng.normal(0.0, 3 * q, 2000))
    for phase in rng.uniform(0, 1, 5):
        d = replace(enc, phase=float(phase)).counts(walk) - enc.counts(walk)
        assert d[0] == 0
        assert set(np.unique(d)) == {0, 1}


def test_torque_meter_bandwidth_noise_and_seed() -> None:
    dt = 1e-4
    t = np.arange(0, 0.2, dt)
    rng = np.random.default_rng(3)
    quiet = type(T1_METER)("q", 3000.0, 0.0, 1e-12)
    # the samples of a continuous first-order meter driven by a held torque: scipy's exact ZOH discretisation
    x = np.sin(2 * np.pi * 50 * t) + 0.3 * np.sin(2 * np.pi * 1700 * t)
    tau = 1.0 / (2 * np.pi * 3000.0)
    num, den, _ = scipy.signal.cont2discrete(([1.0], [tau, 1.0]), dt, method="zoh")
    ref = scipy.signal.lfilter(num.ravel(), den, x)
    np.testing.assert_allclose(quiet.measure(x, dt, rng), ref, atol=1e-9)
    # a step held from t1 is seen at t2, where it has reached 1 - exp(-2 pi fc dt)
    step = quiet.measure(np.r_[0.0, np.ones(99)], dt, rng)
    assert step[1] == 0.0
    assert step[2] == pytest.approx(1 - np.exp(-2 * np.pi * 3000 * dt), rel=1e-9)
    a = T1_METER.measure(np.zeros(1000), dt, np.random.default_rng(7))
    b = T1_METER.measure(np.zeros(1000), dt, np.random.default_rng(7))
    np.testing.assert_array_equal(a, b)
    assert 0.01 < a.std() < 0.04
    assert np.allclose(a / 0.01, np.round(a / 0.01))


def test_arrival_stamps_and_drops() -> None:
    rng = np.random.default_rng(0)
    t = np.arange(1000, dtype=np.int64) * 1_000_000
    arr = arrival_times_ns(t, 600_000.0, rng)      # jitter bigger than half the period
    assert np.all(np.diff(arr) > 0)
    assert np.all(arr >= t)
    keep = drop_mask(100_000, 0.01, rng)
    assert 0.985 < keep.mean() < 0.995
    with pytest.raises(ParameterError, match="drop fraction"):
        drop_mask(10, 1.0, rng)
