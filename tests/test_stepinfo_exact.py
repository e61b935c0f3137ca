"""Step metrics pinned by exact cases: coarse records whose crossings, bands and levels are known to the
last digit, so that a wrong interpolation, an off-by-one window or an inverted formula fails a test
(``make mutation`` measures how many such changes the tests catch; ``docs/testing.md``)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.signal

from pipeline import records
from pipeline.errors import ConfigError, SignalError
from pipeline.signals.stepinfo import (
    NOISE_BAND_FACTOR,
    STEP_FILTER_HZ,
    disturbance_info,
    metric_speed,
    noise_rms,
    record_step_metrics,
    stepinfo,
)

T10 = np.arange(10.0)
#: A coarse rise: 10 % is crossed between 0.05 (t = 1) and 0.3 (t = 2), 90 % between 0.6 (t = 3) and 0.95 (t = 4).
RAMP = np.array([0.0, 0.05, 0.3, 0.6, 0.95, 1.0, 1.0, 1.0, 1.0, 1.0])


def test_crossings_are_interpolated_between_coarse_samples() -> None:
    s = stepinfo(T10, RAMP, yfinal=1.0, target=1.25)
    assert s.rise_time == pytest.approx((3 + 0.3 / 0.35) - (1 + 0.05 / 0.25), abs=1e-12)
    # the last exit from the 2 % band: |y - 1| = 0.05 at t = 4, 0 at t = 5: 4 + (0.05 - 0.02) / 0.05
    assert s.settling_time == pytest.approx(4.6, abs=1e-12)
    assert s.overshoot_pct == 0.0
    assert s.undershoot_pct == 0.0
    assert s.peak == 1.0
    assert s.peak_time == 5.0                          # the first sample of the largest change
    assert s.initial == 0.0
    assert s.final == 1.0
    assert s.steady_state_error == pytest.approx(-0.25, abs=1e-15)


def test_a_falling_step_has_the_same_metrics_as_its_mirror() -> None:
    s = stepinfo(T10, 3.0 - 2.0 * RAMP, yfinal=1.0)
    assert s.rise_time == pytest.approx((3 + 0.3 / 0.35) - (1 + 0.05 / 0.25), abs=1e-12)
    assert s.settling_time == pytest.approx(4.6, abs=1e-12)
    assert s.peak == 2.0
    assert s.initial == 3.0


def test_a_crossing_on_a_plateau_is_its_first_sample() -> None:
    y = np.array([0.0, 0.1, 0.1, 0.5, 0.9, 0.9, 1.0, 1.0, 1.0, 1.0])
    s = stepinfo(T10, y, yfinal=1.0)
    assert s.rise_time == pytest.approx(4.0 - 1.0, abs=1e-12)     # 10 % first reached at t = 1, 90 % at t = 4


def test_a_crossing_in_the_first_interval_is_interpolated_and_a_level_at_the_first_sample_is_its_time() -> None:
    y = np.array([0.0, 0.5, 1.0, 1.0, 1.0, 1.0])
    s = stepinfo(np.arange(6.0), y, yfinal=1.0)
    assert s.rise_time == pytest.approx(1.8 - 0.2, abs=1e-12)
    full = stepinfo(np.arange(6.0) + 1.0, y, yfinal=1.0, rise_limits=(0.0, 1.0))
    assert full.rise_time == pytest.approx(3.0 - 1.0, abs=1e-12)   # 0 % at the first sample (t = 1)


@pytest.mark.parametrize("height", [1.0, 2.5, -4.0])
def test_overshoot_and_undershoot_are_relative_to_the_step(height: float) -> None:
    y = height * np.array([0.0, -0.1, 0.5, 1.2, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0])
    s = stepinfo(T10, y, yfinal=height)
    assert s.overshoot_pct == pytest.approx(20.0, abs=1e-9)
    assert s.undershoot_pct == pytest.approx(10.0, abs=1e-9)
    assert s.peak == pytest.approx(1.2 * abs(height), abs=1e-12)
    assert s.peak_time == 3.0


def test_what_is_never_reached_is_nan() -> None:
    s = stepinfo(T10, RAMP, yfinal=2.0)                             # 90 % of 2 is never reached
    assert math.isnan(s.rise_time)
    assert math.isnan(s.settling_time)                             # the record ends outside the band
    assert math.isnan(stepinfo(T10, RAMP, yfinal=1.0).steady_state_error)   # no target
    assert stepinfo(T10, np.ones(10) * 0.995, y0=0.0, yfinal=1.0).settling_time == 0.0   # never outside


def test_a_record_that_leaves_the_band_at_its_last_sample_never_settles() -> None:
    y = np.array([0.0, 0.5, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.1])
    assert math.isnan(stepinfo(T10, y, yfinal=1.0).settling_time)
    y[-1] = 1.0
    y[-2] = 1.1                                   # leaves at the last-but-one: settles between the two
    assert stepinfo(T10, y, yfinal=1.0).settling_time == pytest.approx(8.0 + (0.1 - 0.02) / 0.1, abs=1e-12)


def test_a_band_edge_exactly_hit_is_inside() -> None:
    y = np.array([0.0, 0.5, 0.75, 0.75, 1.0, 1.0, 1.0, 1.0])
    s = stepinfo(np.arange(8.0), y, yfinal=1.0, settling_band=0.25)
    assert s.settling_time == pytest.approx(1.0 + (0.5 - 0.25) / (0.5 - 0.25), abs=1e-12)   # |y - 1| = 0.25 is in


def test_samples_before_the_step_are_left_out_and_the_defaults_are_as_documented() -> None:
    t = np.arange(-2.0, 8.0)
    y = np.concatenate([[5.0, 5.0], RAMP[:8]])
    s = stepinfo(t, y, yfinal=1.0)
    assert s.initial == 0.0                                         # the first sample at t >= 0
    # yfinal: the mean of the last 5 % of the record (at least the last sample)
    y40 = np.concatenate([np.zeros(5), np.ones(33), [0.96, 1.04]])
    assert stepinfo(np.arange(40.0), y40).final == pytest.approx(1.0, abs=1e-15)       # the last 2
    y10 = np.concatenate([np.zeros(3), np.ones(6), [1.5]])
    assert stepinfo(np.arange(10.0), y10).final == 1.5                                  # the last 1


def test_three_samples_are_enough_two_are_not() -> None:
    assert stepinfo(np.arange(3.0), np.array([0.0, 0.5, 1.0]), yfinal=1.0).peak == 1.0
    with pytest.raises(SignalError, match=r"^step: fewer than 3 samples after the step$"):
        stepinfo(np.array([-1.0, 0.0, 1.0]), np.array([0.0, 0.0, 1.0]))
    with pytest.raises(SignalError, match=r"^step: the response does not change \(final value equals initial value\)$"):
        stepinfo(T10, np.full(10, 2.0))


def test_integer_samples_are_taken_as_numbers() -> None:
    s = stepinfo(list(range(10)), [0, 0, 5, 10, 10, 10, 10, 10, 10, 10], yfinal=10)
    assert s.rise_time == pytest.approx(2.8 - 1.2, abs=1e-12)


# ------------------------------------------------------------------------------------------- disturbances
def _disturbed(before: np.ndarray, after: np.ndarray, dt: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    t = np.concatenate([-dt * np.arange(before.size, 0, -1), dt * np.arange(after.size)])
    return t, np.concatenate([before, after])


def test_the_level_is_the_mean_of_the_last_samples_before_the_disturbance() -> None:
    before = np.concatenate([np.zeros(95), [1.0, 2.0, 3.0, 4.0, 5.0]])      # 100 samples: the last 5
    t, y = _disturbed(before, np.full(5, 3.0))
    assert disturbance_info(t, y, band=10.0).level == pytest.approx(3.0, abs=1e-15)
    t, y = _disturbed(np.array([0.0, 0.0, 0.0, 0.0, 2.0, 4.0, 6.0]), np.full(5, 4.0))    # 7: at least 3
    assert disturbance_info(t, y, band=10.0).level == pytest.approx(4.0, abs=1e-15)


def test_peak_and_recovery_of_a_disturbance_are_exact() -> None:
    t, y = _disturbed(np.full(10, 2.0), np.array([2.0, 5.0, 3.0, 2.6, 2.5, 2.0, 2.0, 2.0]))
    d = disturbance_info(t, y, band=0.5)
    assert d.peak_deviation == 3.0
    assert d.peak_deviation_pct == pytest.approx(150.0, abs=1e-12)
    assert d.peak_time == pytest.approx(0.1, abs=1e-15)
    assert d.recovery_time == pytest.approx(0.4, abs=1e-15)         # 2.5 is on the band's edge: inside
    assert d.band == 0.5
    t, y = _disturbed(np.full(10, -2.0), np.array([-2.0, -4.0, -2.0]))
    d = disturbance_info(t, y, band=0.5)
    assert d.peak_deviation == -2.0
    assert d.peak_deviation_pct == pytest.approx(100.0, abs=1e-12)


def test_a_disturbance_that_never_leaves_or_never_recovers() -> None:
    t, y = _disturbed(np.full(10, 2.0), np.array([2.0, 2.2, 2.1]))
    assert disturbance_info(t, y, band=0.5).recovery_time == 0.0
    t, y = _disturbed(np.full(10, 2.0), np.array([2.0, 3.0, 3.0, 2.0]))     # back in at the last sample
    assert disturbance_info(t, y, band=0.5).recovery_time == pytest.approx(0.3, abs=1e-15)
    t, y = _disturbed(np.full(10, 2.0), np.array([2.0, 3.0, 3.0]))
    assert math.isnan(disturbance_info(t, y, band=0.5).recovery_time)
    t, y = _disturbed(np.zeros(10), np.array([0.0, 1.0, 0.0]))
    assert math.isnan(disturbance_info(t, y, band=0.5).peak_deviation_pct)      # no level to compare with


def test_a_disturbance_needs_three_samples_before_it() -> None:
    t, y = _disturbed(np.full(3, 1.0), np.full(3, 1.0))
    assert disturbance_info(t, y, band=0.1).level == 1.0
    t, y = _disturbed(np.full(2, 1.0), np.full(3, 1.0))
    with pytest.raises(SignalError, match=r"^disturbance step: fewer than 3 samples before the disturbance$"):
        disturbance_info(t, y, band=0.1)


# ------------------------------------------------------------------------------------------ the filter
def test_metric_speed_is_the_50_hz_zero_phase_butterworth() -> None:
    fs = 2000.0
    t = np.arange(int(4 * fs)) / fs
    y = np.sin(2 * np.pi * 10 * t) + np.sin(2 * np.pi * STEP_FILTER_HZ * t) + np.sin(2 * np.pi * 400 * t)
    got = metric_speed(y, fs)
    sos = scipy.signal.butter(4, 50.0, fs=fs, output="sos")
    np.testing.assert_array_equal(got, scipy.signal.sosfiltfilt(sos, y))
    mid = slice(int(fs), int(3 * fs))
    amp = {f: 2 * abs(np.mean(got[mid] * np.exp(-2j * np.pi * f * t[mid]))) for f in (10, 50, 400)}
    assert amp[10] == pytest.approx(1.0, abs=2e-3)
    assert amp[50] == pytest.approx(0.5, abs=5e-3)                 # -3 dB each way: -6 dB at the cut-off
    assert amp[400] < 1e-6


def test_metric_speed_leaves_slow_or_short_records_as_they_are() -> None:
    assert metric_speed(np.arange(10), 100.0).dtype == np.float64             # numbers, whatever came in
    y = np.sin(np.arange(100.0))
    np.testing.assert_array_equal(metric_speed(y, 200.0), y)            # 4 x 50 Hz: as it is
    assert not np.array_equal(metric_speed(y, 201.0), y)
    np.testing.assert_array_equal(metric_speed(y[:29], 1000.0), y[:29])   # too short to filter
    assert not np.array_equal(metric_speed(y[:30], 1000.0), y[:30])


def test_noise_rms_is_taken_over_the_last_second_before_the_step() -> None:
    t = np.arange(0.0, 5.0, 0.01)
    y = np.where(t < 2.0, 50.0 * (-1.0) ** np.arange(t.size), 3.0 + (-1.0) ** np.arange(t.size))
    assert noise_rms(t, y, 3.0) == pytest.approx(1.0, abs=1e-12)    # [2, 3): +-1 about 3
    assert noise_rms(t, y, 0.02) == 0.0                             # two samples before: none
    assert noise_rms(t, y, 0.03) == pytest.approx(np.std([50.0, -50.0, 50.0]), abs=1e-12)   # three


# ------------------------------------------------------------------------------------- a whole record
def _record(kind: str, w6: np.ndarray, fs: float, excitation: list[dict[str, float | str]],
            others: tuple[str, ...] = ()) -> records.TestRecord:
    chans = {n: records.Channel(n, 0.0, fs, w6 * (1.0 + 0.1 * k), "rad/s", "test")
             for k, n in enumerate(("w6", *others))}
    return records.TestRecord("s", kind, {"id": "s", "kind": kind, "excitation": excitation}, fs, 0.0, chans, {})


REF = {"signal": "w_ref", "type": "step", "t_step_s": 2.0, "initial": 100.0, "height": 10.0}


@pytest.mark.parametrize(("noise", "band"), [(0.5, NOISE_BAND_FACTOR * 0.5 / 10.0), (0.01, 0.02)])
def test_the_settling_band_is_the_larger_of_the_fraction_and_the_noise(noise: float, band: float) -> None:
    fs = 100.0                                     # <= 200 Hz: the speed is taken as it is, unfiltered
    t = np.arange(0.0, 6.0, 1 / fs)
    lag = 1.0 - np.exp(-np.clip(t - 2.0, 0.0, None) / 0.2)
    w6 = np.where(t < 2.0, 100.0 + noise * (-1.0) ** np.arange(t.size), 100.0 + 10.5 * lag)
    t1_step = {"signal": "T1", "type": "step", "t_step_s": 3.0, "height": 5.0}     # not a disturbance test
    out = record_step_metrics(_record("rst_step", w6, fs, [REF, t1_step]))
    s = out["signals"]["w6"]
    assert s["noise_rms"] == pytest.approx(noise, abs=1e-12)
    assert s["settling_band"] == pytest.approx(band, abs=1e-15)
    assert s["steady_state_error"] == pytest.approx(0.5, abs=1e-6)       # against initial + height
    direct = stepinfo(t - 2.0, w6, settling_band=band)                    # the band the result names is used
    assert s["settling_time"] == pytest.approx(direct.settling_time, abs=1e-12)
    assert s["rise_time"] == pytest.approx(direct.rise_time, abs=1e-12)
    assert out["t_step_s"] == 2.0
    assert out["filter_hz"] == STEP_FILTER_HZ
    assert out["test_id"] == "s"
    assert out["kind"] == "rst_step"
    assert "disturbance" not in out


def test_every_mapped_speed_gets_metrics_and_only_theta6_a_target() -> None:
    fs = 100.0
    t = np.arange(0.0, 6.0, 1 / fs)
    w6 = 100.0 + 10.0 * (1.0 - np.exp(-np.clip(t - 2.0, 0.0, None) / 0.2))
    out = record_step_metrics(_record("rst_step", w6, fs, [REF], ("w1", "w3", "w6_drive")))
    assert set(out["signals"]) == {"w6", "w1", "w3", "w6_drive"}
    sse = {n: s["steady_state_error"] for n, s in out["signals"].items()}
    assert sse["w6"] == pytest.approx(0.0, abs=1e-6)
    assert sse["w6_drive"] == pytest.approx(0.3 * 110.0, abs=1e-5)        # its record is 1.3 x theta6's
    assert math.isnan(sse["w1"])
    assert math.isnan(sse["w3"])
    assert set(record_step_metrics(_record("rst_step", w6, fs, [REF], ("w3",)))["signals"]) == {"w6", "w3"}


def test_a_step_of_no_height_is_refused_as_a_response_that_does_not_change() -> None:
    with pytest.raises(SignalError, match="does not change"):
        record_step_metrics(_record("rst_step", np.full(600, 100.0), 100.0, [{**REF, "height": 0.0}]))


def test_a_disturbance_step_is_measured_after_it_and_left_out_of_the_reference_step() -> None:
    fs = 100.0
    t = np.arange(0.0, 8.0, 1 / fs)
    lag = 1.0 - np.exp(-np.clip(t - 2.0, 0.0, None) / 0.1)
    w6 = 100.0 + 10.0 * lag - np.where((t >= 5.0) & (t < 5.5), 4.0, 0.0)
    dist = {"signal": "T1", "type": "step", "t_step_s": 5.0, "height": 20.0}
    out = record_step_metrics(_record("step_disturbance", w6, fs, [REF, dist]), settling_band=0.05)
    assert out["signals"]["w6"]["final"] == pytest.approx(110.0, abs=1e-9)   # the window ends at the disturbance
    d = out["disturbance"]
    assert d["t_step_s"] == 5.0
    assert d["height"] == 20.0
    assert d["band"] == pytest.approx(0.05 * 10.0, abs=1e-15)       # settling_band x the reference's height
    assert d["peak_deviation"] == pytest.approx(-4.0, abs=1e-9)
    assert d["recovery_time"] == pytest.approx(0.5, abs=1e-9)
    assert d["level"] == pytest.approx(110.0, abs=1e-9)
    assert d["noise_rms"] == pytest.approx(0.0, abs=1e-7)              # the lag has settled before 5 s
    # a record that ends before the disturbance recovers: the reference step's metrics stop at it
    cut = record_step_metrics(_record("step_disturbance", w6[t < 5.4], fs, [REF, dist]), settling_band=0.05)
    assert cut["signals"]["w6"]["final"] == pytest.approx(110.0, abs=1e-9)
    assert math.isnan(cut["disturbance"]["recovery_time"])


def test_a_record_without_a_reference_step_is_refused() -> None:
    with pytest.raises(ConfigError, match="no step excitation of 'w_ref'"):
        record_step_metrics(_record("rst_step", np.ones(10), 100.0, []))
