"""`benchcal ingest`: the formats agree, third-party logs through a manifest, bad input isolated."""

from __future__ import annotations

import hashlib
import re
import shutil
import tomllib
import warnings
from pathlib import Path

import h5py
import numpy as np
import pytest
import tomli_w
from asammdf import MDF
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from pipeline.cli import main
from pipeline.errors import ConfigError
from pipeline.io.store import read_test_record
from pipeline.stages.synth import synth_campaign
from tests.stagecalls import ingest_campaign

KW = {"seed": 4, "duration": 1.0}


@pytest.fixture(scope="module")
def formats(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("fmt")
    out = {}
    for name, extra in (("mcap", {}), ("protobuf", {"encoding": "protobuf"}), ("hdf5", {"fmt": "hdf5"}),
                        ("csv", {"fmt": "csv"})):
        synth_campaign(root / "raw" / name, **KW, **extra)
        res = ingest_campaign(root / "raw" / name, root / "processed")
        assert not res.failed, res.failed
        out[name] = root / "processed" / name
    return out


def test_the_formats_give_the_same_processed_signals(formats: dict[str, Path]) -> None:
    ref = {p.stem: read_test_record(p) for p in (formats["mcap"] / "tests").glob("*.h5")}
    assert set(ref) == {"ol_chirp", "rst_chirp", "dr_chirp", "rst_step", "step_disturbance"}
    for name in ("protobuf", "hdf5", "csv"):
        for tid, r in ref.items():
            other = read_test_record(formats[name] / "tests" / f"{tid}.h5")
            assert other.fs == r.fs
            assert other.t0 == pytest.approx(r.t0, abs=1e-12)
            assert set(other.signals) == set(r.signals), (name, tid)
            for sig, ch in r.signals.items():
                np.testing.assert_allclose(other.signals[sig].values, ch.values, rtol=1e-12, atol=1e-12,
                                           err_msg=f"{name} {tid} {sig}")


def test_record_contents_and_provenance(formats: dict[str, Path]) -> None:
    root = formats["mcap"]
    rec = read_test_record(root / "tests" / "ol_chirp.h5")
    assert rec.fs == 10_000.0
    assert rec.kind == "ol_chirp"
    assert rec.signals["w3"].unit == "rad/s"
    assert rec.signals["T6"].unit == "N*m"
    assert "central differences" in rec.signals["w3"].method
    raw = root.parents[1] / "raw" / "mcap" / "ol_chirp.mcap"
    assert rec.provenance["source_sha256"] == hashlib.sha256(raw.read_bytes()).hexdigest()
    assert rec.entry["g1"] == "3"
    assert rec.entry["file"] == "ol_chirp.mcap"
    # the drive's reference is at 1 kHz: the RST test is on a 1 kHz base, its DAQ channels decimated
    rst = read_test_record(root / "tests" / "rst_chirp.h5")
    assert rst.fs == 1000.0
    assert "resample_poly" in rst.signals["w6"].method
    # the speeds agree with the drive's own speed signal (same encoder, other differentiation)
    d = rst.signals["w6"].values - rst.signals["w6_drive"].values
    assert np.sqrt(np.mean(d[20:-20] ** 2)) < 0.5
    assert (root / "bench.toml").is_file()


def _damage(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def test_bad_tests_are_reported_and_the_others_go_on(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    raw = tmp_path / "raw" / "bad"
    synth_campaign(raw, fmt="hdf5", **KW)
    doc = tomllib.loads((raw / "campaign.toml").read_text())
    tests = {t["id"]: t for t in doc["tests"]}
    tests["rst_step"]["file"] = "missing.h5"
    tests["step_disturbance"]["file"] = "../../outside.h5"
    doc["channels"]["T1"]["range"] = [-50.0, 50.0]          # dr_chirp's T1 runs up to 115 N m: saturated
    with h5py.File(raw / "ol_chirp.h5", "r+") as f:         # ol_chirp: timestamps going backwards
        t = f["daq/time_ns"][...]
        t[100] = t[98]
        f["daq/time_ns"][...] = t
    with h5py.File(raw / "rst_chirp.h5", "r+") as f:        # rst_chirp: a NaN in the drive's reference
        v = f["drive/m2/speed_ref_rpm"][...]
        v[50] = np.nan
        f["drive/m2/speed_ref_rpm"][...] = v
    (raw / "campaign.toml").write_text(tomli_w.dumps(doc))
    res = ingest_campaign(raw, tmp_path / "processed")
    assert set(res.failed) == {"rst_step", "step_disturbance", "dr_chirp", "ol_chirp", "rst_chirp"}
    # an optional channel that fails its checks is left out, not fatal: T1 is not needed by rst_chirp
    assert "does not exist" in res.failed["rst_step"]
    assert "outside the campaign folder" in res.failed["step_disturbance"]
    assert "saturated" in res.failed["dr_chirp"]
    assert "'T1'" in res.failed["dr_chirp"]
    assert "backwards" in res.failed["ol_chirp"]
    assert "ol_chirp.h5" in res.failed["ol_chirp"]
    assert "NaN" in res.failed["rst_chirp"]
    assert "'w_ref'" in res.failed["rst_chirp"]
    # the CLI: one line per failure, exit code 1, the good tests written
    tests["dr_chirp"].pop("range", None)
    doc["channels"]["T1"].pop("range")
    (raw / "campaign.toml").write_text(tomli_w.dumps(doc))
    rc = main(["ingest", str(raw), "--processed", str(tmp_path / "p2")])
    out, err = capsys.readouterr()
    assert rc == 1
    assert "ok      dr_chirp" in out
    assert len([line for line in err.splitlines() if line.startswith("FAILED")]) == 4
    assert (tmp_path / "p2" / "bad" / "tests" / "dr_chirp.h5").is_file()


@pytest.mark.parametrize(("edit", "needle"), [
    (lambda d: d["channels"]["w6"].update(unit="furlongs"), "channels.w6.unit: unknown unit"),
    (lambda d: d["channels"].pop("w6"), "no channel 'w6'"),
    (lambda d: d["channels"]["w6"].update(field="EM9_counts"), "EM9_counts"),
    (lambda d: d["tests"][1].update(kind="sine_dwell"), "unknown kind"),
    (lambda d: d["tests"][1].update(g1="9"), "gear"),
    (lambda d: d["channels"]["w_ref"].update(command="yes"), "channels.w_ref.command: Input should be a valid boolean"),
    (lambda d: d["channels"]["T6"].update(bandwidth_hz=-1.0), "channels.T6.bandwidth_hz: Input should be greater"),
    (lambda d: d["channels"]["w3"].update(interpolation=0), "channels.w3.interpolation: Input should be greater than"),
])
def test_manifest_mistakes_name_what_is_wrong(tmp_path: Path, edit, needle: str) -> None:
    raw = tmp_path / "raw" / "m"
    synth_campaign(raw, seed=0, duration=0.3)
    doc = tomllib.loads((raw / "campaign.toml").read_text())
    edit(doc)
    (raw / "campaign.toml").write_text(tomli_w.dumps(doc))
    # a broken channel map is refused before any test is read; a broken test entry fails that test alone
    if needle.startswith("channels."):
        with pytest.raises(ConfigError, match=re.escape(f"campaign.toml: {needle}")):
            ingest_campaign(raw, tmp_path / "processed")
        return
    res = ingest_campaign(raw, tmp_path / "processed")
    assert any(needle in e for e in res.failed.values())


def test_gap_is_an_error(tmp_path: Path) -> None:
    raw = tmp_path / "raw" / "g"
    synth_campaign(raw, seed=0, duration=0.5, fmt="hdf5")
    with h5py.File(raw / "rst_chirp.h5", "r+") as f:
        g = f["drive/m2"]
        keep = np.r_[0:100, 200:g["time_ns"].shape[0]]
        data = {k: g[k][...][keep] for k in g}
        for k in list(g):
            del g[k]
        for k, v in data.items():
            g.create_dataset(k, data=v)
    res = ingest_campaign(raw, tmp_path / "processed")
    assert "gap of" in res.failed["rst_chirp"]


def _write_manifest(folder: Path, channels: dict, tests: list, topics: dict | None = None) -> None:
    doc = {"format": "benchcal-campaign", "version": 1, "campaign": {"name": folder.name},
           "topics": topics or {}, "channels": channels, "tests": tests}
    (folder / "campaign.toml").write_text(tomli_w.dumps(doc))


def test_a_campaign_around_thirdparty_files(thirdparty: Path, tmp_path: Path) -> None:
    raw = tmp_path / "raw" / "third"
    raw.mkdir(parents=True)
    shutil.copy(thirdparty / "mdf" / "ASAP2_Demo_V171.mf4", raw / "demo.mf4")
    shutil.copy(thirdparty / "mcap" / "cdr_test_0.mcap", raw / "cdr.mcap")
    ms1 = "ASAM.M.SCALAR.FLOAT64.IDENTICAL"          # 1 ms raster
    ms2 = "ASAM.M.SCALAR.SLONG.IDENTICAL"
    _write_manifest(raw, {
        "w_ref": {"topic": "", "field": ms1, "unit": "rpm"},
        "w6": {"topic": "", "field": ms2, "unit": "rpm"},
        "T1": {"topic": "/test_topic", "field": "float64_value", "unit": "N*m"},
    }, [
        {"id": "mdf_step", "file": "demo.mf4", "kind": "rst_step", "g1": "5", "g2": "5"},
        {"id": "cdr_step", "file": "cdr.mcap", "kind": "rst_step", "g1": "5", "g2": "5"},
    ])
    res = ingest_campaign(raw, tmp_path / "processed")
    assert set(res.written) == {"mdf_step"}, res.failed
    assert "cdr_step" in res.failed                     # the MCAP has no MDF channel names: a clear error
    rec = read_test_record(res.written["mdf_step"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with MDF(str(raw / "demo.mf4")) as mdf:
            ref = mdf.get(ms1)
    assert rec.fs == pytest.approx(1000.0, rel=1e-3)
    # the 1 ms raster drifts by 1.6 % of a step over the record: regularised by linear interpolation
    assert "interpolated" in rec.signals["w_ref"].method
    expected = np.interp(rec.time(), ref.timestamps, ref.samples) * 2 * np.pi / 60
    np.testing.assert_allclose(rec.signals["w_ref"].values, expected, rtol=1e-10, atol=1e-12)

    raw2 = tmp_path / "raw" / "third2"
    raw2.mkdir(parents=True)
    shutil.copy(thirdparty / "mcap" / "cdr_test_0.mcap", raw2 / "cdr.mcap")
    lay = {"/test_topic": {"layout": "sample", "time": "log_time", "time_unit": "ns"}}
    _write_manifest(raw2, {"w_ref": {"topic": "/test_topic", "field": "int32_value", "unit": "rad/s"},
                           "w6": {"topic": "/test_topic", "field": "float64_value", "unit": "rad/s"}},
                    [{"id": "cdr_step", "file": "cdr.mcap", "kind": "rst_step", "g1": "5", "g2": "5"}], lay)
    # its fields hold one value each (int32_value = 123 in all three messages): a step test whose reference
    # and speed never move is refused, naming the channel, rather than analysed
    res = ingest_campaign(raw2, tmp_path / "processed")
    assert "channel 'w_ref' (/test_topic/int32_value) is flat: all 3 samples are 123" in res.failed["cdr_step"]
    with open(raw2 / "cdr.mcap", "rb") as fh:
        vals = [d.int32_value for _, _, _, d in make_reader(fh, decoder_factories=[DecoderFactory()])
                .iter_decoded_messages(topics=["/test_topic"])]
    assert set(vals) == {123}


def test_truncated_log_is_ingested_up_to_the_damage_with_a_warning(tmp_path: Path,
                                                                   capsys: pytest.CaptureFixture[str]) -> None:
    raw = tmp_path / "raw" / "t"
    synth_campaign(raw, seed=0, duration=2.0)
    data = (raw / "rst_chirp.mcap").read_bytes()
    (raw / "rst_chirp.mcap").write_bytes(data[: int(len(data) * 0.6)])
    rc = main(["ingest", str(raw), "--processed", str(tmp_path / "p")])
    err = capsys.readouterr().err
    assert "warning rst_chirp" in err
    assert "truncated" in err
    rec = read_test_record(tmp_path / "p" / "t" / "tests" / "rst_chirp.h5")
    assert 0 < rec.n < 2000                               # fewer than the 2 s at 1 kHz of the full log
    assert "truncated" in rec.provenance["warnings"]
    assert rc == 0
