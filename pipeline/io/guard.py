"""What a file must be before benchcal reads it, what a name must be before it becomes a path, and the limits.

A lab runs benchcal on logs that customers and other labs send, so every file a command is given or a
manifest or plan names is input from a stranger:

- :func:`regular_file` refuses what is not a regular file (a FIFO would block the read forever, ``/dev/zero``
  never ends, a socket cannot be read) from :func:`os.stat`, before anything opens it;
- :func:`confined` refuses a path that resolves outside its root (``..``, an absolute path, a symlink out),
  unless the user asked to follow symlinks (``benchcal --follow-symlinks``, or ``BENCHCAL_FOLLOW_SYMLINKS=1``;
  ``..`` and absolute names stay refused whatever the flag);
- :func:`check_name` holds every name that becomes part of a path (test ids, campaign names, preset and
  output names) to one rule, :data:`IDENTIFIER`;
- :func:`inside` checks that a path the tool is about to write lies inside its output folder;
- :class:`Limits` holds the resource limits every reader checks a file's declarations against before it
  allocates (a compressed chunk's size and ratio, a dataset's length against the file's size, a planned
  test's samples against the memory budget), each configurable by an environment variable.

Everything here raises :class:`~pipeline.errors.ConfigError` or :class:`~pipeline.errors.FormatError` with one
line naming the file or key and what was expected.
"""

from __future__ import annotations

import contextlib
import math
import os
import re
import stat
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipeline.errors import ConfigError, FormatError

#: One rule for every name that becomes part of a path: a letter or digit, then letters, digits, '_', '.'
#: or '-', 64 characters at most (no separator, no '..', no hidden file, nothing a shell or a file system
#: reads specially).
IDENTIFIER = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
IDENTIFIER_RULE = "a letter or digit, then letters, digits, '_', '.' or '-', at most 64 characters"

FOLLOW_SYMLINKS_ENV = "BENCHCAL_FOLLOW_SYMLINKS"


def check_name(name: object, what: str) -> str:
    """``name`` if it follows :data:`IDENTIFIER` (and is not made of dots), else a ConfigError naming ``what``."""
    if not isinstance(name, str) or not IDENTIFIER.match(name) or ".." in name:
        shown = repr(name)[:80]
        msg = f"{what}: {shown} is not a valid name ({IDENTIFIER_RULE}, no '..')"
        raise ConfigError(msg)
    return name


def follow_symlinks() -> bool:
    """Whether the user allowed symlinks that resolve outside their campaign (``--follow-symlinks``)."""
    return os.environ.get(FOLLOW_SYMLINKS_ENV, "") not in ("", "0", "false", "no")


def set_follow_symlinks(on: bool) -> None:
    """Allow (or not) symlinks out of a campaign for this process and the processes it starts."""
    if on:
        os.environ[FOLLOW_SYMLINKS_ENV] = "1"
    else:
        os.environ.pop(FOLLOW_SYMLINKS_ENV, None)


def _kind(mode: int) -> str:
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISCHR(mode):
        return "a character device"
    if stat.S_ISBLK(mode):
        return "a block device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    if stat.S_ISDIR(mode):
        return "a folder"
    return "not a regular file"


def regular_file(path: Path, what: str = "") -> Path:
    """``path`` if it is a regular file (symlinks followed), checked by :func:`os.stat` before any open.

    Raises
    ------
    FormatError
        The file is missing, or is a FIFO, a device, a socket or a folder (``what`` names its role).
    """
    p = Path(path)
    label = f"{what} {p}" if what else str(p)
    try:
        st = os.stat(p)
    except FileNotFoundError:
        msg = f"{label}: no such file"
        raise FormatError(msg) from None
    except OSError as err:
        msg = f"{label}: cannot read: {err.strerror or err}"
        raise FormatError(msg) from None
    if not stat.S_ISREG(st.st_mode):
        msg = f"{label}: is {_kind(st.st_mode)}, not a regular file; refused before reading"
        raise FormatError(msg)
    return p


def _through_symlink(root: Path, path: Path) -> bool:
    """Whether any component of ``path`` below ``root`` is a symlink."""
    cur = root
    try:
        rel = path.relative_to(root)
    except ValueError:
        return True
    for part in rel.parts:
        cur = cur / part
        if cur.is_symlink():
            return True
    return False


def confined(root: Path, name: str | Path, what: str) -> Path:
    """``root/name`` resolved, refused if it lies outside ``root``.

    ``..`` or an absolute name is always refused; a symlink (the file or a folder on its way) that resolves
    outside ``root`` is refused unless :func:`follow_symlinks`.

    Raises
    ------
    ConfigError
        ``name`` leads outside ``root``.
    """
    root = Path(root)
    raw = Path(name)
    if raw.is_absolute() or ".." in raw.parts:
        msg = f"{what} {str(name)!r} lies outside the campaign folder {root}"
        raise ConfigError(msg)
    resolved = (root / raw).resolve()
    top = root.resolve()
    if resolved != top and top not in resolved.parents:
        if not (follow_symlinks() and _through_symlink(root, root / raw)):
            msg = (f"{what} {str(name)!r} is a symlink that resolves outside {root} (to {resolved}); "
                   "pass --follow-symlinks to allow it")
            raise ConfigError(msg)
    return resolved


def folder_not_escaping(folder: Path, what: str) -> Path:
    """Refuse a campaign folder that is a symlink, unless :func:`follow_symlinks`.

    Its files would be read from wherever it points.
    """
    p = Path(folder)
    if p.is_symlink() and not follow_symlinks():
        msg = f"{what} {p} is a symlink (to {p.resolve()}); pass --follow-symlinks to allow it"
        raise ConfigError(msg)
    return p


def inside(folder: Path, path: Path) -> Path:
    """``path`` if it resolves inside ``folder`` (what the tool writes stays in its output folder)."""
    top = Path(folder).resolve()
    target = Path(path).resolve()
    if target != top and top not in target.parents:
        msg = f"{path}: would be written outside its output folder {folder}; refused"
        raise ConfigError(msg)
    return Path(path)


@contextlib.contextmanager
def mapped(path: Path) -> Iterator[Any]:
    """The file's bytes, memory-mapped read-only (None for an empty file), closed on exit."""
    import mmap

    with open(path, "rb") as fh:
        try:
            buf = mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ)
        except (ValueError, OSError):     # an empty file cannot be mapped
            yield None
            return
        try:
            yield buf
        finally:
            buf.close()


# ---------------------------------------------------------------------------------------------- limits
def _env_float(name: str, default: float) -> float:
    raw = os.environ.get(name)
    if raw is None or raw == "":
        return default
    try:
        v = float(raw)
    except ValueError:
        v = math.nan
    if not (math.isfinite(v) and v > 0):
        msg = f"environment variable {name}: expected a finite number > 0, got {raw!r}"
        raise ConfigError(msg)
    return v


@dataclass(frozen=True)
class Limits:
    """What a file may declare before the tool allocates for it.

    Attributes
    ----------
    memory_bytes : float
        Largest array (or decompressed block) one declaration may make the tool allocate [bytes]
        (``BENCHCAL_MEMORY_LIMIT_GB``, default 4 GB).
    compression_ratio : float
        Largest ratio of a block's declared uncompressed size to its stored size
        (``BENCHCAL_MAX_COMPRESSION_RATIO``, default 1000; real logs compress 2-50x, a bomb 1000x or more).
    """

    memory_bytes: float = 4e9
    compression_ratio: float = 1000.0

    @classmethod
    def from_env(cls) -> Limits:
        """The limits in force: the defaults, or what the environment sets."""
        return cls(_env_float("BENCHCAL_MEMORY_LIMIT_GB", 4.0) * 1e9,
                   _env_float("BENCHCAL_MAX_COMPRESSION_RATIO", 1000.0))

    def check_block(self, where: str, declared: int, stored: int) -> None:
        """Refuse a compressed block whose declared size exceeds the budget or the ratio to its stored size."""
        if declared > self.memory_bytes:
            msg = (f"{where}: declares {declared:,} bytes uncompressed, more than the memory limit of "
                   f"{self.memory_bytes:,.0f} (BENCHCAL_MEMORY_LIMIT_GB)")
            raise FormatError(msg)
        if declared > max(stored, 1) * self.compression_ratio and declared > 1 << 20:
            msg = (f"{where}: declares {declared:,} bytes from {stored:,} stored, a ratio of "
                   f"{declared / max(stored, 1):,.0f} over the limit of {self.compression_ratio:g} "
                   "(BENCHCAL_MAX_COMPRESSION_RATIO): a decompression bomb or a damaged header")
            raise FormatError(msg)

    def check_alloc(self, where: str, declared: float) -> None:
        """Refuse a declaration that would make the tool allocate more than the budget [bytes]."""
        if not declared <= self.memory_bytes:
            msg = (f"{where}: needs about {declared:,.0f} bytes, more than the memory limit of "
                   f"{self.memory_bytes:,.0f} (BENCHCAL_MEMORY_LIMIT_GB)")
            raise ConfigError(msg)
