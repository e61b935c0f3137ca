"""Test plans on disk: ``benchcal plan`` writes one (TOML), ``benchcal synth --plan`` reads it back."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import tomli_w

from pipeline.errors import ConfigError
from pipeline.io.atomic import write_text_atomic
from pipeline.io.config import read_toml
from pipeline.io.guard import Limits

PLAN_HEADER = ("# benchcal test plan: the [[tests]] tables are campaign.toml test entries (docs/raw-format.md);\n"
               "# 'benchcal synth FOLDER --plan THIS_FILE' simulates the planned campaign (docs/plan.md)\n")


def save_plan(path: Path, doc: dict[str, Any]) -> Path:
    """Write a plan document as TOML, atomically."""
    return write_text_atomic(Path(path), PLAN_HEADER + tomli_w.dumps(doc))


def load_plan(path: Path) -> dict[str, Any]:
    """A plan document, its ``[[tests]]`` checked against the manifest's schema (naming the file and the key).

    Each test needs ``id``, ``kind``, ``g1``, ``g2``, ``duration_s`` and ``excitation``, and each of them is held
    to what a campaign's entry must be (:func:`pipeline.io.schema.check_test`: an id by the one name rule,
    a known kind, gears, finite positive durations, frequencies and amplitudes, a chirp inside its test);
    ids are unique.  ``benchcal synth --plan`` checks the frequencies against the rate it simulates at.
    """
    from pipeline.io.schema import check_test

    doc = read_toml(path)
    tests = doc.get("tests")
    if not isinstance(tests, list) or not tests:
        msg = f"{path}: a plan needs [[tests]] tables (write one with 'benchcal plan')"
        raise ConfigError(msg)
    if len(tests) > MAX_PLAN_TESTS:
        msg = f"{path}: {len(tests)} tests, more than a plan may hold ({MAX_PLAN_TESTS})"
        raise ConfigError(msg)
    seen: dict[str, int] = {}
    for i, t in enumerate(tests):
        keys = ("id", "kind", "g1", "g2", "duration_s", "excitation")
        missing = [k for k in keys if not isinstance(t, dict) or k not in t]
        if missing:
            msg = f"{path}: tests[{i}] needs {', '.join(repr(k) for k in missing)}"
            raise ConfigError(msg)
        if not isinstance(t["excitation"], list) or not t["excitation"]:
            msg = f"{path}: tests[{i}].excitation must be a non-empty array of tables"
            raise ConfigError(msg)
        check_test({"file": f"{t['id']}.mcap", **t} if isinstance(t["id"], str) else t, Path(path), i)
        if t["id"].casefold() in seen:
            msg = f"{path}: tests[{i}]: duplicate test id {t['id']!r} (also tests[{seen[t['id'].casefold()]}])"
            raise ConfigError(msg)
        seen[t["id"].casefold()] = i
    return doc


#: The most tests a plan may hold (a lab's week of bench time is a few hundred).
MAX_PLAN_TESTS = 10_000


#: Arrays of one sample each that the simulation and the logs of a test hold at once (states, sensors, the
#: logged columns and their text), for the memory check of a planned test.
ARRAYS_PER_SAMPLE = 64


def check_programme(specs: list[Any], plan: dict[str, Any] | None, where: str, rate: float,
                    drive_rate: float) -> None:
    """Refuse a programme the machine cannot simulate.

    A test whose samples exceed the memory budget, or an excitation at or above the Nyquist frequency of the
    rate it is simulated at.
    """
    limits = Limits.from_env()
    where = where or "synth"
    for spec in specs:
        limits.check_alloc(f"{where}: test {spec.id!r}: {spec.duration:g} s at {rate:g} Hz",
                           spec.duration * rate * 8.0 * ARRAYS_PER_SAMPLE)
    if plan is None:
        return
    for i, entry in enumerate(plan["tests"]):
        for j, e in enumerate(entry.get("excitation", [])):
            nyquist = (rate if e.get("signal") == "T1" else min(rate, drive_rate)) / 2.0
            for key in ("f0_hz", "f1_hz"):
                f = e.get(key)
                if f is not None and float(f) >= nyquist:
                    msg = (f"{where}: tests[{i}] ({entry['id']!r}).excitation[{j}].{key}: {float(f):g} Hz is at or "
                           f"above the Nyquist frequency {nyquist:g} Hz of the rate it is simulated at")
                    raise ConfigError(msg)
