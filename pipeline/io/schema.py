"""The campaign manifest's schema: every key of ``campaign.toml`` with its type, range and choices (pydantic).

:func:`check_manifest` checks the campaign-wide tables (``campaign``, ``logger``, ``topics``, ``channels``)
before any stage runs; :func:`check_test` checks one ``[[tests]]`` entry, so that one bad test fails alone.
Messages name the file, the key path and the value received.  The constraints are listed in
``docs/raw-format.md``.
"""

from __future__ import annotations

import datetime as dt
import math
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from pipeline.errors import ConfigError
from pipeline.io.guard import IDENTIFIER
from pipeline.model.params import GEAR_LABELS
from pipeline.signals.benchchirp import CHIRP_LOOPS
from pipeline.signals.conditioning import UNITS
from pipeline.signals.ingest import KIND_CHANNELS

if TYPE_CHECKING:
    from pipeline.model.bench import Bench

#: A test id: the one rule of every name that becomes a path (:data:`pipeline.io.guard.IDENTIFIER`).
TEST_ID = IDENTIFIER

Finite = Annotated[float, Field(allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]


def _one_of(v: str, choices: Iterable[str], what: str) -> str:
    """``v`` if it is one of ``choices``, else the schema's one-line error naming them."""
    known = list(choices)
    if v not in known:
        msg = f"unknown {what}; expected one of {', '.join(known)}"
        raise ValueError(msg)
    return v


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)


class _Open(BaseModel):
    model_config = ConfigDict(extra="allow", strict=True)


class Topic(_Strict):
    """A topic's table: where its samples and times are."""

    layout: Literal["block", "sample", "columns"] | None = None
    time: str | None = None
    time_unit: Literal["ns", "us", "ms", "s"] | None = None
    t0: str | None = None
    dt: str | None = None
    prefix: str | None = None
    group: str | None = None
    clock: Literal["nominal"] | None = None

    @model_validator(mode="after")
    def _block_fields(self) -> Topic:
        if self.layout == "block" and not (self.t0 and self.dt):
            msg = "a block topic needs 't0' and 'dt' (the fields of its first sample's time and its interval)"
            raise ValueError(msg)
        return self


class Channel(_Strict):
    """A channel of the map: where a model signal is logged, its unit and its measurement chain."""

    topic: str | None = None
    field: str
    unit: str
    scale: Finite = 1.0
    offset: Finite = 0.0
    ppr: Annotated[int, Field(gt=0)] | None = None
    quadrature: Literal[1, 2, 4] = 4
    interpolation: Annotated[int, Field(ge=1)] | None = None
    range: list[Finite] | None = None
    resolution: Positive | None = None
    bandwidth_hz: Positive | None = None
    command: bool = False

    @field_validator("unit")
    @classmethod
    def _known_unit(cls, v: str) -> str:
        return _one_of(v, UNITS, "unit")

    @model_validator(mode="after")
    def _consistent(self) -> Channel:
        if self.unit == "counts" and self.ppr is None:
            msg = "unit 'counts' needs 'ppr' (pulses per revolution) > 0"
            raise ValueError(msg)
        if self.range is not None and not (len(self.range) == 2 and self.range[0] < self.range[1]):
            msg = f"'range' must be [low, high] with low < high, got {list(self.range)}"
            raise ValueError(msg)
        if self.scale == 0.0:
            msg = "'scale' must not be 0"
            raise ValueError(msg)
        return self


class Logger(_Open):
    """The logger's table (free keys beside the one the model uses)."""

    input_hold_hz: Positive | None = None


class Campaign(_Open):
    """The campaign's table (``date``: when it was run, ISO 8601, e.g. 2026-12-16 or 2026-12-16T09:30)."""

    name: str | None = None
    bench_params: str | None = None
    #: the bench description the campaign's bench is (docs/bench-format.md): a shipped one's name
    bench_model: str | None = None
    date: str | None = None
    #: the report's identification block (its first page): whom and what the campaign is for, who ran it
    customer: str | None = None
    bench: str | None = None
    device_under_test: str | None = None
    operator: str | None = None
    revision: str | None = None

    @field_validator("date", mode="before")
    @classmethod
    def _iso_date(cls, v: Any) -> Any:
        if v is None:
            return v
        if not isinstance(v, str):
            msg = f'expected an ISO 8601 date as a string, such as "2026-12-16", got {v!r}'
            raise ValueError(msg)
        try:
            dt.datetime.fromisoformat(v)
        except ValueError:
            msg = f'expected an ISO 8601 date such as "2026-12-16", got {v!r}'
            raise ValueError(msg) from None
        return v


class Manifest(_Open):
    """The campaign-wide tables of a manifest."""

    campaign: Campaign = Field(default_factory=Campaign)
    logger: Logger = Field(default_factory=Logger)
    topics: dict[str, Topic] = Field(default_factory=dict)
    channels: dict[str, Channel] = Field(default_factory=dict)


class Gains(_Strict):
    """The PID gains a closed-loop test ran with."""

    kp: NonNegative = 1.5
    ki: NonNegative = 75.0
    kd: NonNegative = 0.75
    tf: Positive = 100.0


class Excitation(_Open):
    """One excited signal of a test."""

    signal: str
    type: Literal["log_chirp", "step", "constant"]
    f0_hz: Positive | None = None
    f1_hz: Positive | None = None
    t1_s: Positive | None = None
    t_start_s: NonNegative | None = None
    mean: Finite | None = None
    amplitude: NonNegative | None = None
    t_step_s: NonNegative | None = None
    initial: Finite | None = None
    height: Finite | None = None
    value: Finite | None = None

    @model_validator(mode="after")
    def _keys_of_its_type(self) -> Excitation:
        need = {"log_chirp": ("f0_hz", "f1_hz", "t1_s"), "step": ("t_step_s", "initial", "height"),
                "constant": ("value",)}[self.type]
        missing = [k for k in need if getattr(self, k) is None]
        if missing:
            msg = f"a {self.type} needs {', '.join(repr(k) for k in missing)}"
            raise ValueError(msg)
        if self.type == "log_chirp" and self.f0_hz == self.f1_hz:
            msg = f"a log chirp needs f0_hz != f1_hz, got {self.f0_hz} twice"
            raise ValueError(msg)
        return self


class _Entry(_Open):
    """What every ``[[tests]]`` entry has, on any bench."""

    id: str
    kind: str
    file: str
    duration_s: Positive | None = None
    gains: Gains | None = None
    excitation: list[Excitation] = Field(default_factory=list)
    frf_pairs: list[list[str]] = Field(default_factory=list)

    @field_validator("id")
    @classmethod
    def _safe_id(cls, v: str) -> str:
        if not TEST_ID.match(v):
            msg = "an id is a letter or digit, then letters, digits, '_', '.' or '-', at most 64 characters"
            raise ValueError(msg)
        return v


class TestEntry(_Entry):
    """One ``[[tests]]`` entry of a campaign on the paper's bench: its kind and its DCT and MT gears."""

    g1: str | int
    g2: str | int

    @field_validator("kind")
    @classmethod
    def _known_kind(cls, v: str) -> str:
        return _one_of(v, KIND_CHANNELS, "kind")

    @field_validator("g1", "g2")
    @classmethod
    def _gear(cls, v: str | int) -> str | int:
        if str(v).strip().upper() not in GEAR_LABELS:
            msg = "gear: expected one of 1, 2, 3, 4, 5, 6, R"
            raise ValueError(msg)
        return v


class BenchTestEntry(_Entry):
    """One ``[[tests]]`` entry of a campaign on a described bench: a chirp kind and its stages' gears."""

    gears: dict[str, str | int] = Field(default_factory=dict)

    @field_validator("kind")
    @classmethod
    def _known_kind(cls, v: str) -> str:
        return _one_of(v, CHIRP_LOOPS, "kind (a described bench's campaign runs chirps)")


def _where(loc: tuple[Any, ...]) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def _message(path: Path, prefix: str, err: ValidationError) -> str:
    e = err.errors(include_url=False)[0]
    loc = _where(tuple(p for p in e["loc"] if not (isinstance(p, str) and p.startswith(("function-", "tuple[")))))
    text = str(e["msg"]).removeprefix("Value error, ")
    got = e.get("input")
    shown = "" if isinstance(got, dict | list) or got is None else f", got {got!r}"
    key = f"{prefix}{'.' if prefix and loc else ''}{loc}"
    return f"{path}: {key}: {text}{shown}" if key else f"{path}: {text}{shown}"


def check_manifest(doc: dict[str, Any], path: Path) -> None:
    """Check the campaign-wide tables of a manifest (``path`` names it in messages).

    Raises
    ------
    ConfigError
        The first key that breaks the schema, with its path and the value received.
    """
    try:
        Manifest.model_validate({k: doc[k] for k in ("campaign", "logger", "topics", "channels") if k in doc})
    except ValidationError as err:
        raise ConfigError(_message(path, "", err)) from None
    for name, ch in doc.get("channels", {}).items():
        topic = ch.get("topic")
        if topic is not None and doc.get("topics") and topic not in doc["topics"]:
            msg = f"{path}: channels.{name}.topic: {topic!r} is not in the topics table"
            raise ConfigError(msg)


def check_test(entry: dict[str, Any], path: Path, index: int, bench: Bench | None = None) -> None:
    """Check one test entry (``tests[index]``); a broken one fails that test alone.

    ``bench``: a described bench the campaign runs on (None: the paper's, whose entries name ``g1`` and
    ``g2``); its entries name a gear of each stage in a ``gears`` table.

    Raises
    ------
    ConfigError
        The first key that breaks the schema, with the test's id, the key path and the value received.
    """
    tid = entry.get("id")
    shown = f" ({tid[:40] + '...' if len(tid) > 40 else tid!r})" if isinstance(tid, str) else ""
    try:
        (TestEntry if bench is None else BenchTestEntry).model_validate(entry)
    except ValidationError as err:
        raise ConfigError(_message(path, f"tests[{index}]{shown}", err)) from None
    if bench is not None:
        try:
            bench.selection({str(k): str(v) for k, v in entry.get("gears", {}).items()})
        except ConfigError as err:
            msg = f"{path}: tests[{index}]{shown}.gears: {err}"
            raise ConfigError(msg) from None
    for e in entry.get("excitation", []):
        if math.isfinite(float(e.get("t1_s", 1.0))) and entry.get("duration_s") and \
                e.get("type") == "log_chirp" and float(e.get("t_start_s", 0.0)) + float(e["t1_s"]) > \
                1.001 * float(entry["duration_s"]):
            msg = (f"{path}: tests[{index}] ({entry['id']!r}).excitation: the chirp on {e['signal']!r} runs to "
                   f"{float(e.get('t_start_s', 0.0)) + float(e['t1_s']):g} s, past the test's duration_s "
                   f"{entry['duration_s']:g} s")
            raise ConfigError(msg)
