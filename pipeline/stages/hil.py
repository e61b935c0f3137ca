"""Stage ``hil simulate``: a manoeuvre with the engine and vehicle models in the loop, logged as a raw test."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from pipeline.errors import ConfigError
from pipeline.hil.logging import HIL_CHANNELS, hil_raw_test
from pipeline.hil.simulate import HilResult, maneuvers, simulate_hil
from pipeline.io.config import drive_to_toml, load_drive, load_params, params_to_toml
from pipeline.io.hilpresets import load_engine, load_losses, load_vehicle
from pipeline.io.manifest import bench_drive, load_manifest_doc, write_bench, write_manifest
from pipeline.io.rawlog import write_test
from pipeline.model.params import Gains, GearPair
from pipeline.synth import LoggerConfig, channel_map, topic_layouts


def _new_manifest(name: str, rate: float, log: LoggerConfig) -> dict[str, Any]:
    return {"campaign": {"name": name, "description": "HiL manoeuvres simulated by benchcal",
                         "bench_params": "bench.toml"},
            "logger": {"format": "mcap", "encoding": "json", "daq_rate_hz": rate, "drive_rate_hz": rate,
                       "input_hold_hz": rate},
            "topics": topic_layouts(log), "channels": channel_map(log), "tests": []}


def hil_stage(*, maneuver: str, gears: GearPair, folder: Path, params_file: Path | None = None,
              vehicle: str | Path | None = None, engine: str | Path | None = None, losses: str | Path | None = None,
              gains: Gains | None = None, backlash: float = 0.0, rate: float = 1000.0, seed: int = 0,
              force: bool = False, drive_file: Path | None = None) -> tuple[Path, dict[str, Any], HilResult, str]:
    """Simulate ``maneuver`` and add it to the campaign in ``folder`` as an MCAP test.

    The campaign is created if need be; the test is ``hil_<maneuver>``.  ``engine``, ``vehicle`` and
    ``losses`` are preset names or TOML files (:mod:`pipeline.io.hilpresets`).  Returns the log's path, its
    manifest entry, the simulation (``benchcal hil simulate`` draws it beside the log) and a figure title.
    The M2 drive is ``drive_file``'s, else the parameter file's ``[drive]``; a new campaign's ``bench.toml``
    declares it, and an existing campaign's drive is kept (a different ``drive_file`` is refused).
    """
    gains = Gains() if gains is None else gains
    params = load_params(params_file)
    folder = Path(folder)
    doc = load_manifest_doc(folder)
    drive = load_drive(drive_file, params_file)
    if doc is not None:
        held = bench_drive(folder)
        if drive_file is not None and drive != held:
            msg = (f"--drive {drive_file}: {folder} was simulated through the drive {held.describe()}; a campaign "
                   f"has one drive (give a new --out folder)")
            raise ConfigError(msg)
        drive = held
    veh, eng, loss = load_vehicle(vehicle), load_engine(engine), load_losses(losses)
    mans = maneuvers(eng)
    if maneuver not in mans:
        msg = f"maneuver: expected one of {', '.join(mans)}, got {maneuver!r}"
        raise ConfigError(msg)
    man = mans[maneuver]
    r = simulate_hil(params, gears, gains, veh, eng, man, losses=loss, rate=rate, backlash=backlash, drive=drive)
    tid = f"hil_{maneuver.replace('-', '_')}"
    log = LoggerConfig(daq_rate_hz=rate, drive_rate_hz=rate, block_size=max(1, int(rate // 10)))
    if doc is None:
        doc = _new_manifest(folder.name, rate, log)
        write_bench(folder, params_to_toml(params) + drive_to_toml(drive))
    elif any(t.get("id") == tid for t in doc.get("tests", [])) and not force:
        msg = f"{folder}: already holds test {tid!r}; use --force to replace it"
        raise ConfigError(msg)
    doc["topics"]["/hil"] = {"layout": "sample", "time": "stamp_ns", "time_unit": "ns"}
    doc["channels"].update(HIL_CHANNELS)
    raw = hil_raw_test(r, params, test_id=tid, maneuver=maneuver, man=man, gears=gears, gains=gains,
                       vehicle=veh, engine=eng, log=log, rng=np.random.default_rng(seed), backlash=backlash)
    path = write_test(folder, raw)
    entry = {**raw.entry, "file": path.name}
    doc["tests"] = [t for t in doc.get("tests", []) if t.get("id") != tid] + [entry]
    write_manifest(folder, doc)
    return path, entry, r, f"{maneuver}, gears {gears}, {eng.kind}"
