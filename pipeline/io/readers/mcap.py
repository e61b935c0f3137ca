"""MCAP logs (JSON, protobuf and ROS 2 CDR messages): listing and reading."""

from __future__ import annotations

import json
import warnings
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.errors import FormatError, SignalError
from pipeline.io.readers.base import (
    KNOWN_ENCODINGS,
    LogWarning,
    Samples,
    get_path,
    json_loads,
    numeric_1d,
    numeric_paths,
    time_scale,
)

_LIST_ELEMENTS = 16        # arrays up to this length list every element in `inspect`


def _decoder_factories() -> list[Any]:
    from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory
    from mcap_ros2.decoder import DecoderFactory as Ros2DecoderFactory

    return [ProtobufDecoderFactory(), Ros2DecoderFactory()]


def _schema_label(schema: Any) -> str:
    return f"{schema.name!r} ({schema.encoding})" if schema else "none"


def _decoder(schema: Any, channel: Any) -> Any:
    """The decoder of a channel's messages; any failure of a decoding library becomes a FormatError."""
    enc = channel.message_encoding
    if enc not in KNOWN_ENCODINGS:
        msg = f"unknown message encoding {enc!r} (expected one of {', '.join(KNOWN_ENCODINGS)})"
        raise FormatError(msg)
    for factory in _decoder_factories():
        try:
            dec = factory.decoder_for(enc, schema)
        except Exception as err:  # a schema the library cannot parse (bad field, bad bytes)
            msg = f"schema {_schema_label(schema)} cannot be parsed: {type(err).__name__}: {err}"
            raise FormatError(msg) from None
        if dec is not None:
            return dec
    msg = f"no decoder for message encoding {enc!r} with schema {_schema_label(schema)}"
    raise FormatError(msg)


def _decode(schema: Any, channel: Any, data: bytes, cache: dict[int, Any]) -> Any:
    """Decode one message to a dict (JSON) or an object (protobuf, ROS 2)."""
    if channel.message_encoding == "json":
        try:
            return json_loads(data)
        except (json.JSONDecodeError, UnicodeDecodeError) as err:
            msg = f"a message is not JSON: {err}"
            raise FormatError(msg) from None
    dec = cache.get(channel.id)
    if dec is None:
        dec = cache[channel.id] = _decoder(schema, channel)
    try:
        return dec(data)
    except Exception as err:  # a decoder's own failure: bad schema or corrupt payload
        msg = f"cannot decode a message: {type(err).__name__}: {err}"
        raise FormatError(msg) from None


def _iter_mcap(fh: Any, topics: Iterable[str] | None = None) -> Iterator[tuple[Any, Any, Any]]:
    """(schema, channel, message) in file order; indexed read where possible, else a streaming read.

    A truncated or damaged file yields the complete messages before the damage, with a LogWarning.
    """
    from mcap.exceptions import McapError
    from mcap.reader import make_reader
    from mcap.stream_reader import StreamReader

    wanted = None if topics is None else set(topics)
    try:
        reader = make_reader(fh)
        summary = reader.get_summary()
    except (McapError, ValueError, EOFError, OSError, Exception):
        summary = None
    if summary is not None and summary.chunk_indexes:
        try:
            yield from reader.iter_messages(topics=list(wanted) if wanted is not None else None,
                                            log_time_order=False)
            return
        except Exception as err:
            warnings.warn(f"indexed read failed ({type(err).__name__}: {err}); reading as a stream",
                          LogWarning, stacklevel=3)
    fh.seek(0)
    from mcap.records import Channel, Message, Schema

    schemas: dict[int, Any] = {}
    channels: dict[int, Any] = {}
    n = 0
    try:
        for record in StreamReader(fh, skip_magic=False).records:
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message):
                ch = channels.get(record.channel_id)
                if ch is None or (wanted is not None and ch.topic not in wanted):
                    continue
                n += 1
                yield schemas.get(ch.schema_id), ch, record
    except Exception as err:
        warnings.warn(f"file is truncated or damaged after {n} complete messages "
                      f"({type(err).__name__}: {err})", LogWarning, stacklevel=3)


def verify_mcap(path: Path) -> None:
    """Chunk CRCs and sizes, the data-section CRC and the chunk indexes (:mod:`pipeline.io.readers.mcapcheck`)."""
    from pipeline.io.readers.mcapcheck import verify

    verify(path)


def inspect_mcap(path: Path) -> dict[str, Any]:
    """Topics, schemas, encodings, numeric fields, message counts, rates and time spans of an MCAP file."""
    topics: dict[str, dict[str, Any]] = {}
    cache: dict[int, Any] = {}
    with open(path, "rb") as fh, warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", LogWarning)
        for schema, channel, message in _iter_mcap(fh):
            t = topics.get(channel.topic)
            if t is None:
                t = topics[channel.topic] = {
                    "schema": schema.name if schema else "", "schema_encoding": schema.encoding if schema else "",
                    "message_encoding": channel.message_encoding, "messages": 0, "t_first_ns": message.log_time,
                    "t_last_ns": message.log_time, "fields": [], "error": None,
                }
                try:
                    decoded = _decode(schema, channel, message.data, cache)
                    t["fields"] = [{"path": p, "length": n} for p, n in numeric_paths(decoded)]
                except FormatError as err:
                    t["error"] = str(err)
            t["messages"] += 1
            t["t_first_ns"] = min(t["t_first_ns"], message.log_time)
            t["t_last_ns"] = max(t["t_last_ns"], message.log_time)
        notes = [str(w.message) for w in caught if issubclass(w.category, LogWarning)]
        fh.seek(0)
        channels_without_messages = _summary_channels(fh)
    for topic, info in channels_without_messages.items():
        topics.setdefault(topic, {**info, "messages": 0, "t_first_ns": None, "t_last_ns": None, "fields": [],
                                  "error": None})
    for t in topics.values():
        span = (t["t_last_ns"] - t["t_first_ns"]) / 1e9 if t["t_first_ns"] is not None else 0.0
        t["span_s"] = span
        t["rate_hz"] = (t["messages"] - 1) / span if span > 0 else None
    return {"file": str(path), "format": "mcap", "topics": topics, "warnings": notes}


def _summary_channels(fh: Any) -> dict[str, dict[str, Any]]:
    from mcap.reader import make_reader

    try:
        summary = make_reader(fh).get_summary()
    except Exception:
        return {}
    if summary is None:
        return {}
    out = {}
    for ch in summary.channels.values():
        sc = summary.schemas.get(ch.schema_id)
        out[ch.topic] = {"schema": sc.name if sc else "", "schema_encoding": sc.encoding if sc else "",
                         "message_encoding": ch.message_encoding}
    return out


def read_mcap(path: Path, requests: dict[str, list[str]], layouts: dict[str, dict[str, Any]],
              optional: frozenset[tuple[str, str]] = frozenset()) -> dict[tuple[str, str], Samples]:
    """Read fields from an MCAP file.

    Parameters
    ----------
    requests : dict
        topic -> list of field paths.
    layouts : dict
        topic -> its ``[topics]`` table from the manifest (``layout`` = ``block`` with ``t0``/``dt``
        fields, or ``sample`` with ``time`` = a field, ``log_time`` or ``publish_time``; ``time_unit``).

    Raises
    ------
    SignalError, FormatError
        A missing topic or field, an undecodable message, a non-numeric field.
    """
    found, times, dts, seen = _collect(path, requests, layouts, optional)
    for topic in requests:
        if topic not in seen:
            if all((topic, f) in optional for f in requests[topic]):
                found.pop(topic)
                continue
            msg = f"{path}: topic {topic!r} not found (or it has no messages)"
            raise SignalError(msg)
    out: dict[tuple[str, str], Samples] = {}
    for topic, fields in found.items():
        out.update(_assemble(path, topic, fields, layouts.get(topic, {}), times[topic], dts[topic]))
    return out


def _collect(path: Path, requests: dict[str, list[str]], layouts: dict[str, dict[str, Any]],
             optional: frozenset[tuple[str, str]]
             ) -> tuple[dict[str, dict[str, list[Any]]], dict[str, list[Any]], dict[str, list[Any]], set[str]]:
    """The requested fields' values, the time stamps (and block intervals) per topic, and the topics seen.

    JSON channels are read through the file's index where it allows (:mod:`pipeline.io.readers.mcapindex`),
    the others (and every channel of a file without a usable index) message by message.
    """
    found: dict[str, dict[str, list[Any]]] = {t: {f: [] for f in fs} for t, fs in requests.items()}
    times: dict[str, list[Any]] = {t: [] for t in requests}
    dts: dict[str, list[Any]] = {t: [] for t in requests}
    seen: set[str] = set()
    with open(path, "rb") as fh:
        bulk = _indexed_json(fh, set(requests))
        for topic, ch in bulk.items():
            seen.add(topic)
            _resolve_fields(path, topic, found[topic], ch.objects[0], optional)
            lay = layouts.get(topic, {})
            try:
                if lay.get("layout") == "block":
                    times[topic] = _values(ch.objects, lay["t0"])
                    dts[topic] = _values(ch.objects, lay["dt"])
                else:
                    tkey = lay.get("time", "log_time")
                    times[topic] = (ch.log_time.tolist() if tkey == "log_time" else ch.publish_time.tolist()
                                    if tkey == "publish_time" else _values(ch.objects, tkey))
                for f in found[topic]:
                    found[topic][f] = _values(ch.objects, f)
            except (KeyError, AttributeError, IndexError, TypeError) as err:
                msg = f"{path}: topic {topic!r}: field not found in a message: {err}"
                raise SignalError(msg) from None
        rest = [t for t in requests if t not in bulk]
        if rest:
            fh.seek(0)
            _collect_messages(path, fh, rest, layouts, optional, found, times, dts, seen)
    return found, times, dts, seen


def _indexed_json(fh: Any, topics: set[str]) -> dict[str, Any]:
    """The JSON channels of ``topics`` read through the index ({} where the file does not allow it)."""
    from mcap.reader import make_reader

    from pipeline.io.readers.mcapindex import json_channels

    try:
        summary = make_reader(fh).get_summary()
        got = json_channels(fh, summary, topics) if summary is not None else None
    except Exception:                 # a damaged index or summary: the message-by-message reader copes
        got = None
    return got or {}


def _values(objects: list[Any], field: str) -> list[Any]:
    """The field of every decoded message (a top-level key of a JSON object without a path walk)."""
    if field.isidentifier() and isinstance(objects[0], dict):
        return [d[field] for d in objects]
    return [get_path(d, field) for d in objects]


def _resolve_fields(path: Path, topic: str, fields: dict[str, list[Any]], first: Any,
                    optional: frozenset[tuple[str, str]]) -> None:
    """Drop the optional fields the topic's first message does not have; a missing required one is an error."""
    for f in list(fields):
        try:
            get_path(first, f)
        except (KeyError, AttributeError, IndexError, TypeError):
            if (topic, f) in optional:
                del fields[f]
            else:
                msg = f"{path}: topic {topic!r}: no field {f!r} in its messages"
                raise SignalError(msg) from None


def _collect_messages(path: Path, fh: Any, topics: list[str], layouts: dict[str, dict[str, Any]],
                      optional: frozenset[tuple[str, str]], found: dict[str, dict[str, list[Any]]],
                      times: dict[str, list[Any]], dts: dict[str, list[Any]], seen: set[str]) -> None:
    """:func:`_collect` for ``topics``, one message at a time."""
    resolved: set[str] = set()
    cache: dict[int, Any] = {}
    for schema, channel, message in _iter_mcap(fh, topics):
        topic = channel.topic
        seen.add(topic)
        lay = layouts.get(topic, {})
        try:
            d = _decode(schema, channel, message.data, cache)
        except FormatError as err:
            msg = f"{path}: topic {topic!r}: {err}"
            raise FormatError(msg) from None
        if topic not in resolved:           # first message: drop optional fields it does not have
            resolved.add(topic)
            _resolve_fields(path, topic, found[topic], d, optional)
        try:
            if lay.get("layout") == "block":
                times[topic].append(get_path(d, lay["t0"]))
                dts[topic].append(get_path(d, lay["dt"]))
            else:
                tkey = lay.get("time", "log_time")
                times[topic].append(message.log_time if tkey == "log_time" else
                                    message.publish_time if tkey == "publish_time" else get_path(d, tkey))
            for f, acc in found[topic].items():
                acc.append(get_path(d, f))
        except (KeyError, AttributeError, IndexError, TypeError) as err:
            msg = f"{path}: topic {topic!r}: field not found in a message: {err}"
            raise SignalError(msg) from None


def _assemble(path: Path, topic: str, fields: dict[str, list[Any]], lay: dict[str, Any], times: list[Any],
              dts: list[Any]) -> dict[tuple[str, str], Samples]:
    """One topic's samples with their times [s]: a block topic's samples spread over each block's interval."""
    out: dict[tuple[str, str], Samples] = {}
    scale = time_scale(lay.get("time_unit", "ns"), path, topic)
    if lay.get("layout") == "block":
        lengths = np.array([len(v) for v in fields[next(iter(fields))]]) if fields else np.zeros(0, int)
        t0 = np.asarray(times, dtype=np.float64)
        dt = np.asarray(dts, dtype=np.float64)
        offsets = np.arange(lengths.sum()) - np.repeat(np.cumsum(lengths) - lengths, lengths)
        t = (np.repeat(t0, lengths) + offsets * np.repeat(dt, lengths)) * scale
        for f, vals in fields.items():
            arr = np.concatenate([np.asarray(v, dtype=np.float64) for v in vals]) if vals else np.zeros(0)
            if arr.size != t.size:
                msg = f"{path}: topic {topic!r} field {f!r}: arrays of unequal length in a block"
                raise SignalError(msg)
            out[(topic, f)] = Samples(t, arr)
        return out
    t = np.asarray(times, dtype=np.float64) * scale
    for f, vals in fields.items():
        out[(topic, f)] = Samples(t, numeric_1d(vals, f"{path}: topic {topic!r} field {f!r}", "a number per message"))
    return out


def start_mcap(path: Path) -> float | None:
    """The first message's log time [s since 1970, UTC] from the file's statistics, or None without them.

    Only the summary section is read (the footer points at it); a file without statistics has no start here.
    """
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        try:
            summary = make_reader(fh).get_summary()
        except Exception:
            return None
    if summary is None or summary.statistics is None or not summary.statistics.message_count:
        return None
    return summary.statistics.message_start_time / 1e9
