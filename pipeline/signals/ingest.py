"""From a test's raw samples to its record: the channel map's requests, unit conversion, checks, one time base.

Pure: the manifest's channel map and the samples a reader returned go in, a
:class:`~pipeline.records.TestRecord` comes out.  The reading itself is :func:`pipeline.io.logs.read_signals`.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from typing import Any

from pipeline import __version__
from pipeline.errors import ConfigError, SignalError
from pipeline.model.params import GearPair
from pipeline.records import Channel, TestRecord
from pipeline.signals.conditioning import (
    SI_UNIT,
    check_samples,
    common_base,
    differentiate,
    regularise,
    resample,
    to_si,
)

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


@dataclass(frozen=True)
class IngestSettings:
    """Settings of the ingest stage (recorded in every output's provenance).

    Attributes
    ----------
    max_gap : float
        Longest allowed gap between two samples of a channel, in nominal sample intervals.
    """

    max_gap: float = 5.0


@dataclass(frozen=True)
class Requests:
    """What to read of a test's log: fields by topic, the optional ones, and the channels the kind needs."""

    fields: dict[str, list[str]]
    optional: frozenset[tuple[str, str]]
    needed: tuple[str, ...]


def check_entry(entry: dict[str, Any]) -> str:
    """Check a test entry's id, kind and gears; return its kind."""
    tid = entry["id"]
    if not TEST_ID.match(tid):
        msg = f"test {tid!r}: an id may hold only letters, digits, '_', '.' and '-'"
        raise ConfigError(msg)
    kind = entry.get("kind")
    if kind not in KIND_CHANNELS:
        msg = f"test {tid!r}: unknown kind {kind!r}; expected one of {', '.join(KIND_CHANNELS)}"
        raise ConfigError(msg)
    GearPair(entry.get("g1", ""), entry.get("g2", ""))          # a clear error for a bad gear
    return str(kind)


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


def _key(spec: dict[str, Any]) -> tuple[str, str]:
    return str(spec.get("topic", "")), spec["field"]


def requests_for(entry: dict[str, Any], channels: dict[str, dict[str, Any]], where: str) -> Requests:
    """The fields to read for a test of the entry's kind.

    The fields to read for a test of the entry's kind: every mapped channel, those the kind does not need as optional
    (left out when the file lacks them).
    """
    kind = check_entry(entry)
    needed = KIND_CHANNELS[kind]
    for name in needed:
        if name not in channels:
            msg = f"test {entry['id']!r} ({kind}): the channel map has no channel {name!r}"
            raise ConfigError(msg)
    fields: dict[str, list[str]] = {}
    optional: set[tuple[str, str]] = set()
    for name, spec in channels.items():
        _channel_spec(name, spec, where)
        topic, fld = _key(spec)
        fields.setdefault(topic, [])
        if fld not in fields[topic]:
            fields[topic].append(fld)
        if name not in needed:
            optional.add((topic, fld))
    optional -= {_key(channels[n]) for n in needed}
    return Requests(fields, frozenset(optional), needed)


def condition(name: str, spec: dict[str, Any], samples: Any, where: str, settings: IngestSettings) -> Channel:
    """One channel: units to SI, checks, uniform grid, an angle differentiated to a speed."""
    key = _key(spec)
    where = f"{where}: channel {name!r} ({key[0]}/{key[1]})"
    values, kind_u = to_si(samples.values, str(spec["unit"]), scale=float(spec.get("scale", 1.0)),
                           offset=float(spec.get("offset", 0.0)), ppr=spec.get("ppr"),
                           quadrature=int(spec.get("quadrature", 4)), interpolation=spec.get("interpolation"),
                           where=where)
    rng = spec.get("range")
    dt = check_samples(samples.t, samples.values, where=where, max_gap=settings.max_gap,
                       valid_range=(float(rng[0]), float(rng[1])) if rng else None)
    t0, fs, v, method = regularise(samples.t, values, dt)
    if kind_u == "angle":
        v = differentiate(v, fs)
        method += "; angle differentiated by central differences"
    return Channel(name, t0, fs, v, SI_UNIT[kind_u], f"{key[0]}/{key[1]} [{spec['unit']}]: {method}")


def build_record(entry: dict[str, Any], channels: dict[str, dict[str, Any]], raw: dict[tuple[str, str], Any],
                 req: Requests, settings: IngestSettings, *, where: str, provenance: dict[str, Any]) -> TestRecord:
    """The record of one test from the samples a reader returned (``raw``, by (topic, field)).

    A needed channel that fails its checks fails the test; an optional one is left out and said so in the
    provenance (``skipped_channels``).  The base grid is the lowest rate of the needed channels.
    """
    own: dict[str, Channel] = {}
    skipped: dict[str, str] = {}
    for name, spec in channels.items():
        if _key(spec) not in raw:
            continue
        try:
            own[name] = condition(name, spec, raw[_key(spec)], where, settings)
        except SignalError as err:
            if name in req.needed:
                raise
            skipped[name] = str(err)          # an optional channel: left out, and said so in provenance
    t0, fs, n = common_base([own[c] for c in req.needed])
    signals = {}
    for name, ch in own.items():
        try:
            signals[name] = resample(ch, fs, t0, n)
        except SignalError as err:
            if name in req.needed:
                raise
            skipped[name] = str(err)
    prov = {**provenance, "tool_version": __version__, "settings": json.dumps(settings.__dict__, sort_keys=True),
            "base": f"{fs:g} Hz from t = {t0:.9f} s, {n} samples (the lowest rate of the needed channels)",
            "skipped_channels": json.dumps(skipped, sort_keys=True)}
    return TestRecord(test_id=entry["id"], kind=str(entry["kind"]), entry=entry, fs=fs, t0=t0, signals=signals,
                      provenance=prov)
