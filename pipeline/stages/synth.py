"""Stage ``synth``: write a complete synthetic campaign (logs + manifest) into ``raw/NAME``."""

from __future__ import annotations

import datetime as dt
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.errors import ConfigError
from pipeline.io.atomic import atomic_folder
from pipeline.io.config import drive_to_toml, load_drive, load_params, params_to_toml
from pipeline.io.manifest import MANIFEST_NAME, write_bench, write_manifest
from pipeline.io.planfile import check_programme
from pipeline.io.rawlog import SynthResult, topic_summary, topics_table, write_test
from pipeline.signals.disturbance import ProcessNoise
from pipeline.signals.sensors import BENCH_SENSORS
from pipeline.stages.base import Progress
from pipeline.synth import (
    LoggerConfig,
    campaign_manifest,
    default_programme,
    on_wall_clock,
    programme_from_entries,
    run_test,
    topic_layouts,
    wall_clock_ns,
)


def synth_campaign(
    folder: Path, *, params_file: Path | None = None, seed: int = 0, fmt: str = "mcap",
    encoding: str = "json", duration: float = 60.0, rate: float = 10_000.0, backlash: float = 0.0,
    force: bool = False, progress: Progress | None = None, drive_rate: float = 1000.0, quadrature: int = 4,
    jitter_ns: float = 20_000.0, drop_fraction: float = 0.0, stamp_jitter_ns: float = 0.0,
    drive_clock_ppm: float = 0.0, reference_on_daq: bool = False, torque_volts: bool = False,
    date: str | None = None, plan: dict[str, Any] | None = None, plan_name: str = "plan",
    start_time: str | None = None, drive_file: Path | None = None, process: ProcessNoise | None = None,
    full_scale: dict[str, float] | None = None,
) -> SynthResult:
    """Simulate the default programme (or a plan's tests, with its sensors) and write it as a campaign folder.

    The campaign is assembled in a temporary folder beside ``folder`` and moved into place at the end, so
    an interrupted run leaves no half-written campaign and ``--force`` replaces the old one only once the
    new one is complete.

    ``process``: the motors' unmeasured torques (:mod:`pipeline.signals.disturbance`; default the plan's
    ``[process]``, else a quiet bench's), drawn from their own stream of ``seed``; ``full_scale``: meter
    (``T1``, ``T6``) -> its ADC's full scale [N m] (default the plan's ``[noise]``, else the bench's).

    Raises
    ------
    ConfigError
        If ``folder`` holds a campaign (or any file) and ``force`` is not set.
    """
    folder = Path(folder)
    if date is not None:
        try:
            dt.datetime.fromisoformat(date)
        except ValueError:
            msg = f"--date: expected an ISO 8601 date such as 2026-12-16, got {date!r}"
            raise ConfigError(msg) from None
    clock_ns = wall_clock_ns(start_time)
    params = load_params(params_file)
    drive = load_drive(drive_file, params_file)
    sensors = BENCH_SENSORS
    if plan is not None:
        from pipeline.identify.plan import noise_from_document

        sensors = noise_from_document(plan, plan_name).sensors
    process = process or ProcessNoise.from_mapping((plan or {}).get("process", {}), plan_name)
    sensors = sensors.with_full_scale(**(full_scale or {}))
    log = LoggerConfig(daq_rate_hz=rate, drive_rate_hz=drive_rate, quadrature=quadrature, jitter_ns=jitter_ns,
                       drop_fraction=drop_fraction, stamp_jitter_ns=stamp_jitter_ns, drive_clock_ppm=drive_clock_ppm,
                       reference_on_daq=reference_on_daq, torque_volts=torque_volts, sensors=sensors)
    specs = (programme_from_entries(plan["tests"], plan_name) if plan is not None
             else default_programme(params, duration=duration))
    check_programme(specs, plan, plan_name if plan is not None else "synth", rate, drive_rate)
    rng = np.random.default_rng(seed)
    process_rng = np.random.default_rng([seed, 37])
    phase_rng = np.random.default_rng([seed, 41])      # where each test's encoder counters were zeroed
    with atomic_folder(folder, force=force) as tmp:
        write_bench(tmp, params_to_toml(params) + drive_to_toml(drive))
        entries = []
        topics: dict[str, dict[str, object]] = {}
        files = []
        for i, spec in enumerate(specs):
            if progress:
                progress(spec.id, i, len(specs))
            test = run_test(params, spec, log, rng, backlash=backlash, drive=drive, process=process,
                            process_rng=process_rng, phase_rng=phase_rng)
            if clock_ns:                # the logger's wall clock: its log times count from the campaign's start
                test, clock_ns = on_wall_clock(test, clock_ns)
            path = write_test(tmp, test, fmt=fmt, encoding=encoding)
            files.append(folder / path.name)
            entries.append({**test.entry, "file": path.name, "topics": topic_summary(test, fmt)})
            topics.update(topics_table(fmt, test, topic_layouts(log)))
        if progress:
            progress("manifest", len(specs), len(specs))
        write_manifest(tmp, campaign_manifest(folder.name, seed, fmt, encoding, log, topics, entries, date, process))
    return SynthResult(folder=folder, manifest=folder / MANIFEST_NAME, files=tuple(files))
