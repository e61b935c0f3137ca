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


def read_state(path: Path) -> tuple[dict[str, Any], str | None]:
    """The runner's state file, and a warning where it could not be used.

    ``{}`` if there is none (no warning), or if it is unreadable or not a state: then everything reruns, and
    the warning says why.
    """
    p = Path(path)
    if not p.exists():
        return {}, None
    try:
        doc = json.loads(p.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        return {}, f"{p}: unreadable ({type(err).__name__}: {err}); every stage reruns"
    if not isinstance(doc, dict) or not isinstance(doc.get("stages", {}), dict) or \
            not isinstance(doc.get("hashes", {}), dict):
        return {}, f"{p}: not a benchcal run state; every stage reruns"
    return doc, None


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


class PathKeys:
    """Stable names for the files of a campaign: ``raw:``, ``processed:`` or ``report:`` and the path below."""

    def __init__(self, roots: dict[str, Path]) -> None:
        self.roots = tuple((name, Path(root).resolve()) for name, root in roots.items())

    def key(self, p: Path) -> str:
        """The name of ``p`` relative to the first root that holds it (``abs:`` and the path otherwise)."""
        rp = Path(p).resolve()
        for name, root in self.roots:
            if rp.is_relative_to(root):
                return f"{name}:{rp.relative_to(root).as_posix()}"
        return f"abs:{rp.as_posix()}"


def content_digests(paths: list[Path], keys: PathKeys, hashes: HashCache) -> dict[str, str]:
    """The SHA-256 of each existing file of ``paths`` by its stable name."""
    return {keys.key(p): hashes.sha256(p) for p in paths if Path(p).is_file()}


def files_of(owned: list[Path]) -> list[Path]:
    """The files below owned folders, and the owned files themselves (existing or not)."""
    return [f for o in owned for f in (files_under(o) if Path(o).is_dir() else [Path(o)])]


def intact(outputs: dict[str, str], owned: list[Path], keys: PathKeys, hashes: HashCache) -> bool:
    """Every recorded output (stable name -> SHA-256) still exists among the owned files with that content."""
    files = {keys.key(f): f for f in files_of(owned)}
    return all(k in files and files[k].is_file() and hashes.sha256(files[k]) == v for k, v in outputs.items())


def prune(owned: list[Path], written: list[Path]) -> list[Path]:
    """Remove the owned files that were not written this time (stale results); the files removed."""
    keep = {Path(p).resolve() for p in written}
    removed = []
    for f in files_of(owned):
        if f.is_file() and f.resolve() not in keep:
            f.unlink()
            removed.append(f)
    return removed


def digest(doc: Any) -> str:
    """SHA-256 of a JSON-able document (keys sorted)."""
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


def absolute(path: Path) -> str:
    """The absolute, resolved path (for work sent to other processes)."""
    return str(Path(path).resolve())


def require_file(path: Path, what: str) -> Path:
    """``path`` if it is a file, else a one-line error naming ``what``."""
    if not Path(path).is_file():
        msg = f"{what}: {path} does not exist"
        raise ConfigError(msg)
    return Path(path)
