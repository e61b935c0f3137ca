"""NI TDMS logs (npTDMS): groups of channels, each on a waveform time base or beside a time channel.

A topic is a group (the topics table's ``group``, else the topic's name without its leading '/'), a field
a channel.  Times come from the topics table's ``time`` channel (with ``time_unit``) when it names one,
else from each channel's waveform properties: ``wf_start_offset`` [s] + k ``wf_increment`` [s], shifted by
the difference of its ``wf_start_time`` from the earliest one in the file, so that groups started at
different moments keep their relative timing.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from pipeline.errors import FormatError, SignalError
from pipeline.io.readers.base import Samples, numeric_1d, time_scale

_LEAD_IN = 28
_INCOMPLETE = 0xFFFFFFFFFFFFFFFF      # the next-segment offset of a segment its writer never closed


def verify_tdms(path: Path) -> None:
    """Every segment's lead-in checked against the file before npTDMS reads it.

    Each segment starts with ``TDSm``, a known version (4712 or 4713), a raw-data offset inside its
    segment and a next-segment offset inside the file (a last segment its writer never closed, or one cut
    short, is left to npTDMS, which reads what it holds).  A lead-in that fails is a damaged segment.

    Raises
    ------
    FormatError
        Naming the file and the segment's offset.
    """
    import os
    import struct

    size = os.stat(path).st_size
    with open(path, "rb") as fh:
        pos = 0
        while pos + _LEAD_IN <= size:
            fh.seek(pos)
            head = fh.read(_LEAD_IN)
            where = f"{path}: TDMS segment at offset {pos}"
            if head[:4] != b"TDSm":
                msg = f"{where}: no 'TDSm' tag (got {head[:4]!r}): a damaged segment"
                raise FormatError(msg)
            (toc,) = struct.unpack_from("<I", head, 4)
            order = ">" if toc & (1 << 6) else "<"
            version, nxt, raw = struct.unpack_from(f"{order}IQQ", head, 8)
            if version not in (4712, 4713):
                msg = f"{where}: unknown version {version} (expected 4712 or 4713): a damaged segment"
                raise FormatError(msg)
            if nxt == _INCOMPLETE:
                return
            if raw > nxt:
                msg = f"{where}: its raw data starts at {raw}, past its own end {nxt}: a damaged segment"
                raise FormatError(msg)
            if pos + _LEAD_IN + nxt > size:
                return                       # cut short: npTDMS reads what the file holds, with a warning
            pos += _LEAD_IN + nxt
        if 0 < size - pos:
            msg = f"{path}: {size - pos} bytes after the last TDMS segment (offset {pos}) are not a segment"
            raise FormatError(msg)


def _open(path: Path) -> Any:
    from nptdms import TdmsFile

    try:
        return TdmsFile.read(str(path))
    except Exception as err:  # npTDMS raises plain errors (ValueError, KeyError, struct.error) on damage
        msg = f"{path}: not a readable TDMS file: {type(err).__name__}: {err}"
        raise FormatError(msg) from None


def _start_times(f: Any) -> dict[str, float]:
    """Each channel's ``wf_start_time`` [s] after the earliest in the file (0 without one)."""
    starts = {}
    for g in f.groups():
        for c in g.channels():
            st = c.properties.get("wf_start_time")
            if st is not None:
                starts[c.path] = np.datetime64(st, "ns").astype(np.int64) * 1e-9
    t0 = min(starts.values(), default=0.0)
    return {k: v - t0 for k, v in starts.items()}


def _waveform_times(c: Any, start: float) -> np.ndarray | None:
    inc = c.properties.get("wf_increment")
    if inc is None or not float(inc) > 0:
        return None
    return start + float(c.properties.get("wf_start_offset", 0.0)) + np.arange(len(c)) * float(inc)


def inspect_tdms(path: Path) -> dict[str, Any]:
    """Groups and channels of a TDMS file: units (``unit_string``), samples, rates and spans."""
    f = _open(path)
    starts = _start_times(f)
    groups = []
    for g in f.groups():
        chans = []
        for c in g.channels():
            t = _waveform_times(c, starts.get(c.path, 0.0))
            span = float(t[-1] - t[0]) if t is not None and t.size > 1 else 0.0
            chans.append({"name": c.name, "unit": str(c.properties.get("unit_string", "")), "samples": len(c),
                          "rate_hz": 1.0 / float(c.properties["wf_increment"]) if t is not None else None,
                          "span_s": span, "dtype": str(c.dtype)})
        groups.append({"group": g.name, "channels": chans})
    return {"file": str(path), "format": "tdms", "groups": groups, "warnings": []}


def read_tdms(path: Path, requests: dict[str, list[str]], layouts: dict[str, dict[str, Any]],
              optional: frozenset[tuple[str, str]] = frozenset()) -> dict[tuple[str, str], Samples]:
    """Read fields: topic = group, field = channel; times from the ``time`` channel or the waveform."""
    f = _open(path)
    starts = _start_times(f)
    names = {g.name: g for g in f.groups()}
    out: dict[tuple[str, str], Samples] = {}
    for topic, fields in requests.items():
        lay = layouts.get(topic, {})
        gname = str(lay.get("group", topic.strip("/")))
        if gname not in names:
            if all((topic, x) in optional for x in fields):
                continue
            msg = f"{path}: topic {topic!r}: no group {gname!r} (groups: {', '.join(names)})"
            raise SignalError(msg)
        g = names[gname]
        chans = {c.name: c for c in g.channels()}
        t_shared = None
        if "time" in lay:
            if lay["time"] not in chans:
                msg = f"{path}: group {gname!r} has no time channel {lay['time']!r}"
                raise SignalError(msg)
            t_shared = numeric_1d(chans[lay["time"]][:], f"{path}: {gname}/{lay['time']}", "a time per sample") \
                * time_scale(lay.get("time_unit", "s"), path, topic)
        for fld in fields:
            if fld not in chans:
                if (topic, fld) in optional:
                    continue
                msg = f"{path}: group {gname!r}: no channel {fld!r}"
                raise SignalError(msg)
            c = chans[fld]
            v = numeric_1d(c[:], f"{path}: {gname}/{fld}", "a number per sample")
            t = t_shared if t_shared is not None else _waveform_times(c, starts.get(c.path, 0.0))
            if t is None:
                msg = (f"{path}: {gname}/{fld}: no time base (no wf_increment property, and the topics table "
                       "names no time channel)")
                raise SignalError(msg)
            if t.size != v.size:
                msg = f"{path}: {gname}/{fld}: {v.size} samples, its time base has {t.size}"
                raise SignalError(msg)
            out[(topic, fld)] = Samples(t, v)
    return out
