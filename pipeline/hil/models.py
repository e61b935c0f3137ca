"""The HiL software models of Sect. 2.2 (Fig. 4-5): the vehicle and the engine.

The HiL software models of Sect. 2.2 (Fig. 4-5): the vehicle, which sets M2's speed reference, and the engine, which
sets M1's torque.  Pure step functions at the drive's rate; SI units inside (rad/s, N m, m/s, s), rpm only in the
parameter names that say so.
"""

from __future__ import annotations

import bisect
import functools
import itertools
import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from pipeline.errors import ParameterError

RPM = 2.0 * math.pi / 60.0
#: The speed [rad/s] over which the engine's drag changes sign through standstill.
DRAG_SMOOTHING = 5.0


def from_mapping_of(cls: type, data: Mapping[str, Any], source: str) -> Any:
    """An instance of the dataclass ``cls`` from a TOML mapping of its field names (lists become tuples).

    Raises
    ------
    ParameterError
        On an unknown key or a value the class refuses, naming ``source``.
    """
    known = {f.name: f for f in fields(cls)}
    for k in data:
        if k not in known:
            msg = f"{source}: unknown key {k!r}; expected one of {', '.join(known)}"
            raise ParameterError(msg)
    try:
        return cls(**{k: (tuple(tuple(p) for p in v) if isinstance(v, list) else v) for k, v in data.items()})
    except (TypeError, ValueError, ParameterError) as err:
        msg = f"{source}: {err}"
        raise ParameterError(msg) from None


def _finite_number(v: Any) -> bool:
    """A finite int or float that is not a boolean."""
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


@dataclass(frozen=True, slots=True)
class VehicleParams:
    """1-DOF longitudinal vehicle, pure rolling (a documented default mid-size car).

    ``rotating_inertia`` is the inertia of what turns with the wheels but is not on the bench (wheels,
    tyres, brakes) [kg m^2]; the bench's own driveline is physically present, so it is not counted again.
    """

    mass: float = 1500.0                 # kg
    wheel_radius: float = 0.31           # m
    air_density: float = 1.2             # kg/m^3
    drag_coefficient: float = 0.30
    frontal_area: float = 2.2            # m^2
    rolling_resistance: float = 0.012
    slope: float = 0.0                   # rad, uphill positive
    rotating_inertia: float = 3.0        # kg m^2
    gravity: float = 9.81                # m/s^2

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not isinstance(v, int | float) or isinstance(v, bool) or not math.isfinite(v):
                msg = f"vehicle parameter {f.name!r}: expected a number, got {v!r}"
                raise ParameterError(msg)
            if f.name not in ("slope",) and v < 0:
                msg = f"vehicle parameter {f.name!r}: must be >= 0, got {v!r}"
                raise ParameterError(msg)
        if self.mass <= 0 or self.wheel_radius <= 0:
            msg = "vehicle parameters 'mass' and 'wheel_radius' must be > 0"
            raise ParameterError(msg)

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], *, source: str = "vehicle") -> VehicleParams:
        """From a TOML mapping of the attribute names; omitted keys take the defaults."""
        return from_mapping_of(cls, data, source)

    @property
    def equivalent_mass(self) -> float:
        """Mass plus the rotating inertia reflected to the wheel [kg]."""
        return self.mass + self.rotating_inertia / self.wheel_radius**2


@functools.lru_cache(maxsize=64)
def _breakpoints(points: tuple[tuple[float, float], ...]) -> tuple[list[float], list[float]]:
    return [float(a) for a, _ in points], [float(b) for _, b in points]


def _interp(points: tuple[tuple[float, float], ...], x: float) -> float:
    """Piecewise-linear ``points`` at ``x``, held constant beyond the ends (as :func:`numpy.interp`, for one x)."""
    xs, ys = _breakpoints(points)
    if x <= xs[0]:
        return ys[0]
    if x >= xs[-1]:
        return ys[-1]
    i = bisect.bisect_right(xs, x)
    return ys[i - 1] + (ys[i] - ys[i - 1]) * (x - xs[i - 1]) / (xs[i] - xs[i - 1])


def road_load(v: np.ndarray | float, p: VehicleParams) -> np.ndarray | float:
    """Road load [N] at speed ``v`` [m/s].

    Road load [N] at speed ``v`` [m/s]: aerodynamic drag, rolling resistance (smoothed through 0) and the slope's
    weight component.  One speed (a float) is evaluated without numpy, as the HiL loop calls it every step.
    """
    if isinstance(v, float | int):
        return (0.5 * p.air_density * p.drag_coefficient * p.frontal_area * v * abs(v)
                + p.rolling_resistance * p.mass * p.gravity * math.cos(p.slope) * math.tanh(v / 0.1)
                + p.mass * p.gravity * math.sin(p.slope))
    aero = 0.5 * p.air_density * p.drag_coefficient * p.frontal_area * v * np.abs(v)
    roll = p.rolling_resistance * p.mass * p.gravity * math.cos(p.slope) * np.tanh(np.asarray(v) / 0.1)
    return aero + roll + p.mass * p.gravity * math.sin(p.slope)


class Vehicle:
    """The vehicle model: integrates the speed from the wheel torque and gives M2's speed reference."""

    def __init__(self, p: VehicleParams, v0: float) -> None:
        self.p = p
        self.v = float(v0)

    def step(self, wheel_torque: float, dt: float, actual_speed: float | None = None) -> float:
        """Advance by ``dt`` [s] under ``wheel_torque`` [N m] (the MT output torque); return v [m/s].

        ``actual_speed`` [m/s], the bench's speed seen by the vehicle (M2's speed through the MT and the
        wheel), sets the road load when given; the model's own speed is integrated either way.
        """
        v_load = self.v if actual_speed is None else float(actual_speed)
        a = (wheel_torque / self.p.wheel_radius - float(road_load(v_load, self.p))) / self.p.equivalent_mass
        self.v += a * dt
        return self.v

    def m2_speed(self, tau2: float) -> float:
        """M2's speed reference [rad/s]: the wheel speed times the MT's overall ratio."""
        return tau2 * self.v / self.p.wheel_radius


@dataclass(frozen=True, slots=True)
class EngineParams:
    """Engine model of Fig. 5 (torques in N m, speeds in rpm where the name says so, times in s).

    ``torque_max``/``torque_min`` are (rpm, N m) maps of full load and of drag (fuel cut-off); the
    turbo-charged share ``turbo_fraction`` of the full-load torque builds up with the first-order lag
    ``turbo_lag``; ``combustion_delay`` is a pure delay; the idle governor is a PI on the speed error;
    the redline limiter cuts fuel above ``redline_rpm`` until the speed falls ``redline_band_rpm`` below.
    """

    kind: str = "gasoline"
    idle_rpm: float = 800.0
    redline_rpm: float = 6500.0
    redline_band_rpm: float = 150.0
    torque_max: tuple[tuple[float, float], ...] = ((0.0, 90.0), (1000.0, 150.0), (2500.0, 230.0),
                                                    (4500.0, 250.0), (6000.0, 220.0), (7000.0, 180.0))
    torque_min: tuple[tuple[float, float], ...] = ((0.0, -8.0), (1000.0, -12.0), (4000.0, -25.0),
                                                    (7000.0, -40.0))
    combustion_delay: float = 0.02
    turbo_lag: float = 0.25
    turbo_fraction: float = 0.4
    idle_kp: float = 2.0                 # N m per rad/s
    idle_ki: float = 8.0                 # N m per rad
    idle_pedal: float = 0.05             # below this pedal the idle governor acts
    starter_torque: float = 60.0
    firing_rpm: float = 400.0
    stall_rpm: float = 300.0             # running below this, the engine stalls

    def __post_init__(self) -> None:
        if self.kind not in ("gasoline", "diesel"):
            msg = f"engine parameter 'kind': expected 'gasoline' or 'diesel', got {self.kind!r}"
            raise ParameterError(msg)
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name in ("kind", "torque_max", "torque_min"):
                continue
            if not _finite_number(v):
                msg = f"engine parameter {f.name!r}: expected a finite number, got {v!r}"
                raise ParameterError(msg)
        for name in ("torque_max", "torque_min"):
            m = getattr(self, name)
            bad = next((p for p in m if not (isinstance(p, tuple | list) and len(p) == 2
                                             and all(_finite_number(x) for x in p))), None)
            if bad is not None:
                msg = f"engine parameter {name!r}: expected (rpm, N m) pairs of finite numbers, got {bad!r}"
                raise ParameterError(msg)
            if len(m) < 2 or any(b[0] <= a[0] for a, b in itertools.pairwise(m)):
                msg = f"engine parameter {name!r}: expected (rpm, N m) points with increasing rpm"
                raise ParameterError(msg)
            if m[0][0] < 0:
                msg = f"engine parameter {name!r}: expected rpm >= 0, got {m[0][0]!r}"
                raise ParameterError(msg)
        if any(t < 0 for _, t in self.torque_max) or any(t > 0 for _, t in self.torque_min):
            msg = "engine parameters: 'torque_max' must be >= 0 N m and 'torque_min' (the drag map) <= 0 N m"
            raise ParameterError(msg)
        if not 0 <= self.turbo_fraction <= 1 or self.turbo_lag < 0 or self.combustion_delay < 0:
            msg = "engine parameters: turbo_fraction in [0, 1], turbo_lag and combustion_delay >= 0"
            raise ParameterError(msg)
        if not self.stall_rpm < self.firing_rpm < self.idle_rpm < self.redline_rpm:
            msg = "engine parameters: expected stall_rpm < firing_rpm < idle_rpm < redline_rpm"
            raise ParameterError(msg)

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], *, source: str = "engine", base: EngineParams | None = None
                     ) -> EngineParams:
        """From a TOML mapping of the attribute names; omitted keys take ``base`` (default: the gasoline engine)."""
        start = {f.name: getattr(base or cls(), f.name) for f in fields(cls)}
        return from_mapping_of(cls, {**start, **data}, source)

    def map_max(self, omega: float) -> float:
        """Full-load torque [N m] at ``omega`` [rad/s]."""
        return _interp(self.torque_max, omega / RPM)

    def map_min(self, omega: float) -> float:
        """Drag torque with fuel cut off [N m] at ``omega`` [rad/s] (negative), as the map gives it."""
        return _interp(self.torque_min, omega / RPM)

    def drag(self, omega: float) -> float:
        """The engine's drag [N m] at ``omega`` [rad/s]: the drag map, against the rotation, 0 at standstill.

        The sign is smoothed over :data:`DRAG_SMOOTHING` rad/s so that a stopped engine is not driven backwards.
        """
        return self.map_min(abs(omega)) * math.tanh(omega / DRAG_SMOOTHING)


class Engine:
    """The engine model: pedal, engine speed and key in, M1 torque setpoint out (one drive step at a time).

    The idle governor is a PI on the speed below idle; its integrator runs while the pedal is released
    (below ``idle_pedal``, never below 0) and holds otherwise, and the demand is the larger of the pedal's
    and the governor's, so that the driver takes over from the governor without a jump.  Fuel is cut with
    the pedal released while the governor asks for nothing (above idle) and at the redline.  Running below
    ``stall_rpm`` the engine stalls; it restarts only after the key has been off.
    """

    def __init__(self, p: EngineParams, dt: float, *, running: bool = True) -> None:
        self.p = p
        self.dt = dt
        self.running = running
        self.stalled = False
        self.limiting = False
        self.boost = 0.0                       # 0..1, the turbo's state
        self.idle_int = 0.0                    # the idle governor's integral [N m]
        n = round(p.combustion_delay / dt)          # the torque of step k comes out at step k + n
        self.delay: deque[float] = deque([0.0] * (n + 1), maxlen=n + 1)

    def settle(self, omega: float, torque: float, *, pedal_released: bool) -> float:
        """Start in the steady state that delivers ``torque`` [N m] at ``omega`` [rad/s]; return its pedal.

        With ``pedal_released`` the idle governor delivers it (``omega`` must be the idle speed); otherwise
        the pedal does.  The turbo's boost, the governor's integral and the combustion delay line take their
        steady values.

        Raises
        ------
        ParameterError
            If no pedal in [idle_pedal, 1] (or no governor torque >= 0) delivers the torque there.
        """
        p = self.p
        tmin, tmax = self.drag(omega), p.map_max(omega)
        span = max(tmax - tmin, 1e-9)
        rpm = omega / RPM
        if pedal_released:
            if abs(rpm - p.idle_rpm) > 1.0 or torque < tmin:
                msg = (f"engine: with the pedal released the idle governor holds {p.idle_rpm:.0f} rpm, "
                       f"not {torque:.1f} N m at {rpm:.0f} rpm")
                raise ParameterError(msg)
            self.idle_int, pedal, want = torque - tmin, 0.0, (torque - tmin) / span
        else:
            pedal = want = (torque - tmin) / span
            if not p.idle_pedal <= pedal <= 1.0:
                msg = (f"engine: {torque:.1f} N m at {rpm:.0f} rpm needs the pedal at {pedal:.2f}, outside "
                       f"[{p.idle_pedal}, 1]; choose another start speed or gear")
                raise ParameterError(msg)
        self.boost = min(1.0, max(0.0, want))
        n = self.delay.maxlen or 1
        self.delay = deque([torque] * n, maxlen=n)
        return pedal

    def drag(self, omega: float) -> float:
        """The engine's drag [N m] at ``omega`` [rad/s] (:meth:`EngineParams.drag`)."""
        return self.p.drag(omega)

    def step(self, pedal: float, omega: float, key: bool) -> float:
        """One step: pedal in [0, 1], engine speed [rad/s], key on/off -> torque setpoint [N m]."""
        p = self.p
        rpm = omega / RPM
        starter = 0.0
        if not key:
            self.running = self.stalled = False
        elif self.running and rpm < p.stall_rpm:
            self.running, self.stalled = False, True
        elif not self.running and not self.stalled:
            starter = p.starter_torque                        # cranking
            if rpm >= p.firing_rpm:
                self.running = True
        if self.running:
            torque = self._running_torque(pedal, omega)
        else:
            torque = self.drag(omega) + starter
        self.delay.append(torque)
        return self.delay[0]

    def _running_torque(self, pedal: float, omega: float) -> float:
        p, dt = self.p, self.dt
        rpm = omega / RPM
        if rpm > p.redline_rpm:
            self.limiting = True
        elif rpm < p.redline_rpm - p.redline_band_rpm:
            self.limiting = False
        tmin, tmax = self.drag(omega), p.map_max(omega)
        span = max(tmax - tmin, 1e-9)
        err = p.idle_rpm * RPM - omega
        released = pedal < p.idle_pedal
        if released:
            self.idle_int = max(0.0, self.idle_int + p.idle_ki * err * dt)
        governor = max(0.0, p.idle_kp * err + self.idle_int)
        demand = min(tmax, tmin + max(pedal * span, governor))
        # the turbo: the boosted share of the torque follows the demand with a first-order lag
        want = min(1.0, max(0.0, (demand - tmin) / span))
        self.boost += (want - self.boost) * (min(1.0, dt / p.turbo_lag) if p.turbo_lag > 0 else 1.0)
        available = tmin + ((1.0 - p.turbo_fraction) + p.turbo_fraction * self.boost) * span
        cut = self.limiting or (released and governor <= 0.0)   # fuel cut-off, redline
        return tmin if cut else min(demand, available)
