"""Readers never crash: every log the tests hold, good, damaged or hostile, gives a listing or one ``error:`` line.

The hostile files are written here: ROS 2 schemas the decoder cannot parse (a service definition with its
``---`` separator, an invalid field name, bytes that are not UTF-8), a JSON message that is not JSON, an
unknown message encoding; and damaged copies of the third-party files (truncated, bit-flipped).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from mcap.writer import Writer

from pipeline.cli import main
from pipeline.errors import FormatError, SignalError
from pipeline.io.logs import inspect_log, read_signals

THIRDPARTY = Path(__file__).resolve().parent / "data" / "thirdparty"


def _mcap(path: Path, channels: list[tuple[str, str, str, bytes, list[bytes]]]) -> Path:
    """An MCAP file of channels (topic, message encoding, schema encoding, schema bytes, messages)."""
    with path.open("wb") as fh:
        w = Writer(fh)
        w.start(profile="ros2", library="benchcal tests")
        for topic, enc, schema_enc, schema, messages in channels:
            sid = w.register_schema(name=f"test/{topic.strip('/')}", encoding=schema_enc, data=schema)
            cid = w.register_channel(topic=topic, message_encoding=enc, schema_id=sid)
            for k, m in enumerate(messages):
                w.add_message(cid, log_time=k * 1_000_000, data=m, publish_time=k * 1_000_000)
        w.finish()
    return path


#: A CDR message of one int32 (encapsulation header, then the value).
CDR_INT32 = b"\x00\x01\x00\x00" + (7).to_bytes(4, "little")


def hostile_files(folder: Path) -> dict[str, Path]:
    """Each hostile case as a file, by name."""
    good = ("/good", "json", "jsonschema", json.dumps({"type": "object"}).encode(),
            [json.dumps({"x": float(k)}).encode() for k in range(5)])
    cases = {
        "service_event": ("/add/_service_event", "cdr", "ros2msg",
                          b"int64 a\nint64 b\n---\nint64 sum\n", [CDR_INT32]),
        "invalid_field_name": ("/bad_field", "cdr", "ros2msg", b"int32 9lives\n", [CDR_INT32]),
        "schema_not_utf8": ("/bytes", "cdr", "ros2msg", b"int32 x\xff\xfe\n", [CDR_INT32]),
        "json_not_json": ("/broken", "json", "jsonschema", b"{}", [b"{not json"]),
        "unknown_encoding": ("/odd", "flatbuffer", "flatbuffer", b"\x00", [b"\x01\x02"]),
    }
    return {name: _mcap(folder / f"{name}.mcap", [good, case]) for name, case in cases.items()}


def damaged_copies(folder: Path, sources: list[Path] | None = None) -> list[Path]:
    """Truncated and bit-flipped copies of every third-party log (or of ``sources``)."""
    out = []
    rng = np.random.default_rng(0)
    for src in sources or sorted(p for p in THIRDPARTY.rglob("*") if p.suffix in (".mcap", ".mf4")):
        data = bytearray(src.read_bytes())
        for frac in (0.5, 0.9):
            p = folder / f"{src.stem}.cut{int(frac * 100)}{src.suffix}"
            p.write_bytes(bytes(data[: int(len(data) * frac)]))
            out.append(p)
        flipped = bytearray(data)
        for k in rng.integers(8, len(data), size=8):
            flipped[k] ^= 0xFF
        p = folder / f"{src.stem}.flipped{src.suffix}"
        p.write_bytes(bytes(flipped))
        out.append(p)
    return out


@pytest.mark.parametrize("name", ["service_event", "invalid_field_name", "schema_not_utf8", "json_not_json",
                                  "unknown_encoding"])
def test_a_channel_that_cannot_be_decoded_is_listed_with_its_reason(tmp_path: Path, name: str) -> None:
    path = hostile_files(tmp_path)[name]
    topics = inspect_log(path)["topics"]
    assert topics["/good"]["error"] is None
    assert [f["path"] for f in topics["/good"]["fields"]] == ["x"]
    bad = next(t for n, t in topics.items() if n != "/good")
    assert bad["error"]
    assert "Traceback" not in bad["error"]


@pytest.mark.parametrize("name", ["service_event", "invalid_field_name", "schema_not_utf8", "json_not_json"])
def test_reading_an_undecodable_topic_names_file_topic_and_schema(tmp_path: Path, name: str) -> None:
    path = hostile_files(tmp_path)[name]
    topic = next(t for t in inspect_log(path)["topics"] if t != "/good")
    with pytest.raises(FormatError, match=rf"{path.name}.*topic '{topic}'"):
        read_signals(path, {topic: ["x"]}, {topic: {"layout": "sample", "time": "log_time"}})
    # the decodable topic of the same file still reads
    got = read_signals(path, {"/good": ["x"]}, {"/good": {"layout": "sample", "time": "log_time"}})
    np.testing.assert_array_equal(got[("/good", "x")].values, np.arange(5.0))


def tdms_files(folder: Path) -> list[Path]:
    """A TDMS log as synth writes it, damaged copies of it, and one whose channels have no time base."""
    from nptdms import ChannelObject, TdmsWriter

    from pipeline.stages.synth import synth_campaign

    synth_campaign(folder / "t", seed=0, duration=0.5, fmt="tdms")
    good = folder / "t" / "rst_step.tdms"
    out = [good, *damaged_copies(folder, [good])]
    bare = folder / "no_time_base.tdms"
    with TdmsWriter(str(bare)) as w:
        w.write_segment([ChannelObject("daq", "T1", np.arange(10.0))])
    return [*out, bare]


def test_inspect_never_prints_a_traceback(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Every log the tests hold, good, damaged or hostile: a listing (exit 0) or one error line (exit 2)."""
    files = sorted(p for p in THIRDPARTY.rglob("*") if p.suffix in (".mcap", ".mf4"))
    files += list(hostile_files(tmp_path).values()) + damaged_copies(tmp_path) + tdms_files(tmp_path)
    assert len(files) > 45
    for path in files:
        rc = main(["inspect", str(path)])
        out, err = capsys.readouterr()
        assert "Traceback" not in out + err, path.name
        assert rc in (0, 2), path.name
        if rc == 2:
            lines = [line for line in err.splitlines() if line.strip()]
            assert len(lines) == 1, (path.name, err)
            assert lines[0].startswith("error: ")
            assert path.name in lines[0]
        else:
            assert out.startswith(f"{path}: "), path.name


def test_a_tdms_channel_without_a_time_base_is_a_clear_error(tmp_path: Path) -> None:
    bare = tdms_files(tmp_path)[-1]
    assert inspect_log(bare)["groups"][0]["channels"][0]["rate_hz"] is None
    with pytest.raises(SignalError, match=r"daq/T1: no time base"):
        read_signals(bare, {"/daq": ["T1"]}, {})
