"""Readers against logs written by other tools (tests/data/thirdparty) and damaged files."""

from __future__ import annotations

import json
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
from asammdf import MDF
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from pipeline.cli import main
from pipeline.errors import FormatError, SignalError
from pipeline.io.logs import LogWarning, detect_format, inspect_log, read_signals

MCAP_FILES = ["talker.mcap", "cdr_test_0.mcap", "wrong_rmw_test_0.mcap", "example.mcap",
              "conformance/OneMessage.mcap", "conformance/OneMessage-ch-chx-mx-pad-rch-rsh-st-sum.mcap",
              "conformance/TenMessages.mcap", "conformance/TenMessages-ch.mcap"]


@pytest.mark.parametrize("name", MCAP_FILES)
def test_inspect_every_thirdparty_mcap(thirdparty: Path, name: str, capsys: pytest.CaptureFixture[str]) -> None:
    path = thirdparty / "mcap" / name
    info = inspect_log(path)
    assert info["format"] == "mcap"
    assert info["topics"]
    rc = main(["inspect", str(path), "--format", "json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert set(out["topics"]) == set(info["topics"])


def test_inspect_listings_match_the_files(thirdparty: Path) -> None:
    talker = inspect_log(thirdparty / "mcap" / "talker.mcap")["topics"]
    assert talker["/rosout"]["schema"] == "rcl_interfaces/msg/Log"
    assert talker["/rosout"]["messages"] == 10
    assert {"stamp.sec", "stamp.nanosec", "level", "line"} <= {f["path"] for f in talker["/rosout"]["fields"]}
    assert talker["/parameter_events"]["messages"] == 0
    cdr = inspect_log(thirdparty / "mcap" / "cdr_test_0.mcap")["topics"]
    assert "int32_value" in {f["path"] for f in cdr["/test_topic"]["fields"]}
    arrays = {f["path"]: f["length"] for f in cdr["/array_topic"]["fields"]}
    assert arrays["float64_values[]"] == 3
    assert "float64_values[2]" in arrays
    mouse = inspect_log(thirdparty / "mcap" / "example.mcap")["topics"]["mouse"]
    assert mouse["messages"] == 111
    assert mouse["schema"] == "MouseEvent"
    wrong = inspect_log(thirdparty / "mcap" / "wrong_rmw_test_0.mcap")["topics"]["/test_topic"]
    assert "unknown message encoding 'wrong_format'" in wrong["error"]
    ten = inspect_log(thirdparty / "mcap" / "conformance" / "TenMessages.mcap")["topics"]["example"]
    expected = json.loads((thirdparty / "mcap" / "conformance" / "TenMessages.json").read_text())
    n_msgs = sum(1 for r in expected["records"] if r["type"] == "Message")
    assert ten["messages"] == n_msgs == 10           # log times out of order: still all counted


def test_inspect_mdf4(thirdparty: Path, capsys: pytest.CaptureFixture[str]) -> None:
    info = inspect_log(thirdparty / "mdf" / "ASAP2_Demo_V171.mf4")
    rasters = sorted(round(g["rate_hz"]) for g in info["groups"] if g["rate_hz"] and g["rate_hz"] > 1)
    assert rasters[:3] == [10, 100, 1000]
    ms = [g for g in info["groups"] if g["samples"] == 12402]
    assert ms
    assert any(c["name"] == "ASAM.M.SCALAR.UBYTE.TAB_INTP_DEFAULT_VALUE" for g in ms for c in g["channels"])
    units = {c["name"]: c["unit"] for g in info["groups"] for c in g["channels"]}
    assert units["ASAM.M.SCALAR.UBYTE.FORM_X_PLUS_4"] == "rpm"
    assert main(["inspect", str(thirdparty / "mdf" / "ASAP2_Demo_V171.mf4")]) == 0
    assert "group 2  samples 12402" in capsys.readouterr().out


def test_truncated_mcap_yields_the_messages_before_the_damage(thirdparty: Path, tmp_path: Path) -> None:
    src = thirdparty / "mcap" / "example.mcap"
    data = src.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    info = inspect_log(cut)
    n = info["topics"]["mouse"]["messages"]
    assert 0 < n < 111
    assert any("truncated" in w and f"after {n} complete messages" in w for w in info["warnings"])
    # reading for ingest keeps the complete messages and warns
    with pytest.warns(LogWarning, match="truncated"):
        got = read_signals(cut, {"mouse": ["clientX"]}, {"mouse": {"layout": "sample", "time": "log_time"}})
    assert got[("mouse", "clientX")].values.size == n


@pytest.mark.parametrize(("content", "needle"), [
    (b"", "empty file"), (b"hello world, not a log", "unknown format"), (b"\x89MCAP0\r\n\x00\x01garbage", None),
])
def test_bad_files_are_one_line_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str], content: bytes,
                                       needle: str | None) -> None:
    f = tmp_path / "x.bin"
    f.write_bytes(content)
    rc = main(["inspect", str(f)])
    err = capsys.readouterr().err
    if needle is None:          # an MCAP magic followed by garbage: a listing of nothing, with a warning
        assert rc in (0, 2)
    else:
        assert rc == 2
        assert needle in err
        assert len(err.strip().splitlines()) == 1
        assert "Traceback" not in err


def test_read_a_ros2_field_and_refuse_a_wrong_encoding(thirdparty: Path) -> None:
    got = read_signals(thirdparty / "mcap" / "cdr_test_0.mcap", {"/test_topic": ["int32_value"]},
                       {"/test_topic": {"layout": "sample", "time": "log_time", "time_unit": "ns"}})
    s = got[("/test_topic", "int32_value")]
    ref_t, ref_v = [], []
    with open(thirdparty / "mcap" / "cdr_test_0.mcap", "rb") as fh:
        for _, _, msg, dec in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                topics=["/test_topic"]):
            ref_t.append(msg.log_time * 1e-9)
            ref_v.append(dec.int32_value)
    np.testing.assert_array_equal(s.values, ref_v)
    np.testing.assert_array_equal(s.t, ref_t)
    assert list(s.values) == [123, 123, 123]
    with pytest.raises(FormatError, match="unknown message encoding 'wrong_format'"):
        read_signals(thirdparty / "mcap" / "wrong_rmw_test_0.mcap", {"/test_topic": ["int32_value"]}, {})
    with pytest.raises(SignalError, match="no field 'nope'"):
        read_signals(thirdparty / "mcap" / "cdr_test_0.mcap", {"/test_topic": ["nope"]}, {})


def test_read_an_mdf_channel_as_asammdf_does(thirdparty: Path) -> None:
    path = thirdparty / "mdf" / "ASAP2_Demo_V171.mf4"
    name = "ASAM.M.SCALAR.FLOAT64.IDENTICAL"
    got = read_signals(path, {"": [name]}, {})[("", name)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with MDF(str(path)) as mdf:
            ref = mdf.get(name)
    np.testing.assert_array_equal(got.values, ref.samples)
    np.testing.assert_array_equal(got.t, ref.timestamps)
    assert detect_format(path) == "mdf"


def test_copy_is_untouched(thirdparty: Path, tmp_path: Path) -> None:
    """Readers open files read-only: a copy's bytes are unchanged after inspection."""
    dst = tmp_path / "talker.mcap"
    shutil.copy(thirdparty / "mcap" / "talker.mcap", dst)
    before = dst.read_bytes()
    inspect_log(dst)
    assert dst.read_bytes() == before


def test_inspect_our_hdf5_and_csv_logs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from pipeline.stages.synth import synth_campaign

    synth_campaign(tmp_path / "h", fmt="hdf5", seed=0, duration=0.5)
    synth_campaign(tmp_path / "c", fmt="csv", seed=0, duration=0.5)
    h = inspect_log(tmp_path / "h" / "rst_chirp.h5")
    daq = h["groups"]["/daq"]
    assert round(daq["rate_hz"]) == 10_000
    assert daq["samples"] == 5000
    assert {d["name"]: d["unit"] for d in daq["datasets"]}["T1"] == "N*m"
    c = inspect_log(tmp_path / "c" / "rst_chirp.csv")
    cols = {x["name"]: x for x in c["columns"]}
    assert c["time_column"] == "time_s"
    assert cols["daq.T1"]["samples"] == 5000
    assert round(cols["drive.m2.speed_rpm"]["rate_hz"]) == 1000
    for f in (tmp_path / "h" / "rst_chirp.h5", tmp_path / "c" / "rst_chirp.csv"):
        assert main(["inspect", str(f)]) == 0
    out = capsys.readouterr().out
    assert "group /drive/m2" in out
    assert "daq.EM2_counts" in out


def test_csv_numbers_read_as_python_reads_them(tmp_path: Path) -> None:
    """A body of plain numbers takes the fast float parse; every cell reads as ``float(cell)`` (17 digits,
    exponents, signs, blanks as missing), the same as when a word elsewhere sends the file cell by cell."""
    from pipeline.io.readers.csv import read_csv

    rng = np.random.default_rng(7)
    t = np.arange(200) * 1e-4
    x = rng.normal(size=200) * 10.0 ** rng.integers(-12, 12, 200)
    cells = [repr(float(v)) if i % 7 else "" for i, v in enumerate(x)]
    rows = [f"{float(ti)!r},{c},{i}" for i, (ti, c) in enumerate(zip(t, cells, strict=True))]
    fast, slow = tmp_path / "fast.csv", tmp_path / "slow.csv"
    fast.write_text("time_s,x,n\n" + "\n".join(rows) + "\n")
    slow.write_text("time_s,x,n,note\n" + "\n".join(r + ",word" for r in rows) + "\n")
    want = np.array([float(c) for c in cells if c])
    for path in (fast, slow):
        got = read_csv(path, {"/a": ["x", "n"]}, {"/a": {}})
        np.testing.assert_array_equal(got[("/a", "x")].values, want)
        np.testing.assert_array_equal(got[("/a", "x")].t, t[[bool(c) for c in cells]])
        np.testing.assert_array_equal(got[("/a", "n")].values, np.arange(200.0))
