"""MCAP in bulk.  The writer against the library's own: the same bytes as ``mcap.writer.Writer.add_message``
message by message, for JSON and protobuf, over several chunks, and where a topic's messages arrive out of
their own order.  The indexed JSON reader against the record-by-record one: the same samples, on our files
and on a third-party one, and the record-by-record reader wherever the index cannot be trusted."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader
from mcap.writer import CompressionType, IndexType, Writer

from pipeline import __version__
from pipeline.errors import FormatError
from pipeline.io import rawlog
from pipeline.io.mcapbulk import Pieces, concat, interleave, json_objects
from pipeline.io.readers import mcap as mcap_reader
from pipeline.io.readers.base import json_loads
from pipeline.io.readers.mcapindex import json_channels
from pipeline.records import RawTest, Topic


def _library_mcap(test: RawTest, encoding: str, chunk_size: int) -> bytes:
    """The test written by mcap's Writer, one ``add_message`` per message (what rawlog did before)."""
    if encoding == "json":
        schemas = [("jsonschema", json.dumps(rawlog._json_schema(t), sort_keys=True).encode()) for t in test.topics]
        payloads = [_json_messages(t) for t in test.topics]
    else:
        fdp = rawlog._proto_file(test.topics)
        pool = descriptor_pool.DescriptorPool()
        pool.Add(fdp)
        data = descriptor_pb2.FileDescriptorSet(file=[fdp]).SerializeToString()
        schemas = [("protobuf", data) for _ in test.topics]
        payloads = [rawlog._proto_payloads(t, message_factory.GetMessageClass(pool.FindMessageTypeByName(t.schema)))
                    for t in test.topics]
    times = [rawlog._message_times(t) for t in test.topics]
    stamps = [(int(lt[k]), c, k) for c, (lt, _) in enumerate(times) for k in range(lt.size)]
    fh = io.BytesIO()
    w = Writer(fh, compression=CompressionType.ZSTD, chunk_size=chunk_size)
    w.start(profile="", library=f"benchcal {__version__}")
    ids = []
    for topic, (enc, data) in zip(test.topics, schemas, strict=True):
        sid = w.register_schema(name=topic.schema, encoding=enc, data=data)
        ids.append(w.register_channel(topic=topic.name, message_encoding=encoding, schema_id=sid))
    for lt, c, k in sorted(stamps):
        w.add_message(channel_id=ids[c], log_time=lt, data=payloads[c][k], publish_time=int(times[c][1][k]),
                      sequence=k)
    w.finish()
    return fh.getvalue()


def _json_messages(topic: Topic) -> list[bytes]:
    """``json.dumps`` of every message, block or sample."""
    names = list(topic.columns)
    if topic.layout == "block":
        return [json.dumps({"t0_ns": int(topic.t_ns[s]), "dt_ns": int(topic.dt_ns),
                            **{n: topic.columns[n][s:s + topic.block_size].tolist() for n in names}},
                           separators=(",", ":")).encode() for s in range(0, topic.t_ns.size, topic.block_size)]
    return [json.dumps({"stamp_ns": int(topic.t_ns[i]), **{n: topic.columns[n][i].item() for n in names}},
                       separators=(",", ":")).encode() for i in range(topic.t_ns.size)]


def _test(rng: np.random.Generator) -> RawTest:
    """A DAQ in blocks, a drive whose messages arrive out of order (its log stamps jitter past the next
    sample's) and a counter topic of integers."""
    n = 3000
    t = np.arange(n, dtype=np.int64) * 100_000
    daq = Topic("/daq", "benchcal.Daq", "block", {"T1": np.round(rng.normal(50, 20, n), 2),
                                               "EM_counts": np.cumsum(rng.integers(0, 9, n))},
                {"T1": "N*m", "EM_counts": "counts"}, t, t, dt_ns=100_000, block_size=250)
    m = n // 10
    ts = np.arange(m, dtype=np.int64) * 1_000_000 + 37
    arrival = ts + rng.integers(0, 2_500_000, m)                    # later than the next sample's, at times
    speed = rng.normal(1000, 30, m)
    speed[[3, 7, 11]] = [np.nan, np.inf, -np.inf]
    drive = Topic("/drive/m2", "benchcal.Drive", "sample", {"speed_rpm": speed, "torque_nm": 1e-7 * rng.normal(size=m),
                                                         "big": rng.normal(size=m) * 1e300},
                  {"speed_rpm": "rpm", "torque_nm": "N*m", "big": "1"}, ts, arrival)
    counts = Topic("/enc", "benchcal.Enc", "sample", {"c": rng.integers(-2**40, 2**40, m), "ok": rng.random(m) < 0.5},
                   {"c": "counts", "ok": "1"}, ts, ts + 5)
    return RawTest(entry={}, topics=(daq, drive, counts), simulation=None)


@pytest.mark.parametrize("encoding", ["json", "protobuf"])
@pytest.mark.parametrize("chunk_size", [256, 4096, 1024 * 1024])        # 256: less than the schemas take
def test_bulk_mcap_is_the_library_writers_bytes(tmp_path: Path, encoding: str, chunk_size: int) -> None:
    test = _test(np.random.default_rng(3))
    lt = rawlog._message_times(test.topics[1])[0]
    assert np.any(np.diff(lt) < 0), "the drive's messages must arrive out of their own order"
    path = rawlog.write_mcap(tmp_path / "t.mcap", test, encoding=encoding, chunk_size=chunk_size)
    expected = _library_mcap(test, encoding, chunk_size)
    assert path.read_bytes() == expected
    with path.open("rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    assert len(summary.chunk_indexes) > (10 if chunk_size <= 4096 else 0)


def test_json_payloads_read_as_json_dumps_writes_them() -> None:
    """Per-sample payloads are ``json.dumps``'s bytes; a DAQ block (orjson's, or ``json.dumps``'s where it holds a
    non-finite value) parses to the same numbers, awkward ones included, in strict JSON where it can."""
    test = _test(np.random.default_rng(4))
    for topic in test.topics:
        p = rawlog._json_payloads(topic)
        got = [p.buffer[s:s + n].tobytes() for s, n in zip(p.start, p.length, strict=True)]
        if topic.layout == "sample":
            assert got == _json_messages(topic), topic.name
        assert [json.loads(g) for g in got] == [json.loads(m) for m in _json_messages(topic)], topic.name
    n = 8
    t = np.arange(n, dtype=np.int64) * 1000
    awkward = np.array([1e-5, 1e16, 0.1, 123456789.0, 5e-324, 1.7976931348623157e308, -0.0, 2.5])
    for col, strict in ((awkward, True), (np.where(np.arange(n) == 3, np.nan, awkward), False)):
        daq = Topic("/daq", "benchcal.Daq", "block", {"x": col, "k": np.arange(n) - 4, "b": np.arange(n) % 2 == 0},
                    {"x": "1", "k": "counts", "b": "1"}, t, t, dt_ns=1000, block_size=3)
        p = rawlog._json_payloads(daq)
        got = [p.buffer[s:s + m].tobytes() for s, m in zip(p.start, p.length, strict=True)]
        want = _json_messages(daq)
        parsed = [json.loads(g) for g in got]
        assert json.dumps(parsed) == json.dumps([json.loads(w) for w in want])     # NaN == NaN, -0.0 kept
        assert all(type(a) is type(b) for g, w in zip(parsed, want, strict=True)
                   for a, b in zip(g["k"] + g["b"], json.loads(w)["k"] + json.loads(w)["b"], strict=True))
        assert (b"NaN" not in b"".join(got)) is strict
        assert json.dumps([json_loads(g) for g in got]) == json.dumps(parsed)        # orjson, or Python's reader


def test_interleave_and_concat() -> None:
    a, b = Pieces.of_list([b"a1", b"", b"a333"]), Pieces.of_list([b"bb", b"b"])
    merged = interleave([a, b], np.array([1, 0, 0, 1, 0]))
    assert merged.buffer.tobytes() == b"bba1ba333"
    assert merged.length.tolist() == [2, 2, 0, 1, 4]
    both = concat([a, Pieces.constant(b"-", 3), json_objects(["x"], [np.array([1.5, -2.0, 1e-5])])])
    assert both.buffer.tobytes() == b'a1-{"x":1.5}-{"x":-2.0}a333-{"x":1e-05}'
    assert Pieces.of_list([b"x", b"yy", b"zzz"]).take(np.array([2, 0])).buffer.tobytes() == b"zzzx"


@pytest.mark.parametrize("mean_length", [3, 2000])
def test_interleave_of_short_and_of_long_items(mean_length: int) -> None:
    """Both ways of merging (labelled bytes for short items, joined runs for long ones: the DAQ's blocks)
    give the items in the order ``which`` says, runs of one list and empty items included."""
    rng = np.random.default_rng(mean_length)
    which = np.repeat(rng.integers(0, 3, 60), rng.integers(1, 5, 60))
    items = [[rng.integers(0, 256, int(rng.integers(0, 2 * mean_length))).astype(np.uint8).tobytes()
              for _ in range(int(np.sum(which == k)))] for k in range(3)]
    merged = interleave([Pieces.of_list(i) for i in items], which)
    nxt = [iter(i) for i in items]
    want = [next(nxt[k]) for k in which.tolist()]
    assert merged.buffer.tobytes() == b"".join(want)
    assert merged.length.tolist() == [len(w) for w in want]


def _read_both(monkeypatch: pytest.MonkeyPatch, path: Path, requests: dict[str, list[str]],
               layouts: dict[str, dict[str, object]]) -> tuple[dict, dict]:
    """``read_mcap`` through the index and record by record."""
    indexed = mcap_reader.read_mcap(path, requests, layouts)
    with monkeypatch.context() as m:
        m.setattr(mcap_reader, "_indexed_json", lambda fh, topics: {})
        plain = mcap_reader.read_mcap(path, requests, layouts)
    return indexed, plain


def _same(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k].t, b[k].t, err_msg=str(k))
        np.testing.assert_array_equal(a[k].values, b[k].values, err_msg=str(k))


@pytest.mark.parametrize("chunk_size", [4096, 1024 * 1024])
def test_indexed_json_read_equals_the_record_by_record_read(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                            chunk_size: int) -> None:
    test = _test(np.random.default_rng(5))
    path = rawlog.write_mcap(tmp_path / "t.mcap", test, chunk_size=chunk_size)
    with path.open("rb") as fh:
        got = json_channels(fh, make_reader(fh).get_summary(), {"/daq", "/drive/m2", "/enc"})
    assert got is not None
    assert set(got) == {"/daq", "/drive/m2", "/enc"}
    requests = {"/daq": ["T1", "EM_counts"], "/drive/m2": ["speed_rpm", "torque_nm", "big"], "/enc": ["c"]}
    layouts = {"/daq": {"layout": "block", "t0": "t0_ns", "dt": "dt_ns"}, "/drive/m2": {"time": "stamp_ns"},
               "/enc": {"time": "log_time"}}
    indexed, plain = _read_both(monkeypatch, path, requests, layouts)
    _same(indexed, plain)
    assert indexed[("/daq", "T1")].values.size == 3000
    # the drive's samples in file order (its messages arrive out of their own order)
    assert np.any(np.diff(indexed[("/drive/m2", "speed_rpm")].t) < 0)


def test_indexed_json_read_of_a_third_party_file(thirdparty: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The web demo's ``example.mcap`` (two chunks of JSON mouse events, written by another library)."""
    path = thirdparty / "mcap" / "example.mcap"
    with path.open("rb") as fh:
        got = json_channels(fh, make_reader(fh).get_summary(), {"mouse"})
    assert got is not None
    assert len(got["mouse"].objects) == 111
    indexed, plain = _read_both(monkeypatch, path, {"mouse": ["clientX", "clientY"]}, {})
    _same(indexed, plain)


def _json_file(path: Path, payloads: list[bytes], **writer: object) -> Path:
    with path.open("wb") as fh:
        w = Writer(fh, **writer)                                       # type: ignore[arg-type]
        w.start()
        cid = w.register_channel("x", "json", w.register_schema("X", "jsonschema", b"{}"))
        for i, data in enumerate(payloads):
            w.add_message(cid, log_time=i, data=data, publish_time=i)
        w.finish()
    return path


@pytest.mark.parametrize(("payloads", "writer"), [
    ([b'{"a":1}', b'{"a":2},{"a":3}'], {}),                     # a payload that is a run of values
    ([b'{"a":1}', b'{"a":'], {}),                               # a payload that is not JSON
    ([b'{"a":1}', b'{"a":2}'], {"index_types": IndexType.CHUNK}),  # chunks without message indexes
    ([b'{"a":1}', b'{"a":2}'], {"compression": CompressionType.LZ4}),
    ([b'{"a":1}', b'{"a":2}'], {"compression": CompressionType.NONE}),
])
def test_the_index_is_used_only_where_it_can_be_trusted(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                       payloads: list[bytes], writer: dict[str, object]) -> None:
    path = _json_file(tmp_path / "x.mcap", payloads, **writer)
    with path.open("rb") as fh:
        got = json_channels(fh, make_reader(fh).get_summary(), {"x"})
    def parses(p: bytes) -> bool:
        try:
            json.loads(p)
        except json.JSONDecodeError:
            return False
        return True

    valid = all(parses(p) for p in payloads)
    assert (got is not None) == (valid and writer.get("index_types") is None)
    if not valid:
        with pytest.raises(FormatError, match="topic 'x': a message is not JSON"):
            mcap_reader.read_mcap(path, {"x": ["a"]}, {})
    else:
        indexed, plain = _read_both(monkeypatch, path, {"x": ["a"]}, {})
        _same(indexed, plain)
        assert indexed[("x", "a")].values.tolist() == [1.0, 2.0]
