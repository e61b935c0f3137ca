"""Validation: FRF errors, requirements on measured FRFs, steps against simulation, linearity findings."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from pipeline.cli import main
from pipeline.errors import ParameterError
from pipeline.io.config import load_params
from pipeline.model.frf import closed_loop_frf, log_grid, make_plant
from pipeline.model.params import TABLE1, Gains, GearPair
from pipeline.model.requirements import requirement_metrics
from pipeline.signals.excitation import Constant, LogChirp, Step, excitation_entry, excitation_from_entry
from pipeline.stages.synth import synth_campaign
from pipeline.validate.core import frf_error, impact_ratio, measured_metrics, sign_inversions
from tests.stagecalls import ingest_campaign, read_validation, validate_campaign


def test_frf_error_of_a_known_gain_and_phase() -> None:
    f = np.linspace(1, 100, 50)
    model = (1 + 1j * f) ** -1
    meas = model * 10 ** (1.5 / 20) * np.exp(1j * np.radians(-10.0))
    meas[7] *= 10 ** (3 / 20)
    e = frf_error(f, meas, model)
    assert e.mag_db_worst == pytest.approx(4.5)
    assert e.f_mag_worst_hz == f[7]
    assert np.allclose(e.phase_deg, -10.0)
    assert e.phase_deg_rms == pytest.approx(10.0)
    assert e.mag_db_rms == pytest.approx(np.sqrt((49 * 1.5**2 + 4.5**2) / 50))
    with pytest.raises(ParameterError, match="no bins"):
        frf_error(f[:0], meas[:0], model[:0])


def _curves(g: GearPair, gains: Gains, f: np.ndarray) -> dict[str, np.ndarray]:
    return {"G6_RST": closed_loop_frf(TABLE1, g, gains, f, "rst")["G6_RST"],
            "G6_DR": closed_loop_frf(TABLE1, g, gains, f, "dr")["G6_DR"]}


@pytest.mark.parametrize(("kp", "ki"), [(1.5, 75.0), (0.97, 58.0), (3.0, 40.0)])
def test_measured_metrics_of_an_exact_frf_equal_the_model_metrics(kp: float, ki: float) -> None:
    """Read off a densely sampled model FRF, the metrics equal the refined ones of requirement_metrics."""
    gains = Gains(kp, ki, 0.75, 100.0)
    g = GearPair(5, 5)
    f = log_grid(0.1, 100.0, 6000)
    cl = _curves(g, gains, f)
    ref = requirement_metrics(make_plant(TABLE1, g), np.array([[gains.kp, gains.ki, gains.kd, gains.tf]]))
    got = measured_metrics("G6_RST", f, cl["G6_RST"]) | measured_metrics("G6_DR", f, cl["G6_DR"])
    for k in ("G6_RST_peak", "G6_RST_bandwidth_hz", "G6_DR_peak", "G6_DR_band_width_hz", "G6_DR_band_low_hz"):
        assert got[k].value == pytest.approx(float(ref[k][0]), rel=2e-3), k


def test_measured_metrics_refuse_what_the_band_does_not_hold() -> None:
    f = log_grid(0.1, 100.0, 2000)
    cl = _curves(GearPair(5, 5), Gains(), f)
    inside = (f > 3.0) & (f < 40.0)       # above the RST peak and the -3 dB crossing
    got = measured_metrics("G6_RST", f[inside], cl["G6_RST"][inside])
    assert got["G6_RST_peak"].value is None
    assert "edge" in got["G6_RST_peak"].note
    assert got["G6_RST_bandwidth_hz"].value is None
    assert "below -3 dB at the band's start" in got["G6_RST_bandwidth_hz"].note
    low = f < 1.0
    got = measured_metrics("G6_DR", f[low], cl["G6_DR"][low])
    assert got["G6_DR_band_width_hz"].value is None
    # a band above the main peak that holds a local maximum (the brake-disk resonance of G6_RST near 58 Hz):
    # read alone it is an interior peak, but it is not the curve's peak, which the model puts at the low end
    high = (f > 8.0) & (f < 90.0)
    alone = measured_metrics("G6_RST", f[high], cl["G6_RST"][high])
    assert alone["G6_RST_peak"].value is not None
    peak_hz = float(f[np.argmax(np.abs(cl["G6_RST"]))])
    assert peak_hz < 8.0
    got = measured_metrics("G6_RST", f[high], cl["G6_RST"][high], peak_hz)
    assert got["G6_RST_peak"].value is None
    assert "lies outside the valid band" in got["G6_RST_peak"].note
    full = measured_metrics("G6_RST", f, cl["G6_RST"], peak_hz)
    assert full["G6_RST_peak"].value == pytest.approx(np.abs(cl["G6_RST"]).max())


def test_sign_inversions_with_hysteresis() -> None:
    t = np.linspace(0, 1, 10001)
    rng = np.random.default_rng(0)
    x = 50 * np.sin(2 * np.pi * 5 * t + 0.3) + rng.normal(0, 0.3, t.size)
    inv = sign_inversions(t, x)
    assert inv.count == 10
    assert np.allclose(np.sort(inv.times), (np.arange(1, 11) * 0.5 - 0.3 / (2 * np.pi)) / 5, atol=2e-3)
    one_sided = sign_inversions(t, 100 + x)
    assert one_sided.count == 0
    r = rng.normal(0, 1.0, t.size)
    assert impact_ratio(t, r, inv.times) < 4.5
    r[np.searchsorted(t, inv.times[3]) + 50] = 12.0          # 5 ms after a change: inside the window
    assert impact_ratio(t, r, inv.times) == pytest.approx(12.0, rel=0.05)
    assert impact_ratio(t, r, inv.times, window_s=0.004) < 4.5


def test_excitation_entries_round_trip() -> None:
    for ex in (LogChirp(0.5, 250.0, 60.0, mean=-30.0, amplitude=110.0, profile=((1.0, 1.0), (50.0, 0.2))),
               Step(1.0, 10.0, 20.0), Constant(100.0)):
        back = excitation_from_entry(excitation_entry("T6", ex))
        t = np.linspace(0, 60, 1001)
        assert np.array_equal(back(t), ex(t))
    with pytest.raises(ParameterError, match="unknown excitation type 'ramp'"):
        excitation_from_entry({"type": "ramp"})
    with pytest.raises(ParameterError, match="needs a number 'height'"):
        excitation_from_entry({"type": "step", "t_step_s": 1.0})


def test_validate_campaign(analysed: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    work = tmp_path / "c"
    shutil.copytree(analysed, work)
    rc = main(["validate", str(work)])
    out = capsys.readouterr().out
    assert rc in (0, 1)
    assert "wrote" in out
    doc = read_validation(work)
    assert doc["params_source"].endswith("identified.toml")
    assert not doc["failed"]
    # the frequency domain: every FRF of the chirp tests, close to the model inside its band
    names = {(r["test_id"], r["name"]) for r in doc["frf"]}
    assert names == {("ol_chirp", "w1_T6"), ("ol_chirp", "w3_T6"), ("ol_chirp", "w6_T6"),
                     ("rst_chirp", "G6_RST"), ("dr_chirp", "G6_DR")}
    for r in doc["frf"]:
        assert r["mag_db_rms"] < 1.0, r
        assert r["phase_deg_rms"] < 6.0, r
    # the model's requirement values are those of requirement_metrics with the identified parameters
    params = load_params(work / "model" / "identified.toml")
    ref = requirement_metrics(make_plant(params, GearPair(5, 5)), np.array([[1.5, 75.0, 0.75, 100.0]]))
    rows = {r["metric"]: r for r in doc["requirements"]}
    assert set(rows) == {"G6_RST_peak", "G4_RST_peak", "G6_RST_bandwidth_hz", "G6_DR_band_width_hz", "G6_DR_peak"}
    for k, r in rows.items():
        assert r["model"] == pytest.approx(float(ref[k][0]), rel=1e-9)
        used = r["measured"] if r["source"] == "measured" else r["model"]
        assert r["passed"] == (used <= r["limit"] if r["kind"] == "max" else used >= r["limit"])
    assert rows["G4_RST_peak"]["source"] == "model"
    for k in ("G6_RST_peak", "G6_RST_bandwidth_hz", "G6_DR_peak", "G6_DR_band_width_hz"):
        assert rows[k]["source"] == "measured"
        assert rows[k]["measured"] == pytest.approx(rows[k]["model"], rel=0.15), k
        # read off the model as the Welch estimator sees it, the metric matches the measured one closely:
        # the rest of the difference to the exact model is the estimator's bias
        assert rows[k]["measured"] == pytest.approx(rows[k]["model_as_estimated"], rel=0.03), k
    frf = {r["name"]: r for r in doc["frf"]}
    assert frf["G6_RST"]["mag_db_rms_est"] < frf["G6_RST"]["mag_db_rms"]
    assert rc == (0 if doc["passed"] else 1)
    # the time domain: measured steps against their simulation
    steps = {(r["test_id"], r["metric"]): r for r in doc["steps"]}
    for tid in ("rst_step", "step_disturbance"):
        assert steps[(tid, "rise_time")]["measured"] == pytest.approx(steps[(tid, "rise_time")]["simulated"], rel=0.05)
        assert steps[(tid, "overshoot_pct")]["measured"] == pytest.approx(steps[(tid, "overshoot_pct")]["simulated"],
                                                                          abs=3.0)
    assert all(e["rms_error_pct_of_step"] < 3.0 for e in doc["step_errors"])
    with h5py.File(work / "validation.h5") as f:
        t, m, s = (f[f"steps/rst_step/{k}"][...] for k in ("t", "measured_w6", "simulated_w6"))
        assert t.shape == m.shape == s.shape
        e = next(r for r in doc["step_errors"] if r["test_id"] == "rst_step")
        assert e["rms_error_rad_s"] == pytest.approx(np.sqrt(np.mean((m - s) ** 2)))
        assert f["frf/rst_chirp/G6_RST/mag_error_db"].shape == f["frf/rst_chirp/G6_RST/freq"].shape
    # linearity: the reference steps reverse the model's MT torque (the preload check), without impacts
    pre = [x for x in doc["findings"] if x["check"] == "preload"]
    assert {x["test_id"] for x in pre} == {"rst_step", "step_disturbance"}
    assert all("no impact peaks" in x["message"] and x["time_s"] == pytest.approx(1.08, abs=0.02) for x in pre)
    drops = [x for x in doc["findings"] if x["check"] == "band_edge" and x["test_id"] == "dr_chirp"]
    assert drops
    assert all(x["frequency_hz"] > 0 for x in drops)
    # each edge names its real cause: the coherence, the excitation, or the frequency resolution
    assert all(" set by the " in x["message"] for x in drops)
    assert all(any(c in x["message"] for c in ("the coherence, below", "frequency resolution", "excitation's band",
                                                "lowest bin", "highest bin")) for x in drops)


def test_backlash_shows_impact_peaks(tmp_path: Path) -> None:
    """With a 5 mrad MT clearance the reference steps leave impact peaks in T6 where the linear model's MT
    torque reverses; a chirp test without its FRF file is one failed test, the others go on."""
    raw = tmp_path / "raw" / "b"
    synth_campaign(raw, seed=1, duration=4.0, backlash=0.005)
    assert not ingest_campaign(raw, tmp_path / "processed").failed
    v, path = validate_campaign(tmp_path / "processed" / "b")
    assert set(v.failed) == {"ol_chirp", "rst_chirp", "dr_chirp"}
    assert all("no FRF file" in e for e in v.failed.values())
    pre = [x for x in v.findings if x["check"] == "preload"]
    assert {x["test_id"] for x in pre} == {"rst_step", "step_disturbance"}
    assert all("impact peaks (dead band" in x["message"] for x in pre)
    assert json.loads(h5py.File(path)["/"].attrs["summary_json"])["failed"] == v.failed


def test_time_limits_hold_measured_reference_steps() -> None:
    """A step test's measured overshoot and settling time are held to the requirements TOML's time limits."""
    from pipeline.model.requirements import Requirements
    from pipeline.validate.checks import step_requirement_rows

    steps = [{"test_id": "s1", "kind": "rst_step", "gears": "5:5", "response": "w6 step", "metric": m,
              "measured": v, "simulated": v * 1.01, "difference": None}
             for m, v in (("overshoot_pct", 12.0), ("settling_time", 0.7), ("rise_time", 0.15))]
    steps.append({"test_id": "s2", "kind": "step_disturbance", "gears": "5:5", "response": "T1 step",
                  "metric": "peak_deviation_pct", "measured": 9.0, "simulated": 9.0, "difference": 0.0})
    entries = {"s1": {"gains": {"kp": 1.5, "ki": 75.0, "kd": 0.75, "tf": 100.0}}, "s2": {}}
    req = Requirements(step_overshoot_pct_max=10.0, step_settling_time_s_max=1.0, dist_peak_deviation_pct_max=5.0)
    rows = step_requirement_rows(req, steps, entries)
    got = {(r["metric"], r["test_id"]): r for r in rows}
    assert set(got) == {("step_overshoot_pct", "s1"), ("step_settling_time_s", "s1")}   # T1 limits: tuning only
    assert got["step_overshoot_pct", "s1"]["passed"] is False
    assert got["step_overshoot_pct", "s1"]["measured"] == 12.0
    assert got["step_settling_time_s", "s1"]["passed"] is True
    assert got["step_settling_time_s", "s1"]["gains"]["kp"] == 1.5
    assert step_requirement_rows(Requirements(), steps, entries) == []
