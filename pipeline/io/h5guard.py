"""An HDF5 file checked before any dataset of it is read: nothing it points to elsewhere, nothing it over-declares.

HDF5 can make a file read other files: an external link (``ExternalLink``) opens another file when it is
followed, a virtual dataset (VDS) maps other files' datasets, and a dataset's storage can be external raw
files (``Dataset.external``).  A log or a processed result sent by someone else must not make benchcal read
``/etc/shadow`` or a neighbour's campaign, so :func:`audit` walks every link of the file without following
any (``visititems_links``) and refuses the file, naming it and the link or dataset, when it finds one of
those, a soft link that does not resolve inside the file, or a dataset whose declared size (shape x item size)
exceeds the memory limit or its stored bytes by more than the compression ratio limit
(:class:`pipeline.io.guard.Limits`): a 10^12-element dataset of unallocated chunks would otherwise be
"read" as terabytes of fill value.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pipeline.errors import FormatError
from pipeline.io.guard import Limits


def audit(f: Any, path: Path, limits: Limits | None = None) -> None:
    """Refuse ``f`` (an open ``h5py.File``) if it points outside itself or declares more than it holds.

    Raises
    ------
    FormatError
        An external link, a soft link that resolves nowhere in the file, a link of a user-defined class,
        a virtual dataset, a dataset with external storage, or a dataset over the limits (one line naming
        the file and the object).
    """
    import h5py

    limits = limits or Limits.from_env()
    problems: list[str] = []
    soft: list[tuple[str, str]] = []

    def visit(name: str, link: Any) -> None:
        if problems:
            return
        if isinstance(link, h5py.ExternalLink):
            problems.append(f"{name!r} is an external link to {link.filename}:{link.path} (refused: nothing outside "
                            "the file is opened)")
        elif isinstance(link, h5py.SoftLink):
            soft.append((name, link.path))
        elif not isinstance(link, h5py.HardLink):
            problems.append(f"{name!r} is a link of a user-defined class (refused)")

    try:
        f.visititems_links(visit)
    except Exception as err:     # a damaged link table: HDF5 raises from deep inside
        msg = f"{path}: damaged HDF5 link table: {type(err).__name__}: {err}"
        raise FormatError(msg) from None
    if problems:
        msg = f"{path}: {problems[0]}"
        raise FormatError(msg)
    for name, target in soft:
        try:
            ok = f.get(name, getlink=False) is not None
        except Exception:
            ok = False
        if not ok:
            msg = f"{path}: {name!r} is a soft link to {target!r}, which does not resolve inside the file (refused)"
            raise FormatError(msg)
    objects: list[tuple[str, Any]] = []

    def datasets(name: str, obj: Any) -> None:
        if isinstance(obj, h5py.Dataset):
            objects.append((name, obj))

    try:
        f.visititems(datasets)
    except Exception as err:
        msg = f"{path}: damaged HDF5 object: {type(err).__name__}: {err}"
        raise FormatError(msg) from None
    for name, ds in objects:
        check_dataset(ds, f"{path}: dataset {name!r}", limits)


def check_dataset(ds: Any, where: str, limits: Limits) -> None:
    """Refuse a virtual dataset, external storage, or a declared size over the limits."""
    if ds.is_virtual:
        msg = f"{where} is a virtual dataset mapping other files (refused: nothing outside the file is opened)"
        raise FormatError(msg)
    if ds.external:
        files = ", ".join(str(e[0]) for e in ds.external)
        msg = f"{where} keeps its data in external files ({files}) (refused: nothing outside the file is opened)"
        raise FormatError(msg)
    declared = int(ds.size or 0) * int(ds.dtype.itemsize)
    if declared <= 1 << 20:
        return
    try:
        stored = int(ds.id.get_storage_size())
    except Exception:
        stored = 0
    limits.check_block(where, declared, stored)


def open_checked(path: Path) -> Any:
    """``h5py.File(path, "r")`` of a regular file, audited (:func:`audit`) before it is handed out.

    Raises
    ------
    FormatError
        Not a regular file, or refused by :func:`audit` (the file is closed again).
    OSError
        h5py cannot open it (the caller names it as unreadable).
    """
    import h5py

    from pipeline.io.guard import regular_file

    f = h5py.File(regular_file(Path(path)), "r")
    try:
        audit(f, Path(path))
    except BaseException:
        f.close()
        raise
    return f
