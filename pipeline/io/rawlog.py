"""Writers of raw test logs in the layouts of ``docs/raw-format.md``: MCAP (JSON or protobuf), HDF5, CSV.

A log holds topics; a topic is either ``block`` (each message carries a start time, a sample interval and
arrays of samples) or ``sample`` (one message per sample with its own stamp).  Every writer writes to a
temporary file and renames it, so a log is either complete or absent.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import orjson
import pandas as pd
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

from pipeline import __version__
from pipeline.errors import ParameterError
from pipeline.io.atomic import atomic_path
from pipeline.io.mcapbulk import CHUNK_SIZE, Messages, Pieces, concat, json_objects, write_bulk
from pipeline.records import RawTest, Topic

ENCODINGS: tuple[str, ...] = ("json", "protobuf")
#: The waveform start of every TDMS channel a test writes (the groups start together).
TDMS_START = np.datetime64("2026-01-01T00:00:00", "ns")


def _is_int(a: np.ndarray) -> bool:
    return np.issubdtype(a.dtype, np.integer)


def _json_schema(topic: Topic) -> dict[str, object]:
    props: dict[str, object] = {}
    if topic.layout == "block":
        props["t0_ns"] = {"type": "integer", "description": "time of the first sample [ns]"}
        props["dt_ns"] = {"type": "integer", "description": "sample interval [ns]"}
        for name, col in topic.columns.items():
            props[name] = {"type": "array", "items": {"type": "integer" if _is_int(col) else "number"},
                           "description": f"samples [{topic.units[name]}]"}
    else:
        props["stamp_ns"] = {"type": "integer", "description": "sample time [ns]"}
        for name, col in topic.columns.items():
            props[name] = {"type": "integer" if _is_int(col) else "number",
                           "description": f"[{topic.units[name]}]"}
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": topic.schema,
            "type": "object", "properties": props, "required": list(props)}


def _json_payloads(topic: Topic) -> Pieces:
    """The topic's messages as JSON.

    A block per message, by orjson from the numpy columns as they are (16 times ``json.dumps``'s speed; a
    block with a non-finite value, which orjson would write as ``null``, by ``json.dumps``, as ``NaN``), or
    one object per sample, assembled by numpy (:func:`pipeline.io.mcapbulk.json_objects`, the bytes
    ``json.dumps`` writes).  Either parses to the same numbers.
    """
    names = list(topic.columns)
    if topic.layout == "block":
        cols = {n: np.ascontiguousarray(topic.columns[n]) for n in names}
        fast = all(c.dtype.kind in "iub" or (c.dtype.kind == "f" and bool(np.isfinite(c).all()))
                   for c in cols.values()) and all(c.dtype.isnative for c in cols.values())
        out = []
        for start in range(0, topic.t_ns.size, topic.block_size):
            stop = start + topic.block_size
            head: dict[str, object] = {"t0_ns": int(topic.t_ns[start]), "dt_ns": int(topic.dt_ns)}
            if fast:
                out.append(orjson.dumps(head | {n: c[start:stop] for n, c in cols.items()},
                                        option=orjson.OPT_SERIALIZE_NUMPY))
            else:
                out.append(json.dumps(head | {n: c[start:stop].tolist() for n, c in cols.items()},
                                      separators=(",", ":")).encode())
        return Pieces.of_list(out)
    return json_objects(["stamp_ns", *names], [topic.t_ns, *(topic.columns[n] for n in names)])


def _proto_file(topics: tuple[Topic, ...]) -> descriptor_pb2.FileDescriptorProto:
    fdp = descriptor_pb2.FileDescriptorProto(name="benchcal.proto", package="benchcal", syntax="proto3")
    F = descriptor_pb2.FieldDescriptorProto
    for topic in topics:
        msg = fdp.message_type.add(name=topic.schema.split(".")[-1])
        fields: list[tuple[str, int, int]] = []
        if topic.layout == "block":
            fields += [("t0_ns", F.TYPE_INT64, F.LABEL_OPTIONAL), ("dt_ns", F.TYPE_INT64, F.LABEL_OPTIONAL)]
            for name, col in topic.columns.items():
                fields.append((name, F.TYPE_SINT64 if _is_int(col) else F.TYPE_DOUBLE, F.LABEL_REPEATED))
        else:
            fields.append(("stamp_ns", F.TYPE_INT64, F.LABEL_OPTIONAL))
            for name, col in topic.columns.items():
                fields.append((name, F.TYPE_SINT64 if _is_int(col) else F.TYPE_DOUBLE, F.LABEL_OPTIONAL))
        for i, (name, ftype, label) in enumerate(fields, start=1):
            msg.field.add(name=name, number=i, type=ftype, label=label)
    return fdp


def _proto_payloads(topic: Topic, cls: type) -> list[bytes]:
    names = list(topic.columns)
    out = []
    if topic.layout == "block":
        for start in range(0, topic.t_ns.size, topic.block_size):
            stop = start + topic.block_size
            m = cls(t0_ns=int(topic.t_ns[start]), dt_ns=int(topic.dt_ns))
            for name in names:
                getattr(m, name).extend(topic.columns[name][start:stop].tolist())
            out.append(m.SerializeToString())
        return out
    cols = [topic.t_ns.tolist()] + [topic.columns[n].tolist() for n in names]
    keys = ["stamp_ns", *names]
    return [cls(**dict(zip(keys, row, strict=True))).SerializeToString() for row in zip(*cols, strict=True)]


def _message_times(topic: Topic) -> tuple[np.ndarray, np.ndarray]:
    """(log_time, publish_time) [ns] per message."""
    if topic.layout == "block":
        starts = topic.t_ns[:: topic.block_size]
        # a block is logged when its last sample is in
        last = np.minimum(np.arange(starts.size) * topic.block_size + topic.block_size - 1, topic.t_ns.size - 1)
        # on the logger's clock (``log_ns``; the samples' own stamps where the two are one clock)
        return topic.log_ns[last] + topic.dt_ns, starts
    return topic.log_ns, topic.t_ns


def write_mcap(path: Path, test: RawTest, *, encoding: str = "json", chunk_size: int = CHUNK_SIZE) -> Path:
    """Write a test as MCAP: one channel per topic, messages in log-time order, zstd chunks.

    Written in bulk by :func:`pipeline.io.mcapbulk.write_bulk`: the bytes ``mcap.writer.Writer`` writes.
    """
    if encoding not in ENCODINGS:
        msg = f"encoding: expected one of {', '.join(ENCODINGS)}, got {encoding!r}"
        raise ParameterError(msg)
    if encoding == "json":
        schemas = [("jsonschema", json.dumps(_json_schema(t), sort_keys=True).encode()) for t in test.topics]
        payloads = [_json_payloads(t) for t in test.topics]
    else:
        fdp = _proto_file(test.topics)
        pool = descriptor_pool.DescriptorPool()
        pool.Add(fdp)
        data = descriptor_pb2.FileDescriptorSet(file=[fdp]).SerializeToString()
        schemas = [("protobuf", data) for _ in test.topics]
        payloads = [Pieces.of_list(_proto_payloads(t, message_factory.GetMessageClass(
            pool.FindMessageTypeByName(t.schema)))) for t in test.topics]
    times = [_message_times(t) for t in test.topics]
    order_t = np.concatenate([lt for lt, _ in times])
    order_c = np.concatenate([np.full(lt.size, i) for i, (lt, _) in enumerate(times)])
    order_k = np.concatenate([np.arange(lt.size) for lt, _ in times])
    order = np.lexsort((order_k, order_c, order_t))
    which, k = order_c[order], order_k[order]
    channels = []
    for i, (t, (enc, d), (lt, pt), data) in enumerate(zip(test.topics, schemas, times, payloads, strict=True)):
        mine = k[which == i]                    # this topic's messages in the order they are written
        if np.any(np.diff(mine) < 0):
            data = data.take(mine)
        channels.append((t.name, encoding, (t.schema, enc, d), Messages(mine, lt[mine], pt[mine], data)))
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        write_bulk(fh, library=f"benchcal {__version__}", channels=channels, which=which, chunk_size=chunk_size)
    return Path(path)


def write_hdf5(path: Path, test: RawTest) -> Path:
    """Write a test as HDF5: one group per topic (name without the leading '/', '/' kept as nesting)."""
    with atomic_path(path) as tmp, h5py.File(tmp, "w", track_order=True) as f:
        f.attrs["writer"] = f"benchcal {__version__}"
        for topic in test.topics:
            g = f.create_group(topic.name.strip("/"), track_order=True)
            g.attrs["layout"] = topic.layout
            g.attrs["schema"] = topic.schema
            g.create_dataset("time_ns", data=topic.t_ns)
            g["time_ns"].attrs["unit"] = "ns"
            if topic.layout == "sample":
                g.create_dataset("log_time_ns", data=topic.log_ns)
                g["log_time_ns"].attrs["unit"] = "ns"
            for name, col in topic.columns.items():
                g.create_dataset(name, data=col)
                g[name].attrs["unit"] = topic.units[name]
    return Path(path)


def write_csv(path: Path, test: RawTest) -> Path:
    """Write a test as one CSV file.

    Write a test as one CSV: a ``time_s`` column and one column ``topic.field`` per field (topic name without the
    leading '/', '/' as '.'), empty where the field has no sample at that time: every topic keeps its own rate and
    stamps.  Numbers are written as the shortest text that reads back the same double, assembled by numpy
    (:meth:`pipeline.io.mcapbulk.Pieces.of_finite_numbers`, :func:`pipeline.io.mcapbulk.concat`).
    """
    times = np.unique(np.concatenate([t.t_ns for t in test.topics]))
    names, columns = ["time_s"], [(times / 1e9, np.arange(times.size))]
    for topic in test.topics:
        pos = np.searchsorted(times, topic.t_ns)
        for name, col in topic.columns.items():
            names.append(f"{topic.name.strip('/').replace('/', '.')}.{name}")
            columns.append((np.asarray(col), pos))
    parts = []
    for k, (values, pos) in enumerate(columns):
        if values.dtype.kind not in "iuf" or not np.isfinite(values).all() or np.any(np.diff(pos) <= 0):
            return _write_csv_pandas(path, names, columns, times.size)
        cells = Pieces.of_finite_numbers(values)
        length = np.zeros(times.size, np.int64)
        length[pos] = cells.length
        parts += [Pieces.constant(b"," if k else b"", times.size), Pieces(cells.buffer, length)]
    rows = concat([*parts, Pieces.constant(b"\n", times.size)])
    with atomic_path(path) as tmp:
        tmp.write_bytes(",".join(names).encode() + b"\n" + rows.buffer.tobytes())
    return Path(path)


def _write_csv_pandas(path: Path, names: list[str], columns: list[tuple[np.ndarray, np.ndarray]], n: int) -> Path:
    """:func:`write_csv` by pandas: ``%.15g``, empty where missing.

    For the columns numpy does not assemble: a non-finite value, two samples at one time.
    """
    data: dict[str, object] = {}
    for name, (values, pos) in zip(names, columns, strict=True):
        full = pd.array([pd.NA] * n, dtype="Int64" if _is_int(values) else "Float64")
        full[pos] = values
        data[name] = full
    with atomic_path(path) as tmp:
        pd.DataFrame(data).to_csv(tmp, index=False, float_format="%.15g", na_rep="", lineterminator="\n")
    return Path(path)


def write_test(folder: Path, test: RawTest, *, fmt: str = "mcap", encoding: str = "json") -> Path:
    """Write ``test`` into ``folder`` as ``<id><suffix>`` in a format of :data:`pipeline.io.formats.WRITABLE`.

    ``encoding`` goes to the writers that take it (MCAP).  Returns the file's path.
    """
    from pipeline.io.formats import BY_NAME, WRITABLE

    if fmt not in WRITABLE:
        msg = f"format: expected one of {', '.join(WRITABLE)}, got {fmt!r}"
        raise ParameterError(msg)
    spec = BY_NAME[fmt]
    options = {k: v for k, v in {"encoding": encoding}.items() if k in spec.options}
    path: Path = spec.function("writer")(Path(folder) / f"{test.entry['id']}{spec.suffix}", test, **options)
    return path


def tdms_group(topic: str) -> str:
    """The TDMS group of a topic: its name without the leading '/', '/' as '.'."""
    return topic.strip("/").replace("/", ".")


def write_tdms(path: Path, test: RawTest) -> Path:
    """Write a test as NI TDMS: a group per topic, a channel per field with its ``unit_string``.

    A block topic (uniform samples) is a waveform: ``wf_start_time``, ``wf_start_offset`` [s] and
    ``wf_increment`` [s] on each channel.  A sample topic (one stamp per sample) also gets its stamps as a
    channel ``stamp_ns``, which the topics table names as its time.
    """
    from nptdms import ChannelObject, GroupObject, RootObject, TdmsWriter

    objects: list[Any] = [RootObject(properties={"writer": f"benchcal {__version__}"})]
    for topic in test.topics:
        g = tdms_group(topic.name)
        objects.append(GroupObject(g, properties={"schema": topic.schema, "layout": topic.layout}))
        wave = {"wf_start_time": TDMS_START, "wf_start_offset": float(topic.t_ns[0]) * 1e-9,
                "wf_increment": float(topic.dt_ns) * 1e-9} if topic.layout == "block" else {}
        for name, col in topic.columns.items():
            objects.append(ChannelObject(g, name, np.asarray(col, dtype=np.float64),
                                         properties={"unit_string": topic.units[name], **wave}))
        if topic.layout != "block":
            objects.append(ChannelObject(g, "stamp_ns", np.asarray(topic.t_ns, dtype=np.int64),
                                         properties={"unit_string": "ns"}))
    with atomic_path(path) as tmp, TdmsWriter(str(tmp)) as w:
        w.write_segment(objects)
    return Path(path)


@dataclass(frozen=True)
class SynthResult:
    """What a synthetic campaign's writer wrote: the folder, its manifest and the log files."""

    folder: Path
    manifest: Path
    files: tuple[Path, ...]


def topics_table(fmt: str, test: RawTest, mcap_layouts: dict[str, dict[str, Any]]) -> dict[str, dict[str, object]]:
    """The manifest's ``[topics]`` table for a test written in ``fmt``: where each topic keeps its times.

    ``mcap_layouts``: the logger's own layouts (block or sample) of the topics it writes as MCAP messages.
    """
    if fmt == "mcap":
        return mcap_layouts
    if fmt == "hdf5":
        return {t.name: {"layout": "columns", "time": "time_ns", "time_unit": "ns"} for t in test.topics}
    if fmt == "tdms":      # a group per topic: the DAQ a waveform, the drives with their stamps
        return {t.name: {"group": tdms_group(t.name)} if t.layout == "block" else
                {"group": tdms_group(t.name), "time": "stamp_ns", "time_unit": "ns"} for t in test.topics}
    return {t.name: {"layout": "columns", "prefix": t.name.strip("/").replace("/", "."), "time": "time_s",
                     "time_unit": "s"} for t in test.topics}


def topic_summary(test: RawTest, fmt: str) -> dict[str, dict[str, object]]:
    """Each topic of a written test: its schema, messages, samples and fields (a test entry's ``topics``)."""
    out: dict[str, dict[str, object]] = {}
    for t in test.topics:
        n = int(t.t_ns.size)
        messages = -(-n // t.block_size) if (t.layout == "block" and fmt == "mcap") else n
        out[t.name] = {"schema": t.schema, "messages": messages, "samples": n,
                       "fields": list(t.columns)}
    return out
