"""Raw logs of every format of :mod:`pipeline.io.formats`: inspected, verified and read.

Two entry points: :func:`inspect_log` lists what a file holds (for writing a channel map), and
:func:`read_signals` pulls the requested ``(topic, field)`` samples with their times.  Each format's functions
are named in its entry of :data:`pipeline.io.formats.FORMATS` (imported when a file of that format is read); a
reader never knows what the signals mean (:mod:`pipeline.signals.ingest` does).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pipeline.errors import FormatError
from pipeline.io.formats import detect_format, log_format
from pipeline.io.readers.base import LogWarning, Samples

__all__ = ["LogWarning", "Samples", "detect_format", "inspect_log", "read_signals"]


def verify_log(path: Path, fmt: str) -> None:
    """Check a log's integrity and declarations before it is read (the format's ``verify``, if it has one).

    MCAP: chunk and data-section CRCs, chunk sizes and compression ratios, chunk indexes; TDMS: every
    segment's lead-in against the file; MDF4: every compressed (DZ) block's declared size and ratio.  HDF5
    files are audited as they are opened (:mod:`pipeline.io.h5guard`).

    Raises
    ------
    FormatError
        The file is damaged or declares more than the limits allow (one line naming the file and where).
    """
    check = log_format(fmt).function("verify")
    if check is not None:
        check(Path(path))


def inspect_log(path: Path) -> dict[str, Any]:
    """List what a log holds (any supported format); a damaged file is refused, not listed as whole."""
    fmt = detect_format(path)
    verify_log(path, fmt)
    return dict(log_format(fmt).function("inspect")(Path(path)))


#: The earliest start a log's own clock can give as a date [s since 1970]: 2000-01-01 UTC.  Before it, the
#: clock counts from the logger's power-up or the test's start (as ``synth`` writes by default), not the date.
DATED_AFTER_S = 946_684_800.0


def log_start_time(path: Path) -> float | None:
    """When a log's recording started [s since 1970, UTC], as the file records it; None where it does not.

    MCAP: the statistics' first log time; MDF4: the header's start time.  A time before 2000 is a clock that
    counts from power-up, not a date, and gives None; so does one after 2100 (a damaged header).  A file that
    cannot be read gives None too: its test fails on its own when it is read.
    """
    try:
        start = log_format(detect_format(path)).function("start")
    except FormatError:
        return None
    if start is None:
        return None
    try:
        t = start(Path(path))
    except (OSError, ValueError, FormatError):
        return None
    # a clock past the year 2100 is a damaged or a hostile header, not a date
    return t if t is not None and DATED_AFTER_S <= t < 4_102_444_800.0 else None


def read_signals(path: Path, requests: dict[str, list[str]], layouts: dict[str, dict[str, Any]],
                 optional: frozenset[tuple[str, str]] = frozenset()) -> dict[tuple[str, str], Samples]:
    """Read the requested fields of a log (any supported format) with their times [s].

    A field in ``optional`` that the file does not have is left out instead of raising.
    """
    fmt = detect_format(path)
    verify_log(path, fmt)
    out: dict[tuple[str, str], Samples] = log_format(fmt).function("read")(Path(path), requests, layouts, optional)
    return out
