"""Readers of raw logs: MCAP (JSON, protobuf, ROS 2 CDR), HDF5, CSV and ASAM MDF4.

Two entry points: :func:`inspect_log` lists what a file holds (for writing a channel map), and
:func:`read_signals` pulls the requested ``(topic, field)`` samples with their times.  A reader never
knows what the signals mean; :mod:`pipeline.stages.ingest` does.
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from pipeline.errors import FormatError, SignalError

MCAP_MAGIC = b"\x89MCAP0\r\n"
HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"
MDF_MAGIC = b"MDF     "
KNOWN_ENCODINGS = ("json", "protobuf", "cdr")
_LIST_ELEMENTS = 16        # arrays up to this length list every element in `inspect`


class LogWarning(UserWarning):
    """A log could be read only in part (e.g. a truncated MCAP)."""


def detect_format(path: Path) -> str:
    """``mcap``, ``hdf5``, ``mdf`` or ``csv``, from the file's first bytes (the extension for CSV).

    Raises
    ------
    FormatError
        If the file is missing, empty or of no known format.
    """
    p = Path(path)
    try:
        with open(p, "rb") as fh:
            head = fh.read(8)
    except FileNotFoundError:
        msg = f"{p}: no such file"
        raise FormatError(msg) from None
    except OSError as err:
        msg = f"{p}: cannot read: {err.strerror or err}"
        raise FormatError(msg) from None
    if head.startswith(MCAP_MAGIC):
        return "mcap"
    if head.startswith(HDF5_MAGIC):
        return "hdf5"
    if head.startswith(MDF_MAGIC):
        return "mdf"
    if p.suffix.lower() == ".csv":
        return "csv"
    if not head:
        msg = f"{p}: empty file"
        raise FormatError(msg)
    msg = f"{p}: unknown format (not MCAP, HDF5, MDF4 or .csv; first bytes {head!r})"
    raise FormatError(msg)


# --------------------------------------------------------------------------------------------- MCAP

def _decoder_factories() -> list[Any]:
    from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory
    from mcap_ros2.decoder import DecoderFactory as Ros2DecoderFactory

    return [ProtobufDecoderFactory(), Ros2DecoderFactory()]


def _decode(schema: Any, channel: Any, data: bytes, cache: dict[int, Any]) -> Any:
    """Decode one message to a dict (JSON) or an object (protobuf, ROS 2)."""
    enc = channel.message_encoding
    if enc == "json":
        return json.loads(data)
    dec = cache.get(channel.id)
    if dec is None:
        if enc not in KNOWN_ENCODINGS:
            msg = f"unknown message encoding {enc!r} (expected one of {', '.join(KNOWN_ENCODINGS)})"
            raise FormatError(msg)
        for factory in _decoder_factories():
            dec = factory.decoder_for(enc, schema)
            if dec is not None:
                break
        if dec is None:
            name = schema.name if schema else "none"
            enc_s = schema.encoding if schema else "none"
            msg = f"no decoder for message encoding {enc!r} with schema {name!r} ({enc_s})"
            raise FormatError(msg)
        cache[channel.id] = dec
    try:
        return dec(data)
    except Exception as err:  # a decoder's own failure: bad schema or corrupt payload
        msg = f"cannot decode a message: {type(err).__name__}: {err}"
        raise FormatError(msg) from None


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _children(obj: Any) -> Iterator[tuple[str, Any]]:
    if isinstance(obj, dict):
        yield from obj.items()
        return
    if hasattr(obj, "DESCRIPTOR") and hasattr(obj, "ListFields"):      # protobuf: every field, set or not
        for f in obj.DESCRIPTOR.fields:
            yield f.name, getattr(obj, f.name)
        return
    slots = getattr(type(obj), "__slots__", None)                      # ROS 2 messages (mcap_ros2)
    if slots:
        for name in slots:
            if not name.startswith("_") and hasattr(obj, name):
                yield name, getattr(obj, name)
        return
    if hasattr(obj, "__dict__"):
        yield from ((k, v) for k, v in vars(obj).items() if not k.startswith("_"))


def numeric_paths(obj: Any, prefix: str = "") -> list[tuple[str, int]]:
    """Dotted paths of the numeric leaves of a decoded message, with array lengths (0 for a scalar).

    Arrays of numbers are listed as ``name[]`` with their length, and element by element
    (``name[0]``, ...) when they are short.
    """
    out: list[tuple[str, int]] = []
    if _is_number(obj):
        return [(prefix, 0)]
    if isinstance(obj, str | bytes | bytearray):
        return []
    if isinstance(obj, list | tuple) or (hasattr(obj, "__len__") and hasattr(obj, "__getitem__")
                                          and not isinstance(obj, dict) and not hasattr(obj, "DESCRIPTOR")):
        seq = list(obj)
        if seq and all(_is_number(v) for v in seq):
            out.append((f"{prefix}[]", len(seq)))
            if len(seq) <= _LIST_ELEMENTS:
                out += [(f"{prefix}[{i}]", 0) for i in range(len(seq))]
            return out
        for i, v in enumerate(seq[:_LIST_ELEMENTS]):
            out += numeric_paths(v, f"{prefix}[{i}]")
        return out
    for name, v in _children(obj):
        out += numeric_paths(v, f"{prefix}.{name}" if prefix else name)
    return out


def get_path(obj: Any, path: str) -> Any:
    """Value at a dotted path such as ``a.b[2].c`` (``[]`` at the end: the whole array)."""
    cur = obj
    for part in path.replace("[", ".[").split("."):
        if not part:
            continue
        if part == "[]":
            return cur
        if part.startswith("["):
            cur = cur[int(part[1:-1])]
        elif isinstance(cur, dict):
            cur = cur[part]
        else:
            cur = getattr(cur, part)
    return cur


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


@dataclass(frozen=True, eq=False)
class Samples:
    """Samples of one field with their times [s] (not yet uniform) and the rate hint of the source."""

    t: np.ndarray
    values: np.ndarray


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
    found: dict[str, dict[str, list[Any]]] = {t: {f: [] for f in fs} for t, fs in requests.items()}
    resolved: set[str] = set()
    times: dict[str, list[Any]] = {t: [] for t in requests}
    dts: dict[str, list[Any]] = {t: [] for t in requests}
    cache: dict[int, Any] = {}
    seen: set[str] = set()
    with open(path, "rb") as fh:
        for schema, channel, message in _iter_mcap(fh, requests):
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
                for f in list(found[topic]):
                    try:
                        get_path(d, f)
                    except (KeyError, AttributeError, IndexError, TypeError):
                        if (topic, f) in optional:
                            del found[topic][f]
                        else:
                            msg = f"{path}: topic {topic!r}: no field {f!r} in its messages"
                            raise SignalError(msg) from None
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
    for topic in requests:
        if topic not in seen:
            if all((topic, f) in optional for f in requests[topic]):
                found.pop(topic)
                continue
            msg = f"{path}: topic {topic!r} not found (or it has no messages)"
            raise SignalError(msg)
    out: dict[tuple[str, str], Samples] = {}
    for topic, fields in found.items():
        lay = layouts.get(topic, {})
        scale = _time_scale(lay.get("time_unit", "ns"), path, topic)
        if lay.get("layout") == "block":
            lengths = np.array([len(v) for v in fields[next(iter(fields))]]) if fields else np.zeros(0, int)
            t0 = np.asarray(times[topic], dtype=np.float64)
            dt = np.asarray(dts[topic], dtype=np.float64)
            offsets = np.arange(lengths.sum()) - np.repeat(np.cumsum(lengths) - lengths, lengths)
            t = (np.repeat(t0, lengths) + offsets * np.repeat(dt, lengths)) * scale
            for f, vals in fields.items():
                arr = np.concatenate([np.asarray(v, dtype=np.float64) for v in vals]) if vals else np.zeros(0)
                if arr.size != t.size:
                    msg = f"{path}: topic {topic!r} field {f!r}: arrays of unequal length in a block"
                    raise SignalError(msg)
                out[(topic, f)] = Samples(t, arr)
        else:
            t = np.asarray(times[topic], dtype=np.float64) * scale
            for f, vals in fields.items():
                arr = _numeric_1d(vals, f"{path}: topic {topic!r} field {f!r}", "a number per message")
                out[(topic, f)] = Samples(t, arr)
    return out


def _numeric_1d(values: Any, where: str, expected: str) -> np.ndarray:
    """``values`` as a 1-D float64 array, or a SignalError saying what was expected."""
    try:
        arr = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError):
        msg = f"{where}: expected {expected}, got non-numeric values"
        raise SignalError(msg) from None
    if arr.ndim != 1:
        msg = f"{where}: expected {expected}, got arrays of shape {arr.shape[1:]}"
        raise SignalError(msg)
    return arr


def _time_scale(unit: str, path: Path, topic: str) -> float:
    scales = {"ns": 1e-9, "us": 1e-6, "ms": 1e-3, "s": 1.0}
    if unit not in scales:
        msg = f"{path}: topic {topic!r}: time_unit must be one of ns, us, ms, s, got {unit!r}"
        raise SignalError(msg)
    return scales[unit]


# --------------------------------------------------------------------------------------------- HDF5

def inspect_hdf5(path: Path) -> dict[str, Any]:
    """Datasets of an HDF5 file with shape, dtype, unit and, beside a time dataset, the rate."""
    groups: dict[str, dict[str, Any]] = {}
    try:
        with h5py.File(path, "r") as f:
            def visit(name: str, obj: Any) -> None:
                if isinstance(obj, h5py.Dataset):
                    g, _, ds = name.rpartition("/")
                    entry = groups.setdefault("/" + g, {"datasets": []})
                    unit = obj.attrs.get("unit", "")
                    entry["datasets"].append({"name": ds, "shape": list(obj.shape), "dtype": str(obj.dtype),
                                              "unit": unit.decode() if isinstance(unit, bytes) else str(unit)})
            f.visititems(visit)
            for g, entry in groups.items():
                names = [d["name"] for d in entry["datasets"]]
                tname = next((n for n in ("time_ns", "time_s", "time", "t") if n in names), None)
                if tname:
                    t = f[g.lstrip("/") + "/" + tname][...].astype(np.float64)
                    t = t * (1e-9 if tname.endswith("_ns") else 1.0)
                    span = float(t[-1] - t[0]) if t.size > 1 else 0.0
                    entry.update(time=tname, samples=int(t.size), span_s=span,
                                 rate_hz=(t.size - 1) / span if span > 0 else None)
    except OSError as err:
        msg = f"{path}: not a readable HDF5 file: {err}"
        raise FormatError(msg) from None
    return {"file": str(path), "format": "hdf5", "groups": groups, "warnings": []}


def read_hdf5(path: Path, requests: dict[str, list[str]], layouts: dict[str, dict[str, Any]],
              optional: frozenset[tuple[str, str]] = frozenset()) -> dict[tuple[str, str], Samples]:
    """Read fields: topic = group path, field = dataset, the topic's ``time`` = its time dataset."""
    out = {}
    try:
        with h5py.File(path, "r") as f:
            for topic, fields in requests.items():
                g = topic.strip("/")
                lay = layouts.get(topic, {})
                tname = lay.get("time", "time_ns")
                if g not in f:
                    if all((topic, x) in optional for x in fields):
                        continue
                    msg = f"{path}: group {topic!r} not found"
                    raise SignalError(msg)
                if tname not in f[g]:
                    msg = f"{path}: group {topic!r} has no time dataset {tname!r}"
                    raise SignalError(msg)
                t = f[g][tname][...].astype(np.float64) * _time_scale(lay.get("time_unit", "ns"), path, topic)
                for fld in fields:
                    if fld not in f[g]:
                        if (topic, fld) in optional:
                            continue
                        msg = f"{path}: group {topic!r}: dataset {fld!r} not found"
                        raise SignalError(msg)
                    v = f[g][fld][...]
                    if v.shape != t.shape:
                        msg = f"{path}: {topic}/{fld}: {v.shape[0] if v.ndim else 0} samples, time has {t.size}"
                        raise SignalError(msg)
                    out[(topic, fld)] = Samples(t, v.astype(np.float64))
    except OSError as err:
        msg = f"{path}: not a readable HDF5 file: {err}"
        raise FormatError(msg) from None
    return out


# ---------------------------------------------------------------------------------------------- CSV

def _read_csv_frame(path: Path) -> Any:
    import pandas as pd

    try:
        return pd.read_csv(path, low_memory=False)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as err:
        msg = f"{path}: not a readable CSV file: {err}"
        raise FormatError(msg) from None


def inspect_csv(path: Path) -> dict[str, Any]:
    """Columns of a CSV file with their sample counts (non-empty cells) and, given a time column, rates."""
    frame = _read_csv_frame(path)
    tcol = next((c for c in ("time_s", "time", "t", "Time") if c in frame.columns), None)
    cols = []
    for c in frame.columns:
        s = frame[c]
        n = int(s.notna().sum())
        entry: dict[str, Any] = {"name": c, "samples": n, "numeric": bool(np.issubdtype(s.dtype, np.number))}
        if tcol and c != tcol and n > 1:
            t = frame[tcol][s.notna()].to_numpy(dtype=float)
            span = float(t[-1] - t[0])
            entry["rate_hz"] = (n - 1) / span if span > 0 else None
        cols.append(entry)
    return {"file": str(path), "format": "csv", "rows": len(frame), "time_column": tcol, "columns": cols,
            "warnings": []}


def read_csv(path: Path, requests: dict[str, list[str]], layouts: dict[str, dict[str, Any]],
             optional: frozenset[tuple[str, str]] = frozenset()) -> dict[tuple[str, str], Samples]:
    """Read fields of a CSV log.

    Read fields: column ``prefix.field`` (or ``field`` without a prefix); rows with an empty cell are not samples of
    that column.
    """
    frame = _read_csv_frame(path)
    out = {}
    for topic, fields in requests.items():
        lay = layouts.get(topic, {})
        tname = lay.get("time", "time_s")
        if tname not in frame.columns:
            msg = f"{path}: time column {tname!r} not found"
            raise SignalError(msg)
        t_all = frame[tname].to_numpy(dtype=np.float64) * _time_scale(lay.get("time_unit", "s"), path, topic)
        prefix = lay.get("prefix", "")
        for fld in fields:
            col = f"{prefix}.{fld}" if prefix else fld
            if col not in frame.columns:
                if (topic, fld) in optional:
                    continue
                msg = f"{path}: column {col!r} not found"
                raise SignalError(msg)
            s = frame[col]
            mask = s.notna().to_numpy()
            try:
                v = s[mask].to_numpy(dtype=np.float64)
            except (TypeError, ValueError):
                msg = f"{path}: column {col!r}: expected numbers"
                raise SignalError(msg) from None
            if (topic, fld) in optional and v.size == 0:
                continue
            out[(topic, fld)] = Samples(t_all[mask], v)
    return out


# ---------------------------------------------------------------------------------------------- MDF

def _open_mdf(path: Path) -> Any:
    from asammdf import MDF

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return MDF(str(path))
    except Exception as err:
        msg = f"{path}: not a readable MDF file: {type(err).__name__}: {err}"
        raise FormatError(msg) from None


def inspect_mdf(path: Path) -> dict[str, Any]:
    """Channel groups of an MDF4 file: channels with units, sample counts, rates and time spans."""
    mdf = _open_mdf(path)
    groups = []
    try:
        for gi, group in enumerate(mdf.groups):
            n = int(group.channel_group.cycles_nr)
            try:
                t = mdf.get_master(gi)
                span = float(t[-1] - t[0]) if len(t) > 1 else 0.0
            except Exception:
                span = 0.0
            chans = []
            for ci, ch in enumerate(group.channels):
                if ci == 0 and ch.name == "time":
                    continue
                unit = getattr(ch, "unit", "") or ""
                conv = getattr(ch, "conversion", None)
                if conv is not None and getattr(conv, "unit", None):
                    unit = conv.unit
                chans.append({"name": ch.name, "unit": unit})
            groups.append({"group": gi, "samples": n, "span_s": span,
                           "rate_hz": (n - 1) / span if span > 0 else None, "channels": chans})
    finally:
        mdf.close()
    return {"file": str(path), "format": "mdf", "version": str(mdf.version), "groups": groups, "warnings": []}


def read_mdf(path: Path, requests: dict[str, list[str]], layouts: dict[str, dict[str, Any]],
             optional: frozenset[tuple[str, str]] = frozenset()) -> dict[tuple[str, str], Samples]:
    """Read channels: topic = channel group index as a string ("" or "*": any group), field = channel name.

    Values are the physical values (asammdf applies the channel's conversion).
    """
    del layouts
    mdf = _open_mdf(path)
    out = {}
    try:
        for topic, fields in requests.items():
            group = None if topic in ("", "*") else int(topic) if topic.lstrip("/").isdigit() else None
            for fld in fields:
                if fld not in mdf.channels_db:
                    if (topic, fld) in optional:
                        continue
                    msg = f"{path}: channel {fld!r} not found"
                    raise SignalError(msg)
                try:
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")
                        sig = mdf.get(fld, group=group) if group is not None else mdf.get(fld)
                except Exception as err:
                    msg = f"{path}: channel {fld!r}: {type(err).__name__}: {err}"
                    raise SignalError(msg) from None
                v = _numeric_1d(sig.samples, f"{path}: channel {fld!r}", "a numeric scalar channel")
                out[(topic, fld)] = Samples(np.asarray(sig.timestamps, dtype=np.float64), v)
    finally:
        mdf.close()
    return out


def inspect_log(path: Path) -> dict[str, Any]:
    """List what a log holds (any supported format)."""
    fmt = detect_format(path)
    return {"mcap": inspect_mcap, "hdf5": inspect_hdf5, "csv": inspect_csv, "mdf": inspect_mdf}[fmt](Path(path))


def read_signals(path: Path, requests: dict[str, list[str]], layouts: dict[str, dict[str, Any]],
                 optional: frozenset[tuple[str, str]] = frozenset()) -> dict[tuple[str, str], Samples]:
    """Read the requested fields of a log (any supported format) with their times [s].

    A field in ``optional`` that the file does not have is left out instead of raising.
    """
    fmt = detect_format(path)
    reader = {"mcap": read_mcap, "hdf5": read_hdf5, "csv": read_csv, "mdf": read_mdf}[fmt]
    return reader(Path(path), requests, layouts, optional)
