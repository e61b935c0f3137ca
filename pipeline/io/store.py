"""The processed store: ``processed/NAME/`` and its HDF5 files (layout in ``docs/processed-format.md``)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from pipeline import __version__
from pipeline.errors import FormatError
from pipeline.io.atomic import atomic_path
from pipeline.io.h5guard import open_checked
from pipeline.io.results import read_h5_attrs
from pipeline.records import Channel, TestRecord


def write_test_record(path: Path, rec: TestRecord) -> Path:
    """Write an ingested test as HDF5 (atomically)."""
    with atomic_path(path) as tmp, h5py.File(tmp, "w", track_order=True) as f:
        f.attrs["benchcal_file"] = "test"
        f.attrs["tool_version"] = __version__
        f.attrs["test_id"] = rec.test_id
        f.attrs["kind"] = rec.kind
        f.attrs["fs_hz"] = rec.fs
        f.attrs["t0_s"] = rec.t0
        f.attrs["entry_json"] = json.dumps(rec.entry, sort_keys=True)
        g = f.create_group("signals", track_order=True)
        for name, ch in rec.signals.items():
            ds = g.create_dataset(name, data=ch.values)
            ds.attrs["unit"] = ch.unit
            ds.attrs["method"] = ch.method
        p = f.create_group("provenance")
        for k, v in rec.provenance.items():
            p.attrs[k] = v if isinstance(v, str | int | float) else json.dumps(v, sort_keys=True)
    return Path(path)


def read_test_record(path: Path) -> TestRecord:
    """Read an ingested test written by :func:`write_test_record`."""
    try:
        with open_checked(path) as f:
            if f.attrs.get("benchcal_file") != "test":
                msg = f"{path}: not a benchcal processed test file"
                raise FormatError(msg)
            fs = float(f.attrs["fs_hz"])
            t0 = float(f.attrs["t0_s"])
            signals = {name: Channel(name, t0, fs, ds[...], str(ds.attrs["unit"]), str(ds.attrs["method"]))
                       for name, ds in f["signals"].items()}
            return TestRecord(test_id=str(f.attrs["test_id"]), kind=str(f.attrs["kind"]),
                              entry=json.loads(f.attrs["entry_json"]), fs=fs, t0=t0, signals=signals,
                              provenance=_provenance(f))
    except (OSError, KeyError, ValueError, TypeError) as err:
        if isinstance(err, FormatError):
            raise
        msg = f"{path}: cannot read the processed test: {type(err).__name__}: {err}"
        raise FormatError(msg) from None


def _provenance(f: h5py.File) -> dict[str, Any]:
    return {k: (v.item() if isinstance(v, np.generic) else v) for k, v in f["provenance"].attrs.items()}


def read_test_provenance(path: Path) -> dict[str, Any]:
    """Only the provenance of an ingested test (source file, its SHA-256, settings), without its signals."""
    return read_h5_attrs(path, kind="test", group="provenance")


def read_test_entry(path: Path) -> dict[str, Any]:
    """Only the manifest entry of an ingested test (without loading its signals)."""
    attrs = read_h5_attrs(path, kind="test")
    if "entry_json" not in attrs:
        msg = f"{path}: cannot read the processed test: no entry_json attribute"
        raise FormatError(msg)
    return json.loads(attrs["entry_json"])
