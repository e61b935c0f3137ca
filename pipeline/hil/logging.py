"""A HiL manoeuvre as the bench logs it: the simulation as a bench test, and its raw test with the HiL topic."""

from __future__ import annotations

from typing import Any

import numpy as np

from pipeline.hil.models import EngineParams, VehicleParams
from pipeline.hil.simulate import HilResult, Maneuver
from pipeline.model.params import BenchParameters, Gains, GearPair
from pipeline.records import RawTest, Topic
from pipeline.signals.benchtest import TestSimulation
from pipeline.synth import LoggerConfig, log_simulation

#: The channels of the HiL topic, as a channel map holds them.
HIL_CHANNELS = {
    "pedal": {"topic": "/hil", "field": "pedal", "unit": "-"},
    "v_vehicle": {"topic": "/hil", "field": "vehicle_speed_mps", "unit": "m/s"},
    "T_engine": {"topic": "/hil", "field": "engine_torque_nm", "unit": "N*m"},
    "T_wheel": {"topic": "/hil", "field": "wheel_torque_nm", "unit": "N*m"},
}


def as_simulation(r: HilResult, params: BenchParameters) -> TestSimulation:
    """The manoeuvre's bench states as a :class:`~pipeline.signals.benchtest.TestSimulation` (for logging)."""
    t_sa2 = params.k_SA2 * (r.theta[:, 3] - r.theta[:, 4]) + params.c_SA2 * (r.omega[:, 3] - r.omega[:, 4])
    return TestSimulation(t=r.t, theta=r.theta, omega=r.omega, T1=r.T1, T6=r.T6, omega_ref=r.omega_ref,
                          T_GB2=r.wheel_torque, T_SA2=t_sa2, contact=r.contact)


def hil_topic(r: HilResult) -> Topic:
    """The HiL model's own signals (pedal, key, vehicle speed, engine and wheel torque), one message a step."""
    t_ns = np.round(r.t * 1e9).astype(np.int64)
    return Topic("/hil", "benchcal.HilState", "sample",
                 {"pedal": np.round(r.pedal, 4), "key": r.key.astype(np.int64),
                  "vehicle_speed_mps": np.round(r.v, 6), "engine_torque_nm": np.round(r.T1, 3),
                  "wheel_torque_nm": np.round(r.wheel_torque, 3)},
                 {"pedal": "-", "key": "-", "vehicle_speed_mps": "m/s", "engine_torque_nm": "N*m",
                  "wheel_torque_nm": "N*m"}, t_ns, t_ns)


def hil_raw_test(r: HilResult, params: BenchParameters, *, test_id: str, maneuver: str, man: Maneuver,
                 gears: GearPair, gains: Gains, vehicle: VehicleParams, engine: EngineParams, log: LoggerConfig,
                 rng: np.random.Generator, backlash: float = 0.0) -> RawTest:
    """The manoeuvre as a raw test: the bench's DAQ and drive topics, the HiL topic, and its manifest entry."""
    sim = as_simulation(r, params)
    daq, m2, m1 = log_simulation(sim, log, rng)
    entry: dict[str, Any] = {"id": test_id, "kind": "hil_maneuver", "g1": gears.g1, "g2": gears.g2,
                             "duration_s": man.duration, "maneuver": maneuver, "notes": man.description,
                             "gains": {"kp": gains.kp, "ki": gains.ki, "kd": gains.kd, "tf": gains.tf},
                             "vehicle": {k: getattr(vehicle, k) for k in VehicleParams.__dataclass_fields__},
                             "engine_kind": engine.kind,
                             "phases": [{"t_s": t0, "label": label} for t0, label in r.phases]}
    if backlash:
        entry["backlash_rad"] = backlash
    return RawTest(entry=entry, topics=(daq, m2, m1, hil_topic(r)), simulation=sim)
