"""The bench with the engine and vehicle models in the loop (Fig. 4), and the manoeuvres of Sect. 2.2.

The HiL software runs at the drive's rate: every step it reads the engine speed (EM1) and the MT output
torque (the wheel torque), steps the engine and vehicle models, and hands the M1 torque setpoint and the
M2 speed reference to the drives.  Between two steps the 14-state bench with M2's PID is advanced exactly
(its ZOH discretisation); the MT backlash, if any, switches between the contact and free-flight
discretisations at the steps.  The loop over drive steps is the HiL itself (a real-time loop of nonlinear
models), not a loop over a signal that could be vectorised.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from pipeline.errors import ParameterError
from pipeline.hil.models import RPM, Engine, EngineParams, Vehicle, VehicleParams
from pipeline.model.params import BenchParameters, Gains, GearPair, stage_values
from pipeline.model.statespace import closed_loop, pid_torque
from pipeline.signals.benchtest import _flank_force, steady_state
from pipeline.signals.simulate import zoh


@dataclass(frozen=True)
class Maneuver:
    """A manoeuvre: pedal [0..1] and key as functions of time [s], the start speed and the duration."""

    name: str
    duration: float
    v0: float                              # vehicle speed at t = 0 [m/s]
    pedal: Callable[[float], float]
    key: Callable[[float], bool]
    engine_running: bool = True
    description: str = ""


def _ramp(t0: float, t1: float, a: float, b: float) -> Callable[[float], float]:
    return lambda t: a if t < t0 else (b if t >= t1 else a + (b - a) * (t - t0) / (t1 - t0))


def maneuvers(engine: EngineParams, vehicle: VehicleParams, gears: GearPair, params: BenchParameters
              ) -> dict[str, Maneuver]:
    """The manoeuvres of Sect. 2.2 for a gear pair (start speeds follow from the engine's idle speed)."""
    sv = stage_values(params, gears)
    # engine speed = tau1 * wheel speed (the DCT's overall ratio), wheel speed = v / r
    v_idle = engine.idle_rpm * RPM / sv.tau1 * vehicle.wheel_radius
    def on(t: float) -> bool:
        return True

    return {
        "start-up": Maneuver("start-up", 10.0, v_idle, _ramp(1.0, 4.0, 0.0, 0.3), on,
                             description="pulling away from idle: the pedal ramps to 30 % over 3 s"),
        "tip-in": Maneuver("tip-in", 6.0, 2.0 * v_idle, lambda t: 0.15 if t < 2.0 else 0.8, on,
                           description="accelerator tip-in from 15 % to 80 % at 2 s"),
        "tip-out": Maneuver("tip-out", 6.0, 2.5 * v_idle, lambda t: 0.6 if t < 2.0 else 0.0, on,
                            description="accelerator released at 2 s: fuel cut-off, engine braking"),
        "run-up": Maneuver("run-up", 12.0, 1.5 * v_idle, lambda t: 1.0 if t >= 0.5 else 0.1, on,
                           description="full load from 0.5 s up to the redline limiter"),
        "coast-down": Maneuver("coast-down", 12.0, 5.0 * v_idle, lambda t: 0.0, on,
                               description="foot off at speed: coasting with fuel cut off"),
        "engine-start": Maneuver("engine-start", 6.0, 0.2 * v_idle, lambda t: 0.0, lambda t: t >= 1.0,
                                 engine_running=False,
                                 description="key on at 1 s: the starter cranks until the engine fires, then idle"),
        "engine-stop": Maneuver("engine-stop", 6.0, 1.2 * v_idle, lambda t: 0.0, lambda t: t < 2.0,
                                description="key off at 2 s: the engine's drag slows the driveline"),
    }


@dataclass(frozen=True, eq=False)
class HilResult:
    """Time histories of a HiL run (SI units; sampled at the drive rate)."""

    t: np.ndarray
    pedal: np.ndarray
    key: np.ndarray
    T1: np.ndarray             # engine torque setpoint = M1 torque [N m]
    T6: np.ndarray             # M2 torque [N m]
    wheel_torque: np.ndarray   # MT output torque (T2 in the model) [N m]
    v: np.ndarray              # vehicle speed [m/s]
    omega_ref: np.ndarray      # M2 speed reference [rad/s]
    theta: np.ndarray          # (N, 6) [rad]
    omega: np.ndarray          # (N, 6) [rad/s]
    contact: np.ndarray        # MT teeth contact (+1, 0, -1)


def simulate_hil(params: BenchParameters, gears: GearPair, gains: Gains, vehicle: VehicleParams,
                 engine: EngineParams, man: Maneuver, *, rate: float = 1000.0, backlash: float = 0.0
                 ) -> HilResult:
    """Run a manoeuvre with the engine and vehicle models closing the loop around the bench."""
    if rate <= 0 or man.duration <= 0:
        msg = "hil: the rate and the duration must be > 0"
        raise ParameterError(msg)
    dt = 1.0 / rate
    n = round(man.duration * rate)
    sv = stage_values(params, gears)
    cl = closed_loop(params, gears, gains)
    f = _flank_force(params, sv.tau2, 14, gains.tf) * (params.k_GB2 * 0.5 * backlash)
    # discretisations with a constant-force input column: contact (+f or -f) and, with a clearance, free flight
    B_ext = np.column_stack([cl.B, f])
    Ad, Bd = zoh(cl.A, B_ext, dt)
    if backlash > 0:
        free = closed_loop(params, gears, gains, mt_contact=False)
        Ad0, Bd0 = zoh(free.A, np.column_stack([free.B, np.zeros(14)]), dt)
    F, G = pid_torque(gains)
    twist = np.zeros(14)
    twist[4], twist[5] = 1.0, -1.0 / sv.tau2
    veh = Vehicle(vehicle, man.v0)
    eng = Engine(engine, dt, running=man.engine_running)
    w_ref = veh.m2_speed(sv.tau2)
    # start in the steady state of the initial speeds with the engine torque that holds them
    T1_0 = eng.step(man.pedal(0.0), w_ref * sv.tau1 / sv.tau2, man.key(0.0))
    x, _ = steady_state(cl.A, cl.B, np.array([T1_0, 0.0, w_ref, 0.0]), np.array([0.0, w_ref, 0.0, 0.0]))
    side = 1.0 if x @ twist >= 0 else -1.0
    if backlash > 0:
        x[:5] += side * 0.5 * backlash * np.array([sv.tau1, sv.tau1, 1.0, 1.0, 1.0])
    out = {k: np.empty(n) for k in ("pedal", "key", "T1", "T6", "Tw", "v", "wref", "contact")}
    X = np.empty((n, 14))
    th_ref, w_prev = 0.0, w_ref
    for k in range(n):
        t = k * dt
        delta = x @ twist
        half = 0.5 * backlash
        reg = 1 if delta > half else (-1 if delta < -half else (0 if backlash > 0 else (1 if delta >= 0 else -1)))
        Tw = params.k_GB2 * (delta - reg * half) if reg != 0 else 0.0           # the MT output torque
        pedal, key = float(man.pedal(t)), bool(man.key(t))
        T1 = eng.step(pedal, float(x[6]), key)
        veh.step(float(Tw), dt, actual_speed=float(x[11]) / sv.tau2 * vehicle.wheel_radius)
        w_ref = veh.m2_speed(sv.tau2)
        a_ref = (w_ref - w_prev) / dt
        th_ref += 0.5 * (w_ref + w_prev) * dt
        w_prev = w_ref
        u = np.array([T1, th_ref, w_ref, a_ref])
        X[k] = x
        for key_name, val in (("pedal", pedal), ("key", float(key)), ("T1", T1), ("T6", float(F @ x + G @ u)),
                              ("Tw", Tw), ("v", veh.v), ("wref", w_ref), ("contact", float(reg))):
            out[key_name][k] = val
        if reg == 0:
            x = Ad0 @ x + Bd0 @ np.append(u, 0.0)
        else:
            x = Ad @ x + Bd @ np.append(u, float(reg))
    return HilResult(t=np.arange(n) * dt, pedal=out["pedal"], key=out["key"], T1=out["T1"], T6=out["T6"],
                     wheel_torque=out["Tw"], v=out["v"], omega_ref=out["wref"], theta=X[:, :6], omega=X[:, 6:12],
                     contact=out["contact"].astype(np.int8))


#: The manoeuvres :func:`maneuvers` defines, in order.
MANEUVER_NAMES = ("start-up", "tip-in", "tip-out", "run-up", "coast-down", "engine-start", "engine-stop")
