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


def save_figure(fig: Any, path: Path) -> Path:
    """Save a matplotlib figure (format from the suffix), atomically, and close it."""
    import matplotlib.pyplot as plt  # noqa: PLC0415

    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=path.suffix.lstrip(".") or "png", dpi=110)
    plt.close(fig)
    return path


def write_arrays_h5(path: Path, arrays: dict[str, Any], attrs: dict[str, Any] | None = None) -> Path:
    """Named arrays (and string/number attributes) as one HDF5 file, atomically."""
    import h5py  # noqa: PLC0415

    with atomic_path(path) as tmp, h5py.File(tmp, "w") as f:
        for k, v in (attrs or {}).items():
            f.attrs[k] = v
        for k, v in arrays.items():
            f.create_dataset(k, data=v)
    return Path(path)
