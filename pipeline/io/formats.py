"""The raw log formats, each declared once: its name, how a file of it is recognised, its reader and writer.

This table is the one place a log format is added (``docs/architecture.md``, "Adding a log format").
:func:`detect_format`, :mod:`pipeline.io.logs` (inspect, verify, read), ``benchcal inspect`` (its help and its
listing), ``benchcal synth --format`` and :func:`pipeline.io.rawlog.write_test` all read it, and
``tests/test_formats.py`` checks that it and the docs agree.

The functions are named as ``"module:function"`` and imported when a file of that format is first met, so
that ``benchcal --help`` loads no log library.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipeline.errors import FormatError

MCAP_MAGIC = b"\x89MCAP0\r\n"
HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"
MDF_MAGIC = b"MDF     "
TDMS_MAGIC = b"TDSm"


@dataclass(frozen=True)
class LogFormat:
    """One raw log format.

    Attributes
    ----------
    name : str
        The ``--format`` value, and the ``format`` of ``inspect``'s listing.
    title : str
        The format as messages and docs name it.
    suffix : str
        The extension of the files ``synth`` writes (and, without ``magic``, the one a file is recognised by).
    magic : bytes or None
        The first bytes of every file of the format; None: recognised by ``suffix`` alone.
    read, inspect : str
        ``"module:function"``: ``read(path, requests, layouts, optional) -> {(topic, field): Samples}`` and
        ``inspect(path) -> dict`` (what the file holds, for a channel map).
    printer : str
        ``"module:function"``: ``printer(info) -> list[str]``, the text lines of ``inspect``'s listing.
    verify : str or None
        ``"module:function"``: ``verify(path) -> None``, raising FormatError when the file is damaged (CRCs,
        declared sizes), before it is read; None where the reader checks as it opens.
    writer : str or None
        ``"module:function"``: ``writer(path, test, **options) -> Path``, where ``synth`` writes the format.
    options : tuple of str
        The writer's keyword options that ``synth`` passes on (``encoding`` for MCAP).
    start : str or None
        ``"module:function"``: ``start(path) -> float | None``, when the recording started [s since 1970] as
        the file itself records it (an index's campaign date where the manifest has none); None where the
        format records no start.
    """

    name: str
    title: str
    suffix: str
    magic: bytes | None
    read: str
    inspect: str
    printer: str
    verify: str | None = None
    writer: str | None = None
    options: tuple[str, ...] = ()
    start: str | None = None

    def function(self, role: str) -> Any:
        """The function of ``role`` (``read``, ``inspect``, ``printer``, ``verify``, ``writer``, ``start``), or None."""
        ref = getattr(self, role)
        if ref is None:
            return None
        module, name = ref.split(":")
        return getattr(importlib.import_module(module), name)


_R = "pipeline.io.readers"
_P = "pipeline.io.inspect_text"
_W = "pipeline.io.rawlog"

#: Every format, in the order a file's first bytes are tried (those without magic last).
FORMATS: tuple[LogFormat, ...] = (
    LogFormat("mcap", "MCAP", ".mcap", MCAP_MAGIC, f"{_R}.mcap:read_mcap", f"{_R}.mcap:inspect_mcap",
              f"{_P}:mcap_lines", verify=f"{_R}.mcap:verify_mcap", writer=f"{_W}:write_mcap", options=("encoding",),
              start=f"{_R}.mcap:start_mcap"),
    LogFormat("hdf5", "HDF5", ".h5", HDF5_MAGIC, f"{_R}.hdf5:read_hdf5", f"{_R}.hdf5:inspect_hdf5",
              f"{_P}:hdf5_lines", writer=f"{_W}:write_hdf5"),
    LogFormat("mdf", "MDF4", ".mf4", MDF_MAGIC, f"{_R}.mdf:read_mdf", f"{_R}.mdf:inspect_mdf",
              f"{_P}:mdf_lines", verify=f"{_R}.mdf:verify_mdf", start=f"{_R}.mdf:start_mdf"),
    LogFormat("tdms", "TDMS", ".tdms", TDMS_MAGIC, f"{_R}.tdms:read_tdms", f"{_R}.tdms:inspect_tdms",
              f"{_P}:tdms_lines", verify=f"{_R}.tdms:verify_tdms", writer=f"{_W}:write_tdms"),
    LogFormat("csv", "CSV", ".csv", None, f"{_R}.csv:read_csv", f"{_R}.csv:inspect_csv",
              f"{_P}:csv_lines", writer=f"{_W}:write_csv"),
)

BY_NAME: dict[str, LogFormat] = {f.name: f for f in FORMATS}

#: The formats ``synth`` writes, in the table's order.
WRITABLE: tuple[str, ...] = tuple(f.name for f in FORMATS if f.writer is not None)


def titles(formats: tuple[LogFormat, ...] = FORMATS) -> str:
    """The formats' titles as a sentence lists them: "MCAP, HDF5, MDF4, TDMS or CSV"."""
    names = [f.title for f in formats]
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " or " + names[-1]


def log_format(name: str) -> LogFormat:
    """The format called ``name``; FormatError naming the known ones otherwise."""
    if name not in BY_NAME:
        msg = f"format: expected one of {', '.join(BY_NAME)}, got {name!r}"
        raise FormatError(msg)
    return BY_NAME[name]


def detect_format(path: Path) -> str:
    """The name of a log's format, from the file's first bytes (from its extension where a format has no magic).

    Raises
    ------
    FormatError
        If the file is missing, not a regular file (a FIFO, a device: refused before it is opened), empty or
        of no known format.
    """
    from pipeline.io.guard import regular_file

    p = regular_file(Path(path))
    longest = max(len(f.magic or b"") for f in FORMATS)
    try:
        with open(p, "rb") as fh:
            head = fh.read(longest)
    except OSError as err:        # missing or unreadable: said by regular_file, unless it changed since
        msg = f"{p}: cannot read: {err.strerror or err}"
        raise FormatError(msg) from None
    for f in FORMATS:
        if f.magic is not None and head.startswith(f.magic):
            return f.name
    for f in FORMATS:
        if f.magic is None and p.suffix.lower() == f.suffix:
            return f.name
    if not head:
        msg = f"{p}: empty file"
        raise FormatError(msg)
    by_suffix = [f"{f.suffix}" for f in FORMATS if f.magic is None]
    msg = (f"{p}: unknown format (not {titles(tuple(f for f in FORMATS if f.magic))} by its first bytes, nor "
           f"{' or '.join(by_suffix)} by its name; first bytes {head!r})")
    raise FormatError(msg)
