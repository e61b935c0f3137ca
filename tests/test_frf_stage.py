"""`benchcal frf` and `benchcal steps` on a synthetic campaign: what the stages write and how close it is."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from pipeline.cli import main
from pipeline.io.frffile import read_frf
from pipeline.stages.synth import synth_campaign
from tests.stagecalls import chain_of, ingest_campaign


@pytest.fixture(scope="module")
def processed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("frf")
    synth_campaign(root / "raw" / "c", seed=2, duration=30.0)
    res = ingest_campaign(root / "raw" / "c", root / "processed")
    assert not res.failed, res.failed
    return root / "processed" / "c"


def test_frf_stage_writes_the_kinds_frfs(processed: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["frf", str(processed)])
    out = capsys.readouterr().out
    assert rc == 0
    assert "skipped rst_step" in out
    ol = read_frf(processed / "frf" / "ol_chirp.h5")
    assert set(ol) == {"w1_T6", "w3_T6", "w6_T6"}
    assert set(read_frf(processed / "frf" / "rst_chirp.h5")) == {"G6_RST"}
    assert set(read_frf(processed / "frf" / "dr_chirp.h5")) == {"G6_DR"}
    with h5py.File(processed / "frf" / "ol_chirp.h5") as f:
        s = json.loads(f.attrs["settings_json"])
        # T6 is measured by its meter after the drive's hold, so the hold cancels from the FRF
        assert s["estimator"] == "H1"
        assert s["welch"]["window"] == "hann"
        assert s["input_hold_hz"] is None
        assert s["sensor_bandwidths_hz"] == {"T6": 1000.0}
    with h5py.File(processed / "frf" / "rst_chirp.h5") as f:     # the speed reference is the held command
        assert json.loads(f.attrs["settings_json"])["input_hold_hz"] == 10_000.0


def _errors(x: dict) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = x["band"]
    sel = (x["freq"] >= lo) & (x["freq"] <= hi) & x["valid"]
    mag = np.abs(np.abs(x["H"][sel]) / np.abs(x["model"][sel]) - 1)
    ph = np.abs(np.degrees(np.angle(x["H"][sel] / x["model"][sel])))
    return mag, ph


def test_estimates_follow_the_model_inside_their_bands(processed: Path) -> None:
    """Measured on this campaign (see the closing note of the FRF issue for the 60 s default): most bins
    agree within a few per cent; the worst sit on the skirts of the 58 Hz brake-disk mode (zeta 0.007)."""
    main(["frf", str(processed)])
    for test, names in (("ol_chirp", ("w1_T6", "w3_T6", "w6_T6")), ("rst_chirp", ("G6_RST",)),
                        ("dr_chirp", ("G6_DR",))):
        frfs = read_frf(processed / "frf" / f"{test}.h5")
        for name in names:
            mag, ph = _errors(frfs[name])
            assert mag.size > 50, name
            assert np.median(mag) < 0.03, (name, np.quantile(mag, 0.9))
            assert np.quantile(mag, 0.9) < 0.08, (name, np.quantile(mag, 0.9))
            assert np.median(ph) < 2.5, (name, np.quantile(ph, 0.9))
            assert np.quantile(ph, 0.9) < 6.0, (name, np.quantile(ph, 0.9))
    ol = read_frf(processed / "frf" / "ol_chirp.h5")
    assert ol["w6_T6"]["band"][0] < 2.0
    assert ol["w6_T6"]["band"][1] > 100.0
    assert ol["w1_T6"]["band"][1] < 60.0          # theta1 (M1 side) is reliable to a few tens of Hz only


def test_h2_and_a_bad_estimator(processed: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["frf", str(processed), "--estimator", "H2", "--coherence", "0.95"]) == 0
    capsys.readouterr()
    assert main(["frf", str(processed), "--estimator", "H7"]) == 2
    assert "estimator" in capsys.readouterr().err


def test_steps_stage(processed: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["steps", str(processed)]) == 0
    doc = json.loads((processed / "steps.json").read_text())
    rst = doc["tests"]["rst_step"]["signals"]["w6"]
    assert 0.05 < rst["rise_time"] < 1.0
    assert rst["overshoot_pct"] > 0
    d = doc["tests"]["step_disturbance"]["disturbance"]
    assert d["peak_deviation"] > 0
    assert d["t_step_s"] == 3.0
    assert "rst_step: w6 rise" in capsys.readouterr().out


def test_lpm_estimates_agree_with_the_model_inside_their_bands(analysed: Path, tmp_path: Path) -> None:
    """The FRF acceptance (#4) with --estimator lpm: every estimate within 5 % and 5 deg of the model on
    every valid bin, a standard error stored per bin, the w3_T6 and w6_T6 bands over 1-100 Hz; and the
    fit finds the visible dampings on these estimates as they are (no estimator correction).  (Welch
    cannot meet 5 % here: without any noise its estimate of the log chirp is 8 % low at the 60 Hz mode
    (zeta 0.45 %) and 19 % at 151 Hz (zeta 0.13 %), see test_welch_bias_at_lightly_damped_modes.)"""
    import shutil

    from pipeline.io.config import load_params
    from tests.stagecalls import (
        campaign_params,
        fit_stage,
    )

    work = tmp_path / "c"
    shutil.copytree(analysed, work)
    assert main(["frf", str(work), "--estimator", "lpm"]) == 0
    bands = {}
    for path in sorted((work / "frf").glob("*.h5")):
        with h5py.File(path) as f:
            s = json.loads(f.attrs["settings_json"])
            assert s["estimator"] == "lpm"
            assert s["lpm"]["dof"] == 43
            assert s["coherence_threshold"] == pytest.approx(1 / (1 + 2 * 0.02**2))
        for name, x in read_frf(path).items():
            sel = x["valid"]
            r = x["H"][sel] / x["model"][sel]
            assert np.max(np.abs(np.abs(r) - 1)) < 0.05, name
            assert np.max(np.abs(np.degrees(np.angle(r)))) < 5.0, name
            assert np.all(x["sigma"][sel] <= 0.02 * np.abs(x["H"][sel]) * (1 + 1e-9))
            bands[name] = x["band"]
            # what is left is noise: the measurement chain (held torque through its meter, commanded
            # reference held) is right to the LPM's own standard error; a sample of timing error is 10 sigma
            mid = sel & (x["freq"] >= 1.0) & (x["freq"] <= 100.0)
            z = np.abs(x["H"][mid] - x["model"][mid]) / x["sigma"][mid]
            assert np.sqrt(np.mean(z**2)) < 1.6, name
    for name in ("w3_T6", "w6_T6"):
        assert bands[name][0] <= 1.0, name
        assert bands[name][1] >= 100.0, name
        # no bin whose 49-bin window reaches below the chirp's 0.5 Hz start (60 s: 1/60 Hz bins)
        assert bands[name][0] >= 0.5 + 24 / 60 - 1e-9, name
    # one local fit from the campaign file, with no estimator correction: the LPM data must hold it as they are
    fit_stage(work, n_starts=1, correct_estimator=False)
    got, truth = load_params(work / "model" / "identified.toml"), campaign_params(work)
    for k in ("c1", "c2", "c5", "c_DMF", "c_GB2"):
        assert getattr(got, k) == pytest.approx(getattr(truth, k), rel=0.10), k


def test_welch_bias_at_lightly_damped_modes(analysed: Path) -> None:
    """Why the 5 % acceptance needs the local polynomial method: the default chirp simulated without any
    noise and estimated with the stage's default Welch settings is more than 5 % low at the 60 Hz mode
    (zeta 0.45 %), and the same estimator on the same record is what the fit corrects for."""
    from pipeline.io.results import read_h5_attrs
    from pipeline.io.store import read_test_record
    from pipeline.signals.frfest import estimator_bias
    from tests.stagecalls import campaign_params

    rec = read_test_record(analysed / "tests" / "ol_chirp.h5")
    params, hold = campaign_params(analysed), chain_of(analysed).hold_hz
    welch = json.loads(read_h5_attrs(analysed / "frf" / "ol_chirp.h5")["settings_json"])
    assert welch["estimator"] == "H1"
    freq, b = estimator_bias(rec, params, welch, hold)["w6_T6"]
    mode = np.abs(freq - 59.8) < 0.5
    quiet = (freq > 20.0) & (freq < 40.0)          # between modes the same estimate is exact to 0.5 %
    assert np.max(np.abs(np.abs(b[mode]) - 1)) > 0.05
    assert np.max(np.abs(np.abs(b[quiet]) - 1)) < 0.005


def test_lpm_window_options(processed: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import shutil

    work = tmp_path / "c"
    shutil.copytree(processed, work)
    assert main(["frf", str(work), "--estimator", "lpm", "--lpm-half-width", "2"]) == 2
    assert "lpm: half width 2 and order 2" in capsys.readouterr().err
    assert main(["frf", str(work), "--estimator", "lpm", "--lpm-half-width", "12", "--lpm-order", "1"]) == 0
    with h5py.File(work / "frf" / "ol_chirp.h5") as f:
        lp = json.loads(f.attrs["settings_json"])["lpm"]
    assert (lp["half_width"], lp["order"], lp["dof"]) == (12, 1, 21)
