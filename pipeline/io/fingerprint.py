"""Content hashes of files, the runner's state file, and the campaign lock.

Content hashes of files (with a cache keyed by size and modification time), the runner's state file, and the campaign
lock.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from pipeline.errors import ConfigError
from pipeline.io.atomic import write_text_atomic

_CHUNK = 1 << 20


def sha256_file(path: Path) -> str:
    """SHA-256 of a file's content (hex)."""
    h = hashlib.sha256()
    with Path(path).open("rb") as f:
        while chunk := f.read(_CHUNK):
            h.update(chunk)
    return h.hexdigest()


class HashCache:
    """SHA-256 of files, reused while a file's size and modification time [ns] are unchanged."""

    def __init__(self, entries: dict[str, list[Any]] | None = None) -> None:
        self.entries: dict[str, list[Any]] = dict(entries or {})

    def sha256(self, path: Path) -> str:
        """The content hash of ``path`` (computed only when the file changed)."""
        st = Path(path).stat()
        key = str(Path(path).resolve())
        hit = self.entries.get(key)
        if hit and hit[0] == st.st_size and hit[1] == st.st_mtime_ns:
            return str(hit[2])
        digest = sha256_file(path)
        self.entries[key] = [st.st_size, st.st_mtime_ns, digest]
        return digest


def read_state(path: Path) -> dict[str, Any]:
    """The runner's state file (``{}`` if there is none, or if it is unreadable: then everything reruns)."""
    try:
        return json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError):
        return {}


def write_state(path: Path, state: dict[str, Any]) -> None:
    """Write the runner's state file atomically."""
    write_text_atomic(path, json.dumps(state, indent=1, sort_keys=True) + "\n")


@contextlib.contextmanager
def campaign_lock(path: Path, what: str) -> Iterator[None]:
    """Hold an exclusive lock on ``path`` for the duration.

    Hold an exclusive lock on ``path`` (created if need be) for the duration; released when the process ends, however
    it ends.

    Raises
    ------
    ConfigError
        Another process holds the lock.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "?"
            msg = f"{what}: another benchcal run holds {path} (pid {holder}); wait for it or stop it"
            raise ConfigError(msg) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield
    finally:
        os.close(fd)


def remove_stale_temporaries(folder: Path) -> list[Path]:
    """Delete the temporary files an interrupted atomic write left under ``folder``.

    Delete the temporary files (``.NAME.<random>.tmp``, from ``atomic_path``) an interrupted atomic write left under
    ``folder``.
    """
    out = []
    if Path(folder).is_dir():
        for p in Path(folder).rglob(".*.tmp"):
            if p.is_file():
                p.unlink(missing_ok=True)
                out.append(p)
    return out


def files_under(folder: Path, pattern: str = "*") -> list[Path]:
    """Regular, non-hidden files under ``folder`` matching ``pattern`` (recursive), sorted."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    return sorted(p for p in folder.rglob(pattern)
                  if p.is_file() and not any(part.startswith(".") for part in p.relative_to(folder).parts))


def require_dir(path: Path, what: str) -> Path:
    """``path`` if it is a folder, else a one-line error."""
    if not Path(path).is_dir():
        msg = f"{path}: {what} does not exist"
        raise ConfigError(msg)
    return Path(path)
