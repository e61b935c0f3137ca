"""`benchcal synth`: the campaign folder, its manifest and logs read back by the formats' own libraries."""

from __future__ import annotations

import hashlib
import json
import tomllib
from pathlib import Path

import h5py
import numpy as np
import pandas as pd
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory

from pipeline.cli import main
from pipeline.errors import ConfigError
from pipeline.stages.synth import synth_campaign

DURATION = 2.0


@pytest.fixture(scope="module")
def campaign(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("raw") / "c1"
    synth_campaign(folder, seed=5, duration=DURATION)
    return folder


def manifest(folder: Path) -> dict:
    return tomllib.loads((folder / "campaign.toml").read_text())


def test_manifest_describes_the_programme(campaign: Path) -> None:
    doc = manifest(campaign)
    assert doc["format"] == "benchcal-campaign"
    assert doc["version"] == 1
    kinds = {t["id"]: t["kind"] for t in doc["tests"]}
    assert kinds == {"ol_chirp": "ol_chirp", "rst_chirp": "rst_chirp", "dr_chirp": "dr_chirp",
                     "rst_step": "rst_step", "step_disturbance": "step_disturbance"}
    tests = {t["id"]: t for t in doc["tests"]}
    assert (tests["ol_chirp"]["g1"], tests["ol_chirp"]["g2"]) == ("3", "4")
    assert (tests["rst_chirp"]["g1"], tests["rst_chirp"]["g2"]) == ("5", "5")
    assert tests["rst_chirp"]["gains"] == {"kp": 1.5, "ki": 75.0, "kd": 0.75, "tf": 100.0}
    assert "gains" not in tests["ol_chirp"]
    chirp = next(e for e in tests["dr_chirp"]["excitation"] if e["type"] == "log_chirp")
    assert chirp["signal"] == "T1"
    assert chirp["t1_s"] == DURATION
    assert doc["channels"]["w3"] == {"topic": "/daq", "field": "ED_counts", "unit": "counts", "ppr": 9600,
                                     "interpolation": 64}
    assert doc["channels"]["w6"]["quadrature"] == 4
    assert doc["channels"]["w_ref"]["command"] is True
    assert (campaign / doc["campaign"]["bench_params"]).is_file()


def test_mcap_read_back_with_the_plain_reader(campaign: Path) -> None:
    doc = manifest(campaign)
    for entry in doc["tests"]:
        with open(campaign / entry["file"], "rb") as fh:
            reader = make_reader(fh)
            summary = reader.get_summary()
            counts = summary.statistics.channel_message_counts
            found = {}
            for ch in summary.channels.values():
                found[ch.topic] = (summary.schemas[ch.schema_id].name, counts[ch.id], ch.message_encoding)
            expected = entry["topics"]
            assert set(found) == set(expected)
            samples = dict.fromkeys(found, 0)
            last = dict.fromkeys(found, -1)
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                assert schema.encoding == "jsonschema"
                props = json.loads(schema.data)["properties"]
                data = json.loads(message.data)
                assert set(data) == set(props)
                if "t0_ns" in data:
                    samples[channel.topic] += len(data["T1"])
                    assert isinstance(data["EM1_counts"][0], int)
                else:
                    samples[channel.topic] += 1
                    assert data["stamp_ns"] > last[channel.topic]       # per-sample stamps increase
                    last[channel.topic] = data["stamp_ns"]
                    assert message.log_time >= data["stamp_ns"]          # arrival after sampling
            for topic, (schema_name, n_msgs, enc) in found.items():
                assert schema_name == expected[topic]["schema"]
                assert enc == "json"
                assert n_msgs == expected[topic]["messages"]
                assert samples[topic] == expected[topic]["samples"]
            daq = expected["/daq"]
            assert daq["samples"] == round(entry["duration_s"] * 10_000)


def test_same_seed_gives_byte_identical_logs(tmp_path: Path) -> None:
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    synth_campaign(a, seed=11, duration=1.0)
    synth_campaign(b, seed=11, duration=1.0)
    synth_campaign(c, seed=12, duration=1.0)

    def digest(folder: Path) -> dict[str, str]:
        return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())
                if p.name != "campaign.toml"}

    assert digest(a) == digest(b)
    assert digest(a)["rst_chirp.mcap"] != digest(c)["rst_chirp.mcap"]
    assert (a / "campaign.toml").read_text().replace("name = \"a\"", "") == \
        (b / "campaign.toml").read_text().replace("name = \"b\"", "")


def test_refuses_to_overwrite_without_force(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = tmp_path / "c"
    synth_campaign(folder, seed=1, duration=0.5)
    before = (folder / "rst_chirp.mcap").read_bytes()
    with pytest.raises(ConfigError, match="--force"):
        synth_campaign(folder, seed=2, duration=0.5)
    assert (folder / "rst_chirp.mcap").read_bytes() == before
    rc = main(["synth", str(folder), "--seed", "2", "--duration", "0.5"])
    assert rc == 2
    assert "already holds a campaign" in capsys.readouterr().err
    rc = main(["synth", str(folder), "--seed", "2", "--duration", "0.5", "--force"])
    assert rc == 0
    assert (folder / "rst_chirp.mcap").read_bytes() != before
    assert not list(tmp_path.glob(".c.*"))          # no temporary folders left behind


def test_bad_rate_is_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["synth", str(tmp_path / "x"), "--rate", "2500.5", "--duration", "0.2"])
    err = capsys.readouterr().err
    assert rc == 2
    assert "rate" in err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x").exists()


def test_protobuf_hdf5_and_csv_hold_the_same_samples(tmp_path: Path) -> None:
    kw = {"seed": 3, "duration": 0.5}
    synth_campaign(tmp_path / "pb", encoding="protobuf", **kw)
    synth_campaign(tmp_path / "js", **kw)
    synth_campaign(tmp_path / "h5", fmt="hdf5", **kw)
    synth_campaign(tmp_path / "csv", fmt="csv", **kw)
    # JSON reference: the drive M2 speed and the DAQ ED counts of the RST chirp
    ref_speed, ref_counts = [], []
    with open(tmp_path / "js" / "rst_chirp.mcap", "rb") as fh:
        for _, ch, msg in make_reader(fh).iter_messages(topics=["/drive/m2", "/daq"]):
            d = json.loads(msg.data)
            if ch.topic == "/daq":
                ref_counts += d["ED_counts"]
            else:
                ref_speed.append(d["speed_rpm"])
    with open(tmp_path / "pb" / "rst_chirp.mcap", "rb") as fh:
        reader = make_reader(fh, decoder_factories=[ProtobufDecoderFactory()])
        pb_speed, pb_counts = [], []
        for schema, ch, _, dec in reader.iter_decoded_messages(topics=["/drive/m2", "/daq"]):
            assert schema.encoding == "protobuf"
            if ch.topic == "/daq":
                pb_counts += list(dec.ED_counts)
            else:
                pb_speed.append(dec.speed_rpm)
    assert pb_speed == ref_speed
    assert pb_counts == ref_counts
    with h5py.File(tmp_path / "h5" / "rst_chirp.h5", "r") as f:
        assert list(f["drive/m2/speed_rpm"][:]) == ref_speed
        assert list(f["daq/ED_counts"][:]) == ref_counts
        assert f["daq/T1"].attrs["unit"] == "N*m"
    frame = pd.read_csv(tmp_path / "csv" / "rst_chirp.csv")
    assert frame["drive.m2.speed_rpm"].dropna().tolist() == ref_speed
    assert frame["daq.ED_counts"].dropna().astype(np.int64).tolist() == ref_counts
    doc = manifest(tmp_path / "csv")
    assert doc["topics"]["/daq"] == {"layout": "columns", "prefix": "daq", "time": "time_s", "time_unit": "s"}


def test_backlash_option_is_recorded(tmp_path: Path) -> None:
    synth_campaign(tmp_path / "b", seed=0, duration=0.5, backlash=0.005)
    tests = {t["id"]: t for t in manifest(tmp_path / "b")["tests"]}
    assert tests["rst_step"]["backlash_rad"] == 0.005


def test_logger_options_daq_speeds_and_drops(tmp_path: Path) -> None:
    rc = main(["synth", str(tmp_path / "o"), "--duration", "0.5", "--quadrature", "2", "--drop", "0.05",
               "--jitter-us", "100", "--drive-rate", "500"])
    assert rc == 0
    doc = manifest(tmp_path / "o")
    assert doc["logger"]["quadrature"] == 2
    assert doc["logger"]["drive_rate_hz"] == 500.0
    tests = {t["id"]: t for t in doc["tests"]}
    m2 = tests["rst_chirp"]["topics"]["/drive/m2"]
    assert 200 < m2["samples"] < 250                     # 250 at 500 Hz, 5 % dropped
    assert doc["channels"]["w6"]["quadrature"] == 2
    speeds = []
    with open(tmp_path / "o" / "rst_chirp.mcap", "rb") as fh:
        for _, _, msg in make_reader(fh).iter_messages(topics=["/daq"]):
            speeds += json.loads(msg.data)["EM2_speed_rpm"]
    # the DAQ's speed: EM2 counts over 1 ms, a staircase of 2 pi / (4096 * 2 * 1 ms) rad/s
    step = 2 * np.pi / (4096 * 2 * 1e-3) * 60 / (2 * np.pi)
    levels = np.array(speeds) / step
    np.testing.assert_allclose(levels, np.round(levels), atol=1e-3)
    assert main(["synth", str(tmp_path / "p"), "--quadrature", "3", "--duration", "0.2"]) == 2


@pytest.mark.parametrize("awkward", [False, True])
def test_csv_writes_every_number_exactly_and_blanks_where_no_sample(tmp_path: Path, awkward: bool) -> None:
    """Two topics at their own rates in one CSV: each cell reads back the exact double or integer (the
    shortest text, numpy-assembled), a blank where the topic has no sample; with a NaN in a column the file
    is written by pandas instead (``%.15g``), the NaN as a blank, the rest to 15 digits."""
    from pipeline.io.rawlog import write_csv
    from pipeline.io.readers.csv import read_csv
    from pipeline.records import RawTest, Topic

    rng = np.random.default_rng(2)
    n = 40
    t = np.arange(n, dtype=np.int64) * 100_000
    x = np.array([12345678.123456789, 1e-5, -0.0, 99.99000000000001] * (n // 4)) * rng.uniform(0.5, 2, n)
    if awkward:
        x[5] = np.nan
    counts = rng.integers(-2**60, 2**60, n // 4)
    daq = Topic("/daq", "benchcal.Daq", "block", {"x": x}, {"x": "1"}, t, t, dt_ns=100_000, block_size=10)
    drive = Topic("/drive/m2", "benchcal.Drive", "sample", {"c": counts}, {"c": "counts"}, t[::4] + 7, t[::4] + 7)
    path = write_csv(tmp_path / "t.csv", RawTest(entry={}, topics=(daq, drive), simulation=None))
    got = read_csv(path, {"/daq": ["x"], "/drive/m2": ["c"]},
                   {"/daq": {"prefix": "daq"}, "/drive/m2": {"prefix": "drive.m2"}})
    keep = np.isfinite(x)
    np.testing.assert_array_equal(got[("/daq", "x")].t, t[keep] / 1e9)
    if awkward:
        np.testing.assert_allclose(got[("/daq", "x")].values, x[keep], rtol=1e-14)
    else:
        np.testing.assert_array_equal(got[("/daq", "x")].values, x)
    np.testing.assert_array_equal(got[("/drive/m2", "c")].t, (t[::4] + 7) / 1e9)
    # read as doubles, as every CSV cell is: exact where the double holds the integer
    np.testing.assert_array_equal(got[("/drive/m2", "c")].values, counts.astype(np.float64))
    lines = path.read_text().splitlines()
    assert lines[0] == "time_s,daq.x,drive.m2.c"
    assert lines[2].split(",")[1] == ""                        # no DAQ sample at 7 ns
    assert lines[3].endswith(",")                               # no drive sample at 0.1 ms
