"""Logs as a real bench writes them: jittery and drifting stamps, drops, the reference on the DAQ, torque in
ADC volts.  The time base comes from every stamp, the step metrics do not depend on where a signal was
logged, and the fit does not notice the imperfections."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from pipeline import records
from pipeline.errors import SignalError
from pipeline.signals.benchtest import simulate_record
from pipeline.signals.conditioning import MAX_JITTER, time_base
from pipeline.signals.stepinfo import record_step_metrics
from pipeline.stages.synth import synth_campaign
from tests.stagecalls import fit_stage, frf_campaign, ingest_campaign, store

IMPERFECT = {"stamp_jitter_ns": 2000.0, "drive_clock_ppm": 30.0, "drop_fraction": 0.01, "torque_volts": True}


def test_time_base_from_every_stamp() -> None:
    """2 us rms jitter, 1 % of the samples dropped, a clock 40 ppm slow: the rate, the drops and the jitter."""
    rng = np.random.default_rng(0)
    k = np.arange(60_000)
    keep = np.ones(k.size, bool)
    keep[rng.choice(k.size - 2, 600, replace=False) + 1] = False
    t = (k * 1e-3 * (1 + 40e-6) + rng.normal(0, 2e-6, k.size))[keep]
    tb = time_base(t, where="x")
    assert tb.fs == 1000.0
    assert tb.ppm == pytest.approx(-40.0, abs=0.5)
    assert tb.jitter_rms == pytest.approx(2e-6, rel=0.05)
    assert tb.dropped == 600
    # the median spacing the ingest used before is off by ppm, enough to miss the rate
    assert abs(1 / np.median(np.diff(t)) - 1000.0) > 1e-6 * 1000.0


@pytest.mark.parametrize(("stamps", "match"), [
    (np.array([0.0, 1e-3, 0.5e-3, 3e-3]), r"timestamps go backwards at sample 2"),
    (np.array([0.0, 1e-3, 1e-3, 2e-3]), r"duplicated timestamp at sample 2"),
    (np.concatenate([np.arange(100) * 1e-3, 0.2 + np.arange(100) * 1e-3]), r"gap of .* at t = 0.099000 s \(100 "
                                                                             r"samples missing\)"),
])
def test_time_base_refusals(stamps: np.ndarray, match: str) -> None:
    with pytest.raises(SignalError, match=match):
        time_base(stamps, where="log.mcap: channel 'w6' (/drive/m2/speed_rpm)")


def test_jitter_beyond_its_limit_is_refused() -> None:
    rng = np.random.default_rng(1)
    t = np.arange(1000) * 1e-3 + rng.uniform(-0.45e-3, 0.45e-3, 1000)
    with pytest.raises(SignalError, match=r"(jitter|closer than half a period)"):
        time_base(np.sort(t), where="x")
    assert MAX_JITTER < 0.5


def test_jittery_drive_stamps_ingest(tmp_path: Path) -> None:
    """The issue's case: 2 us rms on the drive's stamp_ns failed every closed-loop test (999.995 Hz)."""
    raw = tmp_path / "raw" / "j"
    synth_campaign(raw, seed=2, duration=3.0, stamp_jitter_ns=2000.0, drop_fraction=0.01)
    out = ingest_campaign(raw, tmp_path / "processed")
    assert not out.failed
    rec = store(tmp_path / "processed" / "j").load_test("rst_chirp")
    assert rec.fs == 1000.0
    assert "samples dropped" in rec.signals["w_ref"].method


def test_a_clock_offset_is_measured_and_warned_about(tmp_path: Path) -> None:
    raw = tmp_path / "raw" / "c"
    synth_campaign(raw, seed=2, duration=3.0, drive_clock_ppm=30.0)
    out = ingest_campaign(raw, tmp_path / "processed")
    assert not out.failed
    assert any("/drive/m2" in w and "-30.0 ppm" in w for w in out.warnings["rst_chirp"])


def _step_metrics(raw: Path, processed_root: Path) -> dict[str, tuple[dict, dict]]:
    ingest_campaign(raw, processed_root)
    s = store(processed_root / raw.name)
    out = {}
    for tid in ("rst_step", "step_disturbance"):
        rec = s.load_test(tid)
        sim, m = simulate_record(rec, s.prior_params(), 10_000.0)
        sim_rec = records.TestRecord(rec.test_id, rec.kind, rec.entry, rec.fs, rec.t0,
                             {"w6": records.Channel("w6", rec.t0, rec.fs, sim.omega[::m, 5], "rad/s", "model")}, {})
        out[tid] = (record_step_metrics(rec), record_step_metrics(sim_rec))
    return out


def test_step_metrics_do_not_depend_on_the_logging_layout(tmp_path: Path) -> None:
    """One test logged three ways: the reference on the drive topic (a 1 kHz base), on the DAQ at 10 kHz
    (counts differenced at 10 kHz, 0.8 rad/s rms of noise before), and on a 5 kHz DAQ."""
    layouts = {"drive": {}, "daq": {"reference_on_daq": True}, "daq5k": {"reference_on_daq": True, "rate": 5000.0}}
    got = {}
    for name, kw in layouts.items():
        synth_campaign(tmp_path / "raw" / name, seed=7, duration=1.0, **kw)
        got[name] = _step_metrics(tmp_path / "raw" / name, tmp_path / "processed")
    assert store(tmp_path / "processed" / "daq").load_test("rst_step").fs == 10_000.0
    for name, tests in got.items():
        for tid, (meas, sim) in tests.items():
            w, s = meas["signals"]["w6"], sim["signals"]["w6"]
            assert w["overshoot_pct"] == pytest.approx(s["overshoot_pct"], abs=0.3), (name, tid)
            assert w["rise_time"] == pytest.approx(s["rise_time"], abs=0.003), (name, tid)
            assert w["settling_time"] == pytest.approx(s["settling_time"], abs=0.02), (name, tid)
            if tid == "step_disturbance":
                d, sd = meas["disturbance"], sim["disturbance"]
                assert d["peak_deviation"] == pytest.approx(sd["peak_deviation"], rel=0.02), name
                assert d["recovery_time"] == pytest.approx(sd["recovery_time"], abs=0.02), name


def test_torque_in_adc_volts_reads_as_the_torque(tmp_path: Path) -> None:
    for name, kw in (("n", {}), ("v", {"torque_volts": True})):
        synth_campaign(tmp_path / "raw" / name, seed=3, duration=2.0, **kw)
        assert not ingest_campaign(tmp_path / "raw" / name, tmp_path / "processed").failed
    a = store(tmp_path / "processed" / "n").load_test("dr_chirp")
    b = store(tmp_path / "processed" / "v").load_test("dr_chirp")
    # the ADC's 10 uV steps are 0.5 mN m
    np.testing.assert_allclose(b.signals["T1"].values, a.signals["T1"].values, atol=1e-3)


@pytest.mark.slow
def test_the_fit_does_not_notice_a_real_loggers_imperfections(tmp_path: Path) -> None:
    """Jittery and drifting drive stamps (its clock declared untrusted: ``clock = "nominal"``), dropped drive
    messages and torque in volts: every identifiable coefficient of the clean campaign comes out inside
    the imperfect campaign's 95 % interval, and the same ones are identifiable."""
    fits = {}
    for name, kw in (("clean", {}), ("imperfect", IMPERFECT)):
        raw = tmp_path / "raw" / name
        synth_campaign(raw, seed=11, duration=12.0, **kw)
        if kw:
            doc = tomllib.loads((raw / "campaign.toml").read_text())
            for topic in ("/drive/m1", "/drive/m2"):
                doc["topics"][topic]["clock"] = "nominal"
            (raw / "campaign.toml").write_text(tomli_w.dumps(doc))
        assert not ingest_campaign(raw, tmp_path / "processed").failed
        assert not frf_campaign(tmp_path / "processed" / name).failed
        fits[name] = fit_stage(tmp_path / "processed" / name, n_starts=2)[0]
    clean, imp = fits["clean"], fits["imperfect"]
    np.testing.assert_array_equal(clean.identifiable, imp.identifiable)
    for i in np.flatnonzero(clean.identifiable):
        assert imp.ci_low[i] <= clean.values[i] <= imp.ci_high[i], clean.free[i]


def test_tdms_logs_ingest_as_mcap_logs_do(tmp_path: Path) -> None:
    """The same campaign written as MCAP and as NI TDMS (waveform groups, drives with their stamps, jittery):
    every ingested signal is the same."""
    for fmt in ("mcap", "tdms"):
        synth_campaign(tmp_path / "raw" / fmt, seed=4, duration=1.0, fmt=fmt, stamp_jitter_ns=2000.0)
        assert not ingest_campaign(tmp_path / "raw" / fmt, tmp_path / "processed").failed
    a, b = store(tmp_path / "processed" / "mcap"), store(tmp_path / "processed" / "tdms")
    for tid in a.test_ids():
        ra, rb = a.load_test(tid), b.load_test(tid)
        assert (ra.fs, ra.t0) == (rb.fs, rb.t0)
        assert set(ra.signals) == set(rb.signals)
        for name, ch in ra.signals.items():
            np.testing.assert_array_equal(rb.signals[name].values, ch.values, err_msg=f"{tid}/{name}")
