"""HDF5 logs: groups of datasets with a time dataset per group."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import h5py
import numpy as np

from pipeline.errors import FormatError, SignalError
from pipeline.io.h5guard import open_checked
from pipeline.io.readers.base import Samples, integer_codes, time_scale


def _read(ds: Any, path: Path, name: str) -> np.ndarray:
    """A dataset's values.

    A chunk that fails its checksum (Fletcher32) or its filter (deflate, ...) is a FormatError naming the
    dataset, not data.
    """
    try:
        return np.asarray(ds[...])
    except OSError as err:
        msg = f"{path}: dataset {name!r} is damaged (a chunk failed its checksum or its filter): {err}"
        raise FormatError(msg) from None


def inspect_hdf5(path: Path) -> dict[str, Any]:
    """Datasets of an HDF5 file with shape, dtype, unit and, beside a time dataset, the rate."""
    groups: dict[str, dict[str, Any]] = {}
    try:
        with open_checked(path) as f:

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
                    t = _read(f[g.lstrip("/") + "/" + tname], path, f"{g}/{tname}").astype(np.float64)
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
        with open_checked(path) as f:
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
                if f[g][tname].dtype.kind not in "biuf":
                    msg = f"{path}: {topic}/{tname}: expected times, the dataset holds {f[g][tname].dtype}"
                    raise SignalError(msg)
                scale = time_scale(lay.get("time_unit", "ns"), path, topic)
                t = _read(f[g][tname], path, f"{topic}/{tname}").astype(np.float64) * scale
                for fld in fields:
                    if fld not in f[g]:
                        if (topic, fld) in optional:
                            continue
                        msg = f"{path}: group {topic!r}: dataset {fld!r} not found"
                        raise SignalError(msg)
                    ds = f[g][fld]
                    if ds.dtype.kind not in "biuf":
                        msg = f"{path}: {topic}/{fld}: expected numbers, the dataset holds {ds.dtype}"
                        raise SignalError(msg)
                    v = _read(ds, path, f"{topic}/{fld}")
                    if v.shape != t.shape:
                        msg = f"{path}: {topic}/{fld}: {v.shape[0] if v.ndim else 0} samples, time has {t.size}"
                        raise SignalError(msg)
                    out[(topic, fld)] = Samples(t, v.astype(np.float64), integer_codes(v.dtype))
    except OSError as err:
        msg = f"{path}: not a readable HDF5 file: {err}"
        raise FormatError(msg) from None
    return out


# ---------------------------------------------------------------------------------------------- CSV
