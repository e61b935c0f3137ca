"""Atomic file writes: write to a temporary file beside the target, then rename over it.

A temporary file or folder is named ``.{target}.{pid}.{random}.tmp``: a run killed before its rename leaves
one behind, and the next write of the same target removes those whose process is gone
(:func:`remove_stale`), so that a killed run leaves nothing that lasts.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path


def current_umask() -> int:
    """The process umask (read without changing it for longer than the call)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:              # another user's process: alive
        return True
    return True


def remove_stale(target: Path) -> int:
    """Remove the temporaries of ``target`` left by processes that no longer run; return how many.

    Only names of the form ``.{name}.{pid}.{random}.tmp`` are touched, and only where ``pid`` is not a
    running process (a concurrent writer's temporary stays).
    """
    import shutil

    target = Path(target)
    n = 0
    try:
        candidates = list(target.parent.glob(f".{glob_escape(target.name)}.*.tmp"))
    except OSError:
        return 0
    for p in candidates:
        pid = p.name[len(target.name) + 2:].split(".", 1)[0]
        if not pid.isdigit() or _alive(int(pid)):
            continue
        try:
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p)
            else:
                p.unlink()
            n += 1
        except OSError:
            continue
    return n


def glob_escape(name: str) -> str:
    """``name`` with the glob's special characters escaped."""
    import glob

    return glob.escape(name)


@contextlib.contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """Yield a temporary path in the target's folder; on success rename it to ``path``.

    On any exception the temporary file is removed and ``path`` keeps its previous content.
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    remove_stale(target)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.{os.getpid()}.", suffix=".tmp", dir=target.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    os.chmod(tmp_path, 0o666 & ~current_umask())    # mkstemp makes 0600; give the file normal permissions
    try:
        yield tmp_path
        os.replace(tmp_path, target)
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise


def write_text_atomic(path: Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically; return the path."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def write_bytes(path: Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` as it is (``path``: a temporary file of :func:`atomic_path`, which renames it)."""
    Path(path).write_bytes(data)
    return Path(path)


@contextlib.contextmanager
def atomic_folder(folder: Path, *, force: bool) -> Iterator[Path]:
    """Yield a temporary folder beside ``folder``; on success it replaces ``folder`` whole.

    An interrupted build leaves no half-written folder, and an existing one is replaced only once the new
    one is complete.

    Raises
    ------
    ConfigError
        ``folder`` holds any file and ``force`` is not set.
    """
    import shutil

    from pipeline.errors import ConfigError

    folder = Path(folder)
    if folder.exists() and any(folder.iterdir()) and not force:
        msg = f"{folder}: already holds a campaign; use --force to replace it"
        raise ConfigError(msg)
    folder.parent.mkdir(parents=True, exist_ok=True)
    remove_stale(folder)
    tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}.{os.getpid()}.", suffix=".tmp", dir=folder.parent))
    os.chmod(tmp, 0o777 & ~current_umask())
    try:
        yield tmp
        old = None
        if folder.exists():
            old = folder.with_name(f".{folder.name}.old")
            if old.exists():
                shutil.rmtree(old)
            folder.rename(old)
        tmp.rename(folder)
        if old is not None:
            shutil.rmtree(old)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
