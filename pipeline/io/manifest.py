"""The campaign manifest, ``campaign.toml`` (layout in ``docs/raw-format.md``)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import tomli_w

from pipeline.io.atomic import write_text_atomic

if TYPE_CHECKING:
    from pipeline.model.bench import Bench
    from pipeline.model.drive import Drive

MANIFEST_NAME = "campaign.toml"
FORMAT_NAME = "benchcal-campaign"
FORMAT_VERSION = 1


def write_manifest(folder: Path, doc: dict[str, Any]) -> Path:
    """Write ``doc`` as ``folder/campaign.toml`` (atomically), adding the format header."""
    full = {"format": FORMAT_NAME, "version": FORMAT_VERSION, **doc}
    return write_text_atomic(Path(folder) / MANIFEST_NAME, tomli_w.dumps(full))


def load_manifest(folder: Path) -> dict[str, Any]:
    """Read and check ``folder/campaign.toml``.

    Checks the format header, that ``topics``, ``channels`` and ``tests`` have the right shape, and every campaign-
    wide key against the schema (:mod:`pipeline.io.schema`). Per-test problems (a missing file, a bad gear:
    :func:`check_entry`) are left to the stage, so that one bad test does not stop the others.

    Raises
    ------
    ConfigError
        The manifest is missing, not TOML, or not a benchcal campaign.
    """
    from pipeline.errors import ConfigError
    from pipeline.io.config import read_toml
    from pipeline.io.guard import confined, folder_not_escaping

    path = Path(folder) / MANIFEST_NAME
    if not Path(folder).is_dir():
        msg = f"{folder}: no such campaign folder"
        raise ConfigError(msg)
    folder_not_escaping(Path(folder), "campaign folder")
    if path.is_symlink():
        confined(Path(folder), MANIFEST_NAME, "the manifest")
    doc = read_toml(path)
    if doc.get("format") != FORMAT_NAME:
        msg = f"{path}: key 'format' must be {FORMAT_NAME!r}, got {doc.get('format')!r}"
        raise ConfigError(msg)
    if doc.get("version") != FORMAT_VERSION:
        msg = f"{path}: key 'version' must be {FORMAT_VERSION}, got {doc.get('version')!r}"
        raise ConfigError(msg)
    for key, kind in (("topics", dict), ("channels", dict), ("tests", list)):
        if not isinstance(doc.get(key, kind()), kind):
            msg = f"{path}: key {key!r} must be a {'table' if kind is dict else 'array of tables'}"
            raise ConfigError(msg)
    for name, ch in doc.get("channels", {}).items():
        if not isinstance(ch, dict) or not isinstance(ch.get("field"), str) or "unit" not in ch:
            msg = f"{path}: channel {name!r} needs 'field' (a string) and 'unit' ('topic' too, except for CSV)"
            raise ConfigError(msg)
    _check_test_ids(path, doc.get("tests", []))
    from pipeline.io.schema import check_manifest

    check_manifest(doc, path)
    doc["_folder"] = str(Path(folder))
    return doc


def _check_test_ids(path: Path, tests: list[Any]) -> None:
    """Raise ConfigError unless every test entry has an id, unique even ignoring case, and there is one at least."""
    from pipeline.errors import ConfigError

    ids = []
    for i, t in enumerate(tests):
        if not isinstance(t, dict) or not isinstance(t.get("id"), str) or not t["id"]:
            msg = f"{path}: tests[{i}] needs an 'id' (a non-empty string)"
            raise ConfigError(msg)
        ids.append(t["id"])
    first: dict[str, str] = {}
    for x in ids:
        other = first.setdefault(x.casefold(), x)
        if other != x:
            msg = (f"{path}: test ids {other!r} and {x!r} differ only in case: their files would overwrite each "
                   "other on a case-insensitive file system")
            raise ConfigError(msg)
    dup = {x for x in ids if ids.count(x) > 1}
    if dup:
        msg = f"{path}: duplicate test id {sorted(dup)[0]!r}"
        raise ConfigError(msg)
    if not ids:
        msg = f"{path}: no [[tests]] entries"
        raise ConfigError(msg)


def check_entry(folder: Path, doc: dict[str, Any], index: int, bench: Bench | None = None) -> dict[str, Any]:
    """Test entry ``index`` of a loaded manifest, checked against the schema (a bad entry fails alone).

    ``bench``: the described bench the campaign runs on (:func:`campaign_bench`; None: the paper's).
    """
    from pipeline.io.schema import check_test

    entry: dict[str, Any] = doc["tests"][index]
    check_test(entry, Path(folder) / MANIFEST_NAME, index, bench)
    return entry


def confined_file(folder: Path, name: str, what: str) -> Path:
    """The file ``name`` (relative to the campaign ``folder``), inside the folder once symlinks are resolved.

    Raises
    ------
    ConfigError
        ``name`` leads outside the folder (``..``, an absolute path, a symlink out without
        ``--follow-symlinks``), names no file, or names a FIFO, a device or a socket.
    """
    from pipeline.errors import ConfigError, FormatError
    from pipeline.io.guard import confined, regular_file

    path = confined(Path(folder), name, what)
    if not path.exists():
        msg = f"{what} {Path(folder) / name} does not exist"
        raise ConfigError(msg)
    try:
        regular_file(path)
    except FormatError as err:
        msg = f"{what} {Path(folder) / name}: {str(err).split(': ', 1)[-1]}"
        raise ConfigError(msg) from None
    return path


def test_log_path(folder: Path, entry: dict[str, Any]) -> Path:
    """The log file of a test entry, checked to exist inside the campaign folder."""
    from pipeline.errors import ConfigError

    name = entry.get("file")
    if not isinstance(name, str) or not name:
        msg = f"test {entry['id']!r}: key 'file' must name the test's log file"
        raise ConfigError(msg)
    return confined_file(folder, name, f"test {entry['id']!r}: file")


def bench_params_path(folder: Path, doc: dict[str, Any]) -> Path | None:
    """The bench parameter file the manifest's ``campaign.bench_params`` names, or None."""
    bench = doc.get("campaign", {}).get("bench_params")
    if not bench:
        return None
    return confined_file(folder, str(bench), f"{Path(folder) / MANIFEST_NAME}: campaign.bench_params")


def campaign_bench(folder: Path, doc: dict[str, Any]) -> Bench | None:
    """The described bench the manifest's ``campaign.bench_model`` names; None for the paper's (the default).

    A campaign on the paper's bench (``paper-dct-mt``) is modelled by Eq. 1 (:mod:`pipeline.model.statespace`);
    one on another shipped description by the description (:mod:`pipeline.model.bench`), whose chirp tests
    name their gears in a ``gears`` table (``docs/bench-format.md``).

    Raises
    ------
    ConfigError
        Not a shipped bench description.
    """
    from pipeline.errors import ConfigError
    from pipeline.io.benchfile import DEFAULT_BENCH, load_bench, shipped_benches

    name = doc.get("campaign", {}).get("bench_model") or DEFAULT_BENCH
    where = f"{Path(folder) / MANIFEST_NAME}: campaign.bench_model"
    if name not in shipped_benches():
        msg = f"{where}: expected a shipped bench description ({', '.join(shipped_benches())}), got {name!r}"
        raise ConfigError(msg)
    return None if name == DEFAULT_BENCH else load_bench(str(name))


def relative_to_campaign(folder: Path, path: Path) -> str:
    """``path`` relative to the campaign folder (as provenance names a log).

    A log the user let a symlink take outside the campaign (``--follow-symlinks``) is named by its resolved
    path.
    """
    try:
        return str(Path(path).relative_to(Path(folder).resolve()))
    except ValueError:
        return str(Path(path))


def load_manifest_doc(folder: Path) -> dict[str, Any] | None:
    """The manifest of ``folder`` without its format header, to add tests to; None where there is none."""
    from pipeline.io.config import read_toml

    path = Path(folder) / MANIFEST_NAME
    if not path.is_file():
        return None
    doc = read_toml(path)
    doc.pop("format", None)
    doc.pop("version", None)
    return doc


def write_bench(folder: Path, toml_text: str) -> Path:
    """Write the campaign's bench parameter file (``bench.toml``, as ``campaign.bench_params`` names it)."""
    from pipeline.io.atomic import write_text_atomic

    return write_text_atomic(Path(folder) / "bench.toml", toml_text)


def bench_drive(folder: Path) -> Drive:
    """The drive a raw campaign's ``bench.toml`` declares (its ``[drive]``; the ideal drive without one)."""
    from pipeline.io.config import load_drive

    path = Path(folder) / "bench.toml"
    return load_drive(None, path if path.is_file() else None)


def require_campaign_folders(folders: list[Path]) -> None:
    """Refuse, before anything runs, a campaign argument that is not a folder with a manifest."""
    from pipeline.errors import ConfigError
    from pipeline.io.guard import folder_not_escaping

    for f in folders:
        folder_not_escaping(Path(f), "campaign folder")
        if not (Path(f) / MANIFEST_NAME).is_file():
            what = "no such folder" if not Path(f).exists() else f"not a campaign folder (no {MANIFEST_NAME})"
            msg = f"{f}: {what}"
            raise ConfigError(msg)


def require_output_folder(folder: Path, option: str) -> None:
    """Refuse an output root that exists but is not a folder (``option`` names it in the message)."""
    from pipeline.errors import ConfigError

    if Path(folder).exists() and not Path(folder).is_dir():
        msg = f"{option}: {folder} is not a folder"
        raise ConfigError(msg)
