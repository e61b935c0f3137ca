"""What every log reader shares.

The format by its magic bytes, the samples a reader returns, field paths in decoded messages, and the checks
of numeric fields and time units.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import orjson

from pipeline.errors import SignalError

KNOWN_ENCODINGS = ("json", "protobuf", "cdr")
_LIST_ELEMENTS = 16        # arrays up to this length list every element in `inspect`


def json_loads(text: bytes) -> Any:
    """``json.loads(text)``, by orjson where it can (1.6 times the speed on the DAQ's blocks).

    orjson reads strict JSON only; what Python's reader also accepts (``NaN``, ``Infinity``, integers past
    64 bits, other encodings, as other tools' logs may hold) is read by Python's, to the same values, and
    text that is not JSON raises Python's ``json.JSONDecodeError`` (or ``UnicodeDecodeError``), whose
    message says where.
    """
    try:
        return orjson.loads(text)
    except orjson.JSONDecodeError:
        return json.loads(text)


class LogWarning(UserWarning):
    """A log could be read only in part (e.g. a truncated MCAP)."""


def is_number(v: Any) -> bool:
    """A number that is not a boolean."""
    return isinstance(v, int | float) and not isinstance(v, bool)


def children(obj: Any) -> Iterator[tuple[str, Any]]:
    """The (name, value) children of a decoded message: dict items, list elements or message attributes."""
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
    if is_number(obj):
        return [(prefix, 0)]
    if isinstance(obj, str | bytes | bytearray):
        return []
    if isinstance(obj, list | tuple) or (hasattr(obj, "__len__") and hasattr(obj, "__getitem__")
                                          and not isinstance(obj, dict) and not hasattr(obj, "DESCRIPTOR")):
        seq = list(obj)
        if seq and all(is_number(v) for v in seq):
            out.append((f"{prefix}[]", len(seq)))
            if len(seq) <= _LIST_ELEMENTS:
                out += [(f"{prefix}[{i}]", 0) for i in range(len(seq))]
            return out
        for i, v in enumerate(seq[:_LIST_ELEMENTS]):
            out += numeric_paths(v, f"{prefix}[{i}]")
        return out
    for name, v in children(obj):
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


@dataclass(frozen=True, eq=False)
class Samples:
    """Samples of one field with their times [s] (not yet uniform).

    ``codes``: the smallest and largest value of the integer type the source stored them in (an ADC's
    extreme codes), or None for floating-point data.
    """

    t: np.ndarray
    values: np.ndarray
    codes: tuple[float, float] | None = None


def numeric_1d(values: Any, where: str, expected: str) -> np.ndarray:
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


def time_scale(unit: str, path: Path, topic: str) -> float:
    """Seconds per unit of a time field (``ns``, ``us``, ``ms`` or ``s``)."""
    scales = {"ns": 1e-9, "us": 1e-6, "ms": 1e-3, "s": 1.0}
    if unit not in scales:
        msg = f"{path}: topic {topic!r}: time_unit must be one of ns, us, ms, s, got {unit!r}"
        raise SignalError(msg)
    return scales[unit]


def integer_codes(dtype: Any) -> tuple[float, float] | None:
    """The extreme codes of an integer data type (None for any other)."""
    dt = np.dtype(dtype)
    if dt.kind not in "iu" or dt.itemsize > 4:
        return None
    info = np.iinfo(dt)
    return float(info.min), float(info.max)


# --------------------------------------------------------------------------------------------- HDF5
