"""`benchcal frf` and `benchcal steps` on a synthetic campaign: what the stages write and how close it is."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from pipeline.cli import main
from pipeline.stages.frf import read_frf
from pipeline.stages.ingest import ingest_campaign
from pipeline.stages.synth import synth_campaign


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
    assert rc == 0 and "skipped rst_step" in out
    ol = read_frf(processed / "frf" / "ol_chirp.h5")
    assert set(ol) == {"w1_T6", "w3_T6", "w6_T6"}
    assert set(read_frf(processed / "frf" / "rst_chirp.h5")) == {"G6_RST"}
    assert set(read_frf(processed / "frf" / "dr_chirp.h5")) == {"G6_DR"}
    with h5py.File(processed / "frf" / "ol_chirp.h5") as f:
        s = json.loads(f.attrs["settings_json"])
        assert s["estimator"] == "H1" and s["welch"]["window"] == "hann" and s["input_hold_hz"] == 10_000.0
        assert s["sensor_bandwidths_hz"] == {"T6": 1000.0}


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
            assert np.median(mag) < 0.03 and np.quantile(mag, 0.9) < 0.08, (name, np.quantile(mag, 0.9))
            assert np.median(ph) < 2.5 and np.quantile(ph, 0.9) < 6.0, (name, np.quantile(ph, 0.9))
    ol = read_frf(processed / "frf" / "ol_chirp.h5")
    assert ol["w6_T6"]["band"][0] < 2.0 and ol["w6_T6"]["band"][1] > 100.0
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
    assert 0.05 < rst["rise_time"] < 1.0 and rst["overshoot_pct"] > 0
    d = doc["tests"]["step_disturbance"]["disturbance"]
    assert d["peak_deviation"] > 0 and d["t_step_s"] == 3.0
    assert "rst_step: w6 rise" in capsys.readouterr().out


def test_lpm_estimates_agree_with_the_model_inside_their_bands(analysed: Path, tmp_path: Path) -> None:
    """--estimator lpm: within 5 % and 5 deg of the model on every valid bin, a standard error stored per
    bin, the w6_T6 band over 1-100 Hz; and the fit runs on these estimates."""
    import shutil  # noqa: PLC0415

    from pipeline.io.config import load_params  # noqa: PLC0415
    from pipeline.stages.fit import fit_stage  # noqa: PLC0415
    from pipeline.stages.frf import campaign_params  # noqa: PLC0415

    work = tmp_path / "c"
    shutil.copytree(analysed, work)
    assert main(["frf", str(work), "--estimator", "lpm"]) == 0
    bands = {}
    for path in sorted((work / "frf").glob("*.h5")):
        with h5py.File(path) as f:
            s = json.loads(f.attrs["settings_json"])
            assert s["estimator"] == "lpm" and s["lpm"]["dof"] == 19
            assert s["coherence_threshold"] == pytest.approx(1 / (1 + 2 * 0.02**2))
        for name, x in read_frf(path).items():
            sel = x["valid"]
            r = x["H"][sel] / x["model"][sel]
            assert np.max(np.abs(np.abs(r) - 1)) < 0.05, name
            assert np.max(np.abs(np.degrees(np.angle(r)))) < 5.0, name
            assert np.all(x["sigma"][sel] <= 0.02 * np.abs(x["H"][sel]) * (1 + 1e-9))
            bands[name] = x["band"]
    assert bands["w6_T6"][0] <= 1.0 and bands["w6_T6"][1] >= 100.0
    assert bands["w3_T6"][1] > 50.0            # the 9600-ppr encoder's noise ends it below 100 Hz
    fit_stage(work, n_starts=4)
    got, truth = load_params(work / "model" / "identified.toml"), campaign_params(work)
    for k in ("c1", "c2", "c_DMF"):
        assert getattr(got, k) == pytest.approx(getattr(truth, k), rel=0.12), k
    # inside these narrower bands c5 (MT differential to ground) and c_GB2 (MT mesh) act alike: their sum
    # is found, the split is not (the Welch bands, to 100-200 Hz, separate them)
    assert got.c5 + got.c_GB2 == pytest.approx(truth.c5 + truth.c_GB2, rel=0.12)
