"""ASAM MDF4 logs (asammdf): channel groups, each on its own time base."""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.errors import FormatError, SignalError
from pipeline.io.readers.base import Samples, numeric_1d


def verify_mdf(path: Path) -> None:
    """Every compressed (``##DZ``) block's declared size checked before asammdf inflates it.

    A DZ block declares the length of the data it inflates to; one over the memory limit, or over the
    compression ratio limit of its stored length (:class:`pipeline.io.guard.Limits`), is refused before
    anything is inflated.  Blocks are found by their ``##DZ`` id with a consistent block length.

    Raises
    ------
    FormatError
        Naming the file and the block's offset.
    """
    import struct

    from pipeline.io.guard import Limits, mapped

    limits = Limits.from_env()
    with mapped(path) as buf:
        at = -1 if buf is None else buf.find(b"##DZ")
        while at >= 0:
            if at + 48 <= len(buf):
                length, links = struct.unpack_from("<QQ", buf, at + 8)
                org, stored = struct.unpack_from("<QQ", buf, at + 32)
                if links == 0 and length == 48 + stored:
                    limits.check_block(f"{path}: MDF DZ block at offset {at}", int(org), int(stored))
            at = buf.find(b"##DZ", at + 4)


def _open_mdf(path: Path) -> Any:
    """The file opened by asammdf, or a FormatError naming it.

    A damaged file can leave asammdf's half-built object raising in its destructor ("Exception ignored
    in MDF4.__del__"); that object is collected here, with the interpreter's unraisable hook silenced,
    so that the one error line is all the user sees.
    """
    import gc
    import sys

    from asammdf import MDF

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return MDF(str(path))
    except Exception as err:
        msg = f"{path}: not a readable MDF file: {type(err).__name__}: {err}"
    hook = sys.unraisablehook
    sys.unraisablehook = lambda unraisable: None
    try:
        gc.collect()
    finally:
        sys.unraisablehook = hook
    raise FormatError(msg)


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
    from pipeline.io.guard import Limits

    mdf = _open_mdf(path)
    out = {}
    try:
        limits, stored = Limits.from_env(), Path(path).stat().st_size
        for gi, group in enumerate(mdf.groups):          # the records a group declares lie in this file
            cg = group.channel_group
            record = int(getattr(cg, "samples_byte_nr", 0)) + int(getattr(cg, "invalidation_bytes_nr", 0))
            limits.check_block(f"{path}: MDF channel group {gi} ({int(cg.cycles_nr)} cycles of {record} bytes)",
                               int(cg.cycles_nr) * record, stored)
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
                v = numeric_1d(sig.samples, f"{path}: channel {fld!r}", "a numeric scalar channel")
                out[(topic, fld)] = Samples(np.asarray(sig.timestamps, dtype=np.float64), v)
    finally:
        mdf.close()
    return out


def start_mdf(path: Path) -> float | None:
    """The measurement's start [s since 1970] from the file's header block (``##HD`` ``start_time_ns``).

    Read from the block itself (its offset 64, after its links), not through asammdf, so that it costs a
    few hundred bytes.  The header says whether the time is UTC or local (``time_flags``); a local time
    is taken as it is, which moves the date by a day at most.  None where the block is not there.
    """
    import struct

    with open(path, "rb") as fh:
        head = fh.read(64 + 24)
        if len(head) < 88 or head[64:68] != b"##HD":
            return None
        (links,) = struct.unpack_from("<Q", head, 64 + 16)
        if links > 64:
            return None
        fh.seek(64 + 24 + 8 * links)
        data = fh.read(8)
    if len(data) < 8:
        return None
    (start_ns,) = struct.unpack("<Q", data)
    return start_ns / 1e9
