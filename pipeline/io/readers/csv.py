"""CSV logs: one time column and a column per field, empty where a field has no sample."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from pipeline.errors import FormatError, SignalError
from pipeline.io.readers.base import Samples, time_scale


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
        t_all = frame[tname].to_numpy(dtype=np.float64) * time_scale(lay.get("time_unit", "s"), path, topic)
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
