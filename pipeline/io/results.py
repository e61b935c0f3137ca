"""Writers of result files: JSON documents, CSV tables, figures (all atomic)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pipeline.io.atomic import atomic_path, write_text_atomic
from pipeline.io.tables import to_csv, to_json


def write_json(path: Path, doc: Any) -> Path:
    """JSON (NaN and infinities as null), atomically."""
    return write_text_atomic(path, to_json(doc))


def write_csv_rows(path: Path, rows: list[dict[str, Any]], columns: list[str]) -> Path:
    """CSV with a header, atomically."""
    return write_text_atomic(path, to_csv(rows, columns))


def read_csv_rows(path: Path) -> list[dict[str, str]]:
    """The rows of a CSV file with a header (values as text)."""
    import csv

    with Path(path).open(newline="") as f:
        return [dict(r) for r in csv.DictReader(f)]


def save_figure(fig: Any, path: Path) -> Path:
    """Save a matplotlib figure (format from the suffix), atomically and reproducibly, and close it."""
    import matplotlib

    path = Path(path)
    fmt = path.suffix.lstrip(".") or "png"
    # reproducible files: no creation date, fixed SVG element ids (the same figure gives the same bytes)
    meta = {"svg": {"Date": None}, "pdf": {"CreationDate": None}}.get(fmt)
    with atomic_path(path) as tmp, matplotlib.rc_context({"svg.hashsalt": "benchcal"}):
        fig.savefig(tmp, format=fmt, dpi=110, metadata=meta)
    return path


def write_arrays_h5(path: Path, arrays: dict[str, Any], attrs: dict[str, Any] | None = None) -> Path:
    """Named arrays (and string/number attributes) as one HDF5 file, atomically."""
    import h5py

    with atomic_path(path) as tmp, h5py.File(tmp, "w") as f:
        for k, v in (attrs or {}).items():
            f.attrs[k] = v
        for k, v in arrays.items():
            f.create_dataset(k, data=v)
    return Path(path)


def read_arrays_h5(path: Path, *, kind: str | None = None, datasets: bool = True, group: str = "/"
                   ) -> tuple[dict[str, Any], dict[str, Any]]:
    """Every dataset of an HDF5 file by its path, and the attributes of ``group``.

    Every dataset of an HDF5 file by its path (``a/b/c``) and the attributes of ``group`` (default the root);
    ``datasets=False``: the attributes only, without reading any array.

    Strings come back as ``str`` and numpy scalars as Python numbers.  With ``kind``, the root attribute
    ``benchcal_file`` must equal it.

    Raises
    ------
    FormatError
        The file is missing, unreadable, or not of ``kind``.
    """
    import h5py
    import numpy as np

    from pipeline.errors import FormatError
    from pipeline.io.h5guard import open_checked

    path = Path(path)
    arrays: dict[str, Any] = {}
    try:
        with open_checked(path) as f:
            if kind is not None and f.attrs.get("benchcal_file") != kind:
                msg = f"{path}: not a benchcal {kind} file"
                raise FormatError(msg)
            if group not in f:
                msg = f"{path}: no group {group!r}"
                raise FormatError(msg)
            attrs = {k: v.decode() if isinstance(v, bytes) else v.item() if isinstance(v, np.generic) else v
                     for k, v in f[group].attrs.items()}

            def visit(name: str, obj: Any) -> None:
                if isinstance(obj, h5py.Dataset):
                    data = obj.asstr()[...] if h5py.check_string_dtype(obj.dtype) else obj[...]
                    arrays[name] = data

            if datasets:
                f.visititems(visit)
    except OSError as err:
        msg = f"{path}: cannot read: {err}"
        raise FormatError(msg) from None
    return arrays, attrs


def read_h5_attrs(path: Path, *, kind: str | None = None, group: str = "/") -> dict[str, Any]:
    """The attributes of ``group`` of an HDF5 file (see :func:`read_arrays_h5`), without reading its arrays."""
    return read_arrays_h5(path, kind=kind, datasets=False, group=group)[1]
