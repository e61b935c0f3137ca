"""Stage ``ingest``: ``raw/NAME`` -> ``processed/NAME/tests/<test_id>.h5`` (SI signals, one time base)."""

from __future__ import annotations

import hashlib
import json
import re
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipeline import __version__
from pipeline.errors import BenchcalError, ConfigError, SignalError
from pipeline.io.atomic import write_text_atomic
from pipeline.io.logs import LogWarning, read_signals
from pipeline.io.manifest import load_manifest
from pipeline.io.store import write_test_record
from pipeline.model.params import GearPair
from pipeline.signals.conditioning import (
    SI_UNIT,
    Channel,
    TestRecord,
    check_samples,
    common_base,
    differentiate,
    regularise,
    resample,
    to_si,
)
from pipeline.stages.common import StageResult

#: Channels each kind of test needs.
KIND_CHANNELS: dict[str, tuple[str, ...]] = {
    "ol_chirp": ("T6", "w1", "w3", "w6"),
    "rst_chirp": ("w_ref", "w6"),
    "dr_chirp": ("T1", "w6"),
    "rst_step": ("w_ref", "w6"),
    "step_disturbance": ("w_ref", "w6", "T1"),
    "hil_maneuver": ("T1", "w1", "w6"),
}
TEST_ID = re.compile(r"^[A-Za-z0-9_.-]+$")
Progress = Callable[[str, int, int], None]


@dataclass(frozen=True)
class IngestSettings:
    """Settings of the ingest stage (recorded in every output's provenance).

    Attributes
    ----------
    max_gap : float
        Longest allowed gap between two samples of a channel, in nominal sample intervals.
    """

    max_gap: float = 5.0


def sha256(path: Path) -> str:
    """SHA-256 of a file's content (hex)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def test_file(folder: Path, entry: dict[str, Any]) -> Path:
    """The log file of a test entry, checked to exist inside the campaign folder."""
    name = entry.get("file")
    if not isinstance(name, str) or not name:
        msg = f"test {entry['id']!r}: key 'file' must name the test's log file"
        raise ConfigError(msg)
    root = folder.resolve()
    path = (folder / name).resolve()
    if root not in path.parents:
        msg = f"test {entry['id']!r}: file {name!r} lies outside the campaign folder {folder}"
        raise ConfigError(msg)
    if not path.is_file():
        msg = f"test {entry['id']!r}: file {folder / name} does not exist"
        raise ConfigError(msg)
    return path


def _channel_spec(name: str, spec: dict[str, Any], where: str) -> dict[str, Any]:
    rng = spec.get("range")
    if rng is not None and not (isinstance(rng, list) and len(rng) == 2):
        msg = f"{where}: channel {name!r}: 'range' must be [low, high]"
        raise ConfigError(msg)
    if "command" in spec and not isinstance(spec["command"], bool):
        msg = f"{where}: channel {name!r}: 'command' must be true or false, got {spec['command']!r}"
        raise ConfigError(msg)
    bw = spec.get("bandwidth_hz")
    if bw is not None and (isinstance(bw, bool) or not isinstance(bw, int | float) or not bw > 0):
        msg = f"{where}: channel {name!r}: 'bandwidth_hz' must be a number > 0 [Hz], got {bw!r}"
        raise ConfigError(msg)
    return spec


def ingest_test(folder: Path, doc: dict[str, Any], entry: dict[str, Any], settings: IngestSettings
                ) -> TestRecord:
    """Read one test's log, convert, check and resample its channels; return the record."""
    tid = entry["id"]
    if not TEST_ID.match(tid):
        msg = f"test {tid!r}: an id may hold only letters, digits, '_', '.' and '-'"
        raise ConfigError(msg)
    kind = entry.get("kind")
    if kind not in KIND_CHANNELS:
        msg = f"test {tid!r}: unknown kind {kind!r}; expected one of {', '.join(KIND_CHANNELS)}"
        raise ConfigError(msg)
    GearPair(entry.get("g1", ""), entry.get("g2", ""))          # a clear error for a bad gear
    path = test_file(folder, entry)
    channels: dict[str, dict[str, Any]] = doc.get("channels", {})
    needed = KIND_CHANNELS[kind]
    for name in needed:
        if name not in channels:
            msg = f"test {tid!r} ({kind}): the channel map has no channel {name!r}"
            raise ConfigError(msg)
    requests: dict[str, list[str]] = {}
    optional: set[tuple[str, str]] = set()
    for name, spec in channels.items():
        _channel_spec(name, spec, str(path))
        key = (str(spec.get("topic", "")), spec["field"])
        requests.setdefault(key[0], [])
        if key[1] not in requests[key[0]]:
            requests[key[0]].append(key[1])
        if name not in needed:
            optional.add(key)
    optional -= {(str(channels[n].get("topic", "")), channels[n]["field"]) for n in needed}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", LogWarning)
        raw = read_signals(path, requests, doc.get("topics", {}), frozenset(optional))
    notes = [f"{path.name}: {w.message}" for w in caught if issubclass(w.category, LogWarning)]
    own: dict[str, Channel] = {}
    skipped: dict[str, str] = {}
    for name, spec in channels.items():
        key = (str(spec.get("topic", "")), spec["field"])
        if key not in raw:
            continue
        try:
            own[name] = _condition(name, spec, key, raw[key], path, settings)
        except SignalError as err:
            if name in needed:
                raise
            skipped[name] = str(err)          # an optional channel: left out, and said so in provenance
    t0, fs, n = common_base([own[c] for c in needed])
    signals = {}
    for name, ch in own.items():
        try:
            signals[name] = resample(ch, fs, t0, n)
        except SignalError as err:
            if name in needed:
                raise
            skipped[name] = str(err)
    prov = {"source_file": str(path.relative_to(folder.resolve())), "source_sha256": sha256(path),
            "tool_version": __version__, "settings": json.dumps(settings.__dict__, sort_keys=True),
            "base": f"{fs:g} Hz from t = {t0:.9f} s, {n} samples (the lowest rate of the needed channels)",
            "skipped_channels": json.dumps(skipped, sort_keys=True), "warnings": json.dumps(notes)}
    return TestRecord(test_id=tid, kind=kind, entry=entry, fs=fs, t0=t0, signals=signals, provenance=prov)


def _condition(name: str, spec: dict[str, Any], key: tuple[str, str], s: Any, path: Path,
               settings: IngestSettings) -> Channel:
    """One channel: units to SI, checks, uniform grid, angle differentiated to a speed."""
    where = f"{path.name}: channel {name!r} ({key[0]}/{key[1]})"
    values, kind_u = to_si(s.values, str(spec["unit"]), scale=float(spec.get("scale", 1.0)),
                           offset=float(spec.get("offset", 0.0)), ppr=spec.get("ppr"),
                           quadrature=int(spec.get("quadrature", 4)), interpolation=spec.get("interpolation"),
                           where=where)
    rng = spec.get("range")
    dt = check_samples(s.t, s.values, where=where, max_gap=settings.max_gap,
                       valid_range=(float(rng[0]), float(rng[1])) if rng else None)
    t0, fs, v, method = regularise(s.t, values, dt)
    if kind_u == "angle":
        v = differentiate(v, fs)
        method += "; angle differentiated by central differences"
    return Channel(name, t0, fs, v, SI_UNIT[kind_u], f"{key[0]}/{key[1]} [{spec['unit']}]: {method}")


def ingest_campaign(raw_folder: Path, processed_root: Path = Path("processed"), *,
                    settings: IngestSettings = IngestSettings(), progress: Progress | None = None) -> StageResult:
    """Ingest every test of a campaign; a bad test is reported in the result and the others go on.

    Raises
    ------
    ConfigError
        If the manifest itself is unusable (then no test can be read).
    """
    folder = Path(raw_folder)
    doc = load_manifest(folder)
    out = Path(processed_root) / folder.name
    result = StageResult()
    tests = doc["tests"]
    bench = doc.get("campaign", {}).get("bench_params")
    if bench:
        src = folder / bench
        if not src.is_file():
            msg = f"{folder / 'campaign.toml'}: campaign.bench_params file {src} does not exist"
            raise ConfigError(msg)
        (out).mkdir(parents=True, exist_ok=True)
        write_text_atomic(out / "bench.toml", src.read_text())
    out.mkdir(parents=True, exist_ok=True)
    logger = doc.get("logger", {})
    write_text_atomic(out / "logger.json", json.dumps(
        {"input_hold_hz": logger.get("input_hold_hz"), "campaign": doc.get("campaign", {}),
         "channels": doc.get("channels", {})}, sort_keys=True) + "\n")
    for i, entry in enumerate(tests):
        if progress:
            progress(entry["id"], i, len(tests))
        try:
            rec = ingest_test(folder, doc, entry, settings)
            result.written[entry["id"]] = write_test_record(out / "tests" / f"{entry['id']}.h5", rec)
            notes = json.loads(rec.provenance["warnings"])
            if notes:
                result.warnings[entry["id"]] = notes
        except BenchcalError as err:
            result.failed[entry["id"]] = str(err)
    if progress:
        progress("done", len(tests), len(tests))
    return result

