"""Stage ``synth``: write a complete synthetic campaign (logs + manifest) into ``raw/NAME``."""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline import __version__
from pipeline.errors import ConfigError
from pipeline.io.atomic import current_umask, write_text_atomic
from pipeline.io.config import load_params, params_to_toml
from pipeline.io.manifest import MANIFEST_NAME, write_manifest
from pipeline.io.rawlog import write_test
from pipeline.synth import LoggerConfig, RawTest, channel_map, default_programme, run_test, topic_layouts

Progress = Callable[[str, int, int], None]


@dataclass(frozen=True)
class SynthResult:
    """What ``synth`` wrote."""

    folder: Path
    manifest: Path
    files: tuple[Path, ...]


def _topics_table(fmt: str, log: LoggerConfig, test: RawTest) -> dict[str, dict[str, object]]:
    if fmt == "mcap":
        return topic_layouts(log)
    if fmt == "hdf5":
        return {t.name: {"layout": "columns", "time": "time_ns", "time_unit": "ns"} for t in test.topics}
    return {t.name: {"layout": "columns", "prefix": t.name.strip("/").replace("/", "."), "time": "time_s",
                     "time_unit": "s"} for t in test.topics}


def _topic_summary(test: RawTest, fmt: str) -> dict[str, dict[str, object]]:
    out: dict[str, dict[str, object]] = {}
    for t in test.topics:
        n = int(t.t_ns.size)
        messages = -(-n // t.block_size) if (t.layout == "block" and fmt == "mcap") else n
        out[t.name] = {"schema": t.schema, "messages": messages, "samples": n,
                       "fields": list(t.columns)}
    return out


def synth_campaign(
    folder: Path, *, params_file: Path | None = None, seed: int = 0, fmt: str = "mcap",
    encoding: str = "json", duration: float = 60.0, rate: float = 10_000.0, backlash: float = 0.0,
    force: bool = False, progress: Progress | None = None, drive_rate: float = 1000.0, quadrature: int = 4,
    jitter_ns: float = 20_000.0, drop_fraction: float = 0.0,
) -> SynthResult:
    """Simulate the default programme and write it as a campaign folder.

    The campaign is assembled in a temporary folder beside ``folder`` and moved into place at the end, so
    an interrupted run leaves no half-written campaign and ``--force`` replaces the old one only once the
    new one is complete.

    Raises
    ------
    ConfigError
        If ``folder`` holds a campaign (or any file) and ``force`` is not set.
    """
    folder = Path(folder)
    if folder.exists() and any(folder.iterdir()) and not force:
        msg = f"{folder}: already holds a campaign; use --force to replace it"
        raise ConfigError(msg)
    params = load_params(params_file)
    log = LoggerConfig(daq_rate_hz=rate, drive_rate_hz=drive_rate, quadrature=quadrature, jitter_ns=jitter_ns,
                       drop_fraction=drop_fraction)
    specs = default_programme(params, duration=duration)
    rng = np.random.default_rng(seed)
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", suffix=".tmp", dir=folder.parent))
    os.chmod(tmp, 0o777 & ~current_umask())
    try:
        write_text_atomic(tmp / "bench.toml", params_to_toml(params))
        entries = []
        topics: dict[str, dict[str, object]] = {}
        files = []
        for i, spec in enumerate(specs):
            if progress:
                progress(spec.id, i, len(specs))
            test = run_test(params, spec, log, rng, backlash=backlash)
            path = write_test(tmp, test, fmt=fmt, encoding=encoding)
            files.append(folder / path.name)
            entry = dict(test.entry)
            entry["file"] = path.name
            entry["topics"] = _topic_summary(test, fmt)
            entries.append(entry)
            topics.update(_topics_table(fmt, log, test))
        if progress:
            progress("manifest", len(specs), len(specs))
        doc = {
            "campaign": {
                "name": folder.name, "description": "Synthetic campaign: the paper's experimental programme "
                "simulated with the 6-DOF model and logged through the sensor models",
                "generator": f"benchcal {__version__}", "seed": seed, "bench_params": "bench.toml",
            },
            "logger": {"format": fmt, "encoding": encoding if fmt == "mcap" else "", "daq_rate_hz": log.daq_rate_hz,
                       "input_hold_hz": log.daq_rate_hz,
                       "drive_rate_hz": log.drive_rate_hz, "block_size": log.block_size,
                       "jitter_ns": log.jitter_ns, "drop_fraction": log.drop_fraction,
                       "quadrature": log.quadrature},
            "topics": topics,
            "channels": channel_map(log),
            "tests": entries,
        }
        write_manifest(tmp, doc)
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
    return SynthResult(folder=folder, manifest=folder / MANIFEST_NAME, files=tuple(files))
