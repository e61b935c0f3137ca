"""CSV logs: one time column and a column per field, empty where a field has no sample."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.errors import FormatError, SignalError
from pipeline.io.readers.base import Samples, time_scale


def _ragged_row(data: np.ndarray) -> tuple[int, int, int] | None:
    """The first row whose field count differs from the header's: (row number, its fields, the header's)."""
    if data.size == 0:
        return None
    ends = np.flatnonzero(data == ord("\n"))
    if ends.size == 0 or ends[-1] != data.size - 1:
        ends = np.append(ends, data.size)
    commas = np.flatnonzero(data == ord(","))
    starts = np.concatenate([[0], ends[:-1] + 1])
    per_line = np.searchsorted(commas, ends) - np.searchsorted(commas, starts)
    blank = (ends - starts) <= np.where(data[np.maximum(ends - 1, 0)] == ord("\r"), 1, 0)
    bad = np.flatnonzero((per_line != per_line[0]) & ~blank)
    return (int(bad[0]) + 1, int(per_line[bad[0]]) + 1, int(per_line[0]) + 1) if bad.size else None


#: The bytes a body of plain decimal numbers is made of (digits, signs, point, exponent, separators).
_PLAIN = np.zeros(256, dtype=bool)
_PLAIN[np.frombuffer(b"0123456789+-.eE,\r\n ", dtype=np.uint8)] = True


def _read_csv_frame(path: Path) -> Any:
    """The file's cells, an empty cell missing (no sample there), its rows checked for their length.

    A body of plain decimal numbers is parsed as float64 by pandas' C parser (an empty cell is NaN: nothing
    else can be), some thirty times faster than cells read as text; anything else (a word, ``nan``, a number
    too large for a double) is read as text, so that :func:`_numbers` can name the cell that is wrong.
    """
    import os

    import pandas as pd

    from pipeline.io.guard import Limits

    limits = Limits.from_env()         # a CSV is read whole, and its table takes some 3 times its text
    if 3 * os.stat(path).st_size > limits.memory_bytes:
        msg = (f"{path}: {os.stat(path).st_size:,} bytes of CSV need more than the memory limit of "
               f"{limits.memory_bytes:,.0f} bytes (BENCHCAL_MEMORY_LIMIT_GB); log such a test as MCAP, HDF5 or MDF4")
        raise FormatError(msg)
    try:
        raw = path.read_bytes()
    except OSError as err:
        msg = f"{path}: cannot read: {err.strerror or err}"
        raise FormatError(msg) from None
    data = np.frombuffer(raw, dtype=np.uint8)
    ragged = _ragged_row(data)
    if ragged is not None:
        row, n, header = ragged
        msg = f"{path}: line {row} has {n} fields, the header has {header}"
        raise FormatError(msg)
    body = raw.find(b"\n") + 1
    if body and _PLAIN[data[body:]].all():
        try:
            frame = pd.read_csv(io.BytesIO(raw), dtype=np.float64, keep_default_na=False, na_values=[""])
        except (ValueError, pd.errors.ParserError):
            frame = None
        if frame is not None and not np.isinf(frame.to_numpy()).any():
            return frame
    try:
        return pd.read_csv(io.BytesIO(raw), low_memory=False, dtype=str, keep_default_na=False, na_values=[""])
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as err:
        msg = f"{path}: not a readable CSV file: {err}"
        raise FormatError(msg) from None


def _numbers(path: Path, frame: Any, col: str, mask: Any) -> np.ndarray:
    """The column's non-empty cells as numbers; a cell that is not a finite number is an error naming its line."""
    import pandas as pd

    cells = frame[col][mask]
    if cells.dtype == np.float64:                  # the fast path: plain numbers, all finite
        return cells.to_numpy()
    v = pd.to_numeric(cells, errors="coerce").to_numpy(dtype=np.float64)
    bad = ~np.isfinite(v)
    if bad.any():
        k = int(np.argmax(bad))
        msg = (f"{path}: column {col!r}, line {int(cells.index[k]) + 2}: {cells.iloc[k]!r} is not a finite number "
               f"({int(bad.sum())} such cells)")
        raise SignalError(msg)
    return v


def inspect_csv(path: Path) -> dict[str, Any]:
    """Columns of a CSV file with their sample counts (non-empty cells) and, given a time column, rates."""
    frame = _read_csv_frame(path)
    tcol = next((c for c in ("time_s", "time", "t", "Time") if c in frame.columns), None)
    cols = []
    for c in frame.columns:
        s = frame[c]
        n = int(s.notna().sum())
        import pandas as pd

        numeric = bool(pd.to_numeric(s.dropna(), errors="coerce").notna().all())
        entry: dict[str, Any] = {"name": c, "samples": n, "numeric": numeric}
        if tcol and c != tcol and n > 1:
            t = pd.to_numeric(frame[tcol][s.notna()], errors="coerce").to_numpy(dtype=float)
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
        t_all = np.full(len(frame), np.nan)
        has_t = frame[tname].notna().to_numpy()
        t_all[has_t] = _numbers(path, frame, tname, has_t) * time_scale(lay.get("time_unit", "s"), path, topic)
        prefix = lay.get("prefix", "")
        for fld in fields:
            col = f"{prefix}.{fld}" if prefix else fld
            if col not in frame.columns:
                if (topic, fld) in optional:
                    continue
                msg = f"{path}: column {col!r} not found"
                raise SignalError(msg)
            mask = frame[col].notna().to_numpy()
            if np.any(mask & ~has_t):
                k = int(np.argmax(mask & ~has_t))
                msg = f"{path}: column {col!r}, line {k + 2}: a sample without a time ({tname!r} is empty)"
                raise SignalError(msg)
            v = _numbers(path, frame, col, mask)
            if (topic, fld) in optional and v.size == 0:
                continue
            out[(topic, fld)] = Samples(t_all[mask], v)
    return out


# ---------------------------------------------------------------------------------------------- MDF
