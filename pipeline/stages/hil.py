"""Stage ``hil simulate``: a manoeuvre with the engine and vehicle models in the loop, logged as a raw test."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from pipeline.errors import ConfigError
from pipeline.hil.models import EngineParams, VehicleParams
from pipeline.hil.simulate import HilResult, maneuvers, simulate_hil
from pipeline.io.atomic import write_text_atomic
from pipeline.io.config import load_params, params_to_toml, read_toml
from pipeline.io.manifest import MANIFEST_NAME, write_manifest
from pipeline.io.rawlog import write_test
from pipeline.io.results import save_figure
from pipeline.model.params import Gains, GearPair
from pipeline.signals.benchtest import TestSimulation
from pipeline.synth import LoggerConfig, RawTest, Topic, channel_map, log_simulation, topic_layouts

HIL_CHANNELS = {
    "pedal": {"topic": "/hil", "field": "pedal", "unit": "-"},
    "v_vehicle": {"topic": "/hil", "field": "vehicle_speed_mps", "unit": "m/s"},
    "T_engine": {"topic": "/hil", "field": "engine_torque_nm", "unit": "N*m"},
    "T_wheel": {"topic": "/hil", "field": "wheel_torque_nm", "unit": "N*m"},
}


def _as_simulation(r: HilResult, params: Any) -> TestSimulation:
    t_sa2 = params.k_SA2 * (r.theta[:, 3] - r.theta[:, 4]) + params.c_SA2 * (r.omega[:, 3] - r.omega[:, 4])
    return TestSimulation(t=r.t, theta=r.theta, omega=r.omega, T1=r.T1, T6=r.T6, omega_ref=r.omega_ref,
                          T_GB2=r.wheel_torque, T_SA2=t_sa2, contact=r.contact)


def hil_stage(*, maneuver: str, gears: GearPair, folder: Path, params_file: Path | None = None,
              vehicle_file: Path | None = None, engine_file: Path | None = None, gains: Gains | None = None,
              backlash: float = 0.0, rate: float = 1000.0, seed: int = 0, force: bool = False
              ) -> tuple[Path, dict[str, Any]]:
    """Simulate ``maneuver`` and add it to the campaign in ``folder`` (created if need be) as an MCAP test
    ``hil_<maneuver>``, with a figure of the manoeuvre beside the log."""
    gains = Gains() if gains is None else gains
    params = load_params(params_file)
    vehicle = VehicleParams.from_mapping(read_toml(vehicle_file), source=str(vehicle_file)) if vehicle_file \
        else VehicleParams()
    engine = EngineParams.from_mapping(read_toml(engine_file), source=str(engine_file)) if engine_file \
        else EngineParams()
    mans = maneuvers(engine, vehicle, gears, params)
    if maneuver not in mans:
        msg = f"maneuver: expected one of {', '.join(mans)}, got {maneuver!r}"
        raise ConfigError(msg)
    man = mans[maneuver]
    r = simulate_hil(params, gears, gains, vehicle, engine, man, rate=rate, backlash=backlash)
    folder = Path(folder)
    manifest = folder / MANIFEST_NAME
    tid = f"hil_{maneuver.replace('-', '_')}"
    doc: dict[str, Any]
    log = LoggerConfig(daq_rate_hz=rate, drive_rate_hz=rate, block_size=max(1, int(rate // 10)))
    if manifest.is_file():
        doc = read_toml(manifest)
        doc.pop("format", None)
        doc.pop("version", None)
        if any(t.get("id") == tid for t in doc.get("tests", [])) and not force:
            msg = f"{folder}: already holds test {tid!r}; use --force to replace it"
            raise ConfigError(msg)
    else:
        doc = {"campaign": {"name": folder.name, "description": "HiL manoeuvres simulated by benchcal",
                            "bench_params": "bench.toml"},
               "logger": {"format": "mcap", "encoding": "json", "daq_rate_hz": rate, "drive_rate_hz": rate,
                          "input_hold_hz": rate},
               "topics": topic_layouts(log), "channels": channel_map(log), "tests": []}
        write_text_atomic(folder / "bench.toml", params_to_toml(params))
    doc["topics"]["/hil"] = {"layout": "sample", "time": "stamp_ns", "time_unit": "ns"}
    doc["channels"].update(HIL_CHANNELS)
    rng = np.random.default_rng(seed)
    sim = _as_simulation(r, params)
    daq, m2, m1 = log_simulation(sim, log, rng)
    t_ns = np.round(r.t * 1e9).astype(np.int64)
    hil = Topic("/hil", "benchcal.HilState", "sample",
                {"pedal": np.round(r.pedal, 4), "key": r.key.astype(np.int64),
                 "vehicle_speed_mps": np.round(r.v, 6), "engine_torque_nm": np.round(r.T1, 3),
                 "wheel_torque_nm": np.round(r.wheel_torque, 3)},
                {"pedal": "-", "key": "-", "vehicle_speed_mps": "m/s", "engine_torque_nm": "N*m",
                 "wheel_torque_nm": "N*m"}, t_ns, t_ns)
    entry = {"id": tid, "kind": "hil_maneuver", "g1": gears.g1, "g2": gears.g2, "duration_s": man.duration,
             "maneuver": maneuver, "notes": man.description,
             "gains": {"kp": gains.kp, "ki": gains.ki, "kd": gains.kd, "tf": gains.tf},
             "vehicle": {k: getattr(vehicle, k) for k in VehicleParams.__dataclass_fields__},
             "engine_kind": engine.kind}
    if backlash:
        entry["backlash_rad"] = backlash
    path = write_test(folder, RawTest(entry=entry, topics=(daq, m2, m1, hil), simulation=sim))
    entry["file"] = path.name
    doc["tests"] = [t for t in doc.get("tests", []) if t.get("id") != tid] + [entry]
    write_manifest(folder, doc)
    from pipeline.report.figures import maneuver_figure  # noqa: PLC0415

    save_figure(maneuver_figure(r, f"{maneuver}, gears {gears}"), folder / f"{tid}.svg")
    return path, entry
