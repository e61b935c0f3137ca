"""From a test's raw samples to its record: the channel map's requests, unit conversion, checks, one time base.

Pure: the manifest's channel map and the samples a reader returned go in, a
:class:`~pipeline.records.TestRecord` comes out.  The reading itself is :func:`pipeline.io.logs.read_signals`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from pipeline import __version__
from pipeline.errors import ConfigError, SignalError
from pipeline.records import Channel, TestRecord
from pipeline.signals.benchchirp import kind_channels
from pipeline.signals.conditioning import (
    SI_UNIT,
    TimeBase,
    check_values,
    common_base,
    differentiate,
    on_grid,
    regularise,
    resample,
    saturation,
    time_base,
    to_si,
)

if TYPE_CHECKING:
    from pipeline.model.bench import Bench

#: Channels each kind of test needs.
KIND_CHANNELS: dict[str, tuple[str, ...]] = {
    "ol_chirp": ("T6", "w1", "w3", "w6"),
    "rst_chirp": ("w_ref", "w6"),
    "dr_chirp": ("T1", "w6"),
    "rst_step": ("w_ref", "w6"),
    "step_disturbance": ("w_ref", "w6", "T1"),
    "hil_maneuver": ("T1", "w1", "w6"),
}
#: Needed channels that may be flat for a kind (a HiL manoeuvre in neutral: the vehicle, and M2, stand still).
MAY_BE_FLAT: dict[str, tuple[str, ...]] = {"hil_maneuver": ("w6",)}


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
    may_be_flat: tuple[str, ...] = ()


def _key(spec: dict[str, Any]) -> tuple[str, str]:
    return str(spec.get("topic", "")), spec["field"]


def requests_for(entry: dict[str, Any], channels: dict[str, dict[str, Any]], where: str,
                 bench: Bench | None = None) -> Requests:
    """The fields to read for a test of the entry's kind.

    The fields to read for a test of the entry's kind: every mapped channel, those the kind does not need as optional
    (left out when the file lacks them).  The entry and the channel map are those the manifest schema passed
    (:mod:`pipeline.io.schema` checks the kind, the gears and every channel key).

    Parameters
    ----------
    entry : dict
        The test's manifest entry.
    channels : dict
        The manifest's channel map.
    where : str
        The test, for the error messages.
    bench : Bench, optional
        The described bench the campaign runs on (None: the paper's, :data:`KIND_CHANNELS`); a chirp then
        needs its swept input and every encoder's body speed
        (:func:`~pipeline.signals.benchchirp.kind_channels`).

    Returns
    -------
    Requests
        The (topic, field) pairs to read by topic, and those optional.
    """
    kind = str(entry["kind"])
    needed = KIND_CHANNELS[kind] if bench is None else kind_channels(bench, kind)
    for name in needed:
        if name not in channels:
            msg = f"test {entry['id']!r} ({kind}): the channel map has no channel {name!r}"
            raise ConfigError(msg)
    fields: dict[str, list[str]] = {}
    optional: set[tuple[str, str]] = set()
    for name, spec in channels.items():
        topic, fld = _key(spec)
        fields.setdefault(topic, [])
        if fld not in fields[topic]:
            fields[topic].append(fld)
        if name not in needed:
            optional.add((topic, fld))
    optional -= {_key(channels[n]) for n in needed}
    return Requests(fields, frozenset(optional), needed, MAY_BE_FLAT.get(kind, ()))


def condition(name: str, spec: dict[str, Any], samples: Any, where: str, settings: IngestSettings, *,
              nominal_clock: bool = False, bases: dict[int, tuple[TimeBase, bool]] | None = None,
              needed: bool = False) -> tuple[Channel, float]:
    """One channel: units to SI, checks, uniform grid, an angle differentiated to a speed; and its clock [ppm].

    With ``nominal_clock`` the stamps are rescaled about the first to the nominal rate before the grid.
    ``bases`` caches the time base of stamps by their array, which the fields of one topic share.  A
    ``needed`` torque channel that is not a command (a torque meter the test's FRFs or steps read) is also
    checked for a meter held at its own full scale (:func:`~pipeline.signals.conditioning.saturation`).

    Parameters
    ----------
    name : str
        The model signal (``T1``, ``w6``, ...).
    spec : dict
        Its channel map entry.
    samples : Samples
        What the reader returned.
    where : str
        The test and channel, for the error messages.
    settings : IngestSettings
        The checks' settings.
    nominal_clock, bases, needed
        See above.

    Returns
    -------
    channel : Channel
        In SI units on its own uniform grid.
    ppm : float
        Its stamps' rate offset from nominal [ppm].
    """
    key = _key(spec)
    where = f"{where}: channel {name!r} ({key[0]}/{key[1]})"
    values, kind_u = to_si(samples.values, str(spec["unit"]), scale=float(spec.get("scale", 1.0)),
                           offset=float(spec.get("offset", 0.0)), ppr=spec.get("ppr"),
                           quadrature=int(spec.get("quadrature", 4)), interpolation=spec.get("interpolation"),
                           where=where)
    rng = spec.get("range")
    cached = bases.get(id(samples.t)) if bases is not None else None
    if cached is None:
        tb0 = time_base(samples.t, where=where, max_gap=settings.max_gap)
        cached = (tb0, on_grid(samples.t, tb0))
        if bases is not None:
            bases[id(samples.t)] = cached
    tb = cached[0]
    uniform: bool | None = cached[1]
    # NaN and infinities survive scale, offset and unit, so one check of the converted values finds both
    # kinds; saturation is judged on the raw values, in the range's own unit
    check_values(samples.t, values, where=where)
    found = saturation(samples.t, samples.values, valid_range=(float(rng[0]), float(rng[1])) if rng else None,
                       resolution=spec.get("resolution"), codes=samples.codes if kind_u != "angle" else None,
                       own_extremes=needed and kind_u == "torque" and not spec.get("command", False))
    if found:
        msg = f"{where}: {found}"
        raise SignalError(msg)
    t = samples.t
    if nominal_clock and tb.ppm:
        t = t[0] + (t - t[0]) * (tb.fs_measured / tb.fs)
        tb, uniform = replace(tb, fs_measured=tb.fs, ppm=0.0), None
    t0, fs, v, method = regularise(t, values, tb, uniform)
    if kind_u == "angle":
        v = differentiate(v, fs)
        method += "; angle differentiated by central differences"
    if nominal_clock:
        method += "; stamps rescaled to the nominal rate (clock = nominal)"
    return Channel(name, t0, fs, v, SI_UNIT[kind_u], f"{key[0]}/{key[1]} [{spec['unit']}]: {method}"), tb.ppm


#: Two topics whose stamps' rates differ by more than this [ppm] get a warning: their clocks disagree, and an
#: FRF across them drifts in phase over the record (``clock = "nominal"`` on a topic rescales its stamps).
CLOCK_WARNING_PPM = 20.0


def _pinned(name: str, spec: dict[str, Any], values: np.ndarray, where: str) -> str | None:
    """Why a flat channel is a meter held at the end of its declared range for the whole test, or None.

    At or beyond either end, or within the larger of one LSB (``resolution``) and 0.1 % of the range of it:
    a torque beyond the meter's full scale, which a flat channel's own extremes cannot show.
    """
    rng = spec.get("range")
    if rng is None or values.size == 0 or np.ptp(values) != 0:
        return None
    lo, hi, v0 = float(rng[0]), float(rng[1]), float(values[0])
    slack = max(float(spec.get("resolution") or 0.0), 1e-3 * (hi - lo))
    if min(abs(v0 - lo), abs(hi - v0)) > slack and lo < v0 < hi:
        return None
    key = _key(spec)
    return (f"{where}: channel {name!r} ({key[0]}/{key[1]}) is saturated: all {values.size} samples are {v0:g}, "
            f"at the end of its range [{lo:g}, {hi:g}]")


def _condition_all(channels: dict[str, dict[str, Any]], raw: dict[tuple[str, str], Any], req: Requests,
                   where: str, settings: IngestSettings, topics: dict[str, dict[str, Any]]
                   ) -> tuple[dict[str, Channel], dict[str, str], dict[str, float], list[str]]:
    """Every mapped channel the file holds, conditioned, each topic's clock offset [ppm], and warnings.

    A topic whose table says ``clock = "nominal"`` has its stamps rescaled about the first to its nominal
    rate (its sampling clock is trusted, its stamps' clock is not).  A needed channel that fails raises;
    an optional one is left out, with the reason.  A channel held at the end of its range for the whole
    test is saturated: refused where the test needs it to move, else a warning.
    """
    notes: list[str] = []
    own: dict[str, Channel] = {}
    skipped: dict[str, str] = {}
    ppm: dict[str, float] = {}
    bases: dict[int, tuple[TimeBase, bool]] = {}
    for name, spec in channels.items():
        key = _key(spec)
        if key not in raw:
            continue
        pinned = _pinned(name, spec, raw[key].values, where)
        if pinned is not None:
            if name in req.needed and name not in req.may_be_flat:
                raise SignalError(pinned)
            notes.append(pinned + ("; this test holds it constant" if name in req.needed else
                                   "; this test does not need it"))
        elif name in req.needed and name not in req.may_be_flat and raw[key].values.size \
                and np.ptp(raw[key].values) == 0:
            msg = (f"{where}: channel {name!r} ({key[0]}/{key[1]}) is flat: all {raw[key].values.size} samples "
                   f"are {float(raw[key].values[0]):g} (a sensor not connected?)")
            raise SignalError(msg)
        try:
            own[name], offset = condition(name, spec, raw[key], where, settings,
                                          nominal_clock=topics.get(key[0], {}).get("clock") == "nominal",
                                          bases=bases, needed=name in req.needed)
            ppm.setdefault(key[0], offset)
        except SignalError as err:
            if name in req.needed:
                raise
            skipped[name] = str(err)          # an optional channel: left out, and said so in provenance
    return own, skipped, ppm, notes


def clock_warnings(ppm: dict[str, float]) -> list[str]:
    """A warning for each topic whose stamps' rate differs from the first topic's by more than the limit.

    Parameters
    ----------
    ppm : dict of str to float
        Each topic's rate offset [ppm].

    Returns
    -------
    list of str
    """
    if not ppm:
        return []
    ref, ref_ppm = next(iter(ppm.items()))
    return [f"topic {topic!r}: its stamps run {p - ref_ppm:+.1f} ppm against {ref!r}'s: an FRF across the two "
            f"drifts in phase over the record (set clock = \"nominal\" on the topic whose stamps are off)"
            for topic, p in ppm.items() if abs(p - ref_ppm) > CLOCK_WARNING_PPM]


#: A record shorter than this fraction of its manifest's duration, or of its chirp, gets a warning.
MIN_COVERAGE = 0.95


def coverage_warnings(entry: dict[str, Any], span: float, where: str) -> list[str]:
    """A warning where a record covers less than its entry's ``duration_s`` or its chirps' sweep.

    What it holds is kept (a truncated log up to its damage); the FRF stage refuses an FRF with no valid bin.

    Parameters
    ----------
    entry : dict
        The test's manifest entry.
    span : float
        The record's span [s].
    where : str
        The test, for the warnings.

    Returns
    -------
    list of str
    """
    out = []
    want = [("duration_s", float(entry["duration_s"]))] if entry.get("duration_s") else []
    want += [(f"the chirp on {e.get('signal')!r}", float(e["t1_s"])) for e in entry.get("excitation", [])
             if e.get("type") == "log_chirp" and "t1_s" in e]
    for what, need in want:
        if span < MIN_COVERAGE * need:
            out.append(f"{where}: the record covers {span:.4g} s, shorter than {what} ({need:.4g} s): a cut or "
                       "incomplete log")
    return out


def build_record(entry: dict[str, Any], channels: dict[str, dict[str, Any]], raw: dict[tuple[str, str], Any],
                 req: Requests, settings: IngestSettings, *, where: str, provenance: dict[str, Any],
                 topics: dict[str, dict[str, Any]] | None = None) -> TestRecord:
    """The record of one test from the samples a reader returned (``raw``, by (topic, field)).

    A needed channel that fails its checks fails the test; an optional one is left out and said so in the
    provenance (``skipped_channels``).  The base grid is the lowest rate of the needed channels.

    Parameters
    ----------
    entry : dict
        The test's manifest entry.
    channels : dict
        The channel map.
    raw : dict
        (topic, field) -> Samples.
    req : Requests
        What was asked of the reader.
    settings : IngestSettings
        The checks' settings.
    where : str
        The test, for the error messages.
    provenance : dict
        The source file, its SHA-256 and the settings.
    topics : dict, optional
        The manifest's topic tables.

    Returns
    -------
    TestRecord
        Every signal in SI on one base grid.
    """
    own, skipped, ppm, notes = _condition_all(channels, raw, req, where, settings, topics or {})
    t0, fs, n = common_base([own[c] for c in req.needed])
    short = coverage_warnings(entry, (n - 1) / fs, where)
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
            "skipped_channels": json.dumps(skipped, sort_keys=True),
            "clock_ppm": json.dumps(ppm, sort_keys=True),
            "warnings": [*provenance.get("warnings", []), *clock_warnings(ppm), *short, *notes]}
    return TestRecord(test_id=entry["id"], kind=str(entry["kind"]), entry=entry, fs=fs, t0=t0, signals=signals,
                      provenance=prov)
