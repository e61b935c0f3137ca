"""The bench with the engine and vehicle models in the loop (Fig. 4), and the manoeuvres of Sect. 2.2.

The HiL software runs at the drive's rate: every step it reads the engine speed (EM1) and the MT output
torque (the wheel torque), steps the engine and vehicle models, and hands the M1 torque setpoint and the
M2 speed reference to the drives.  Between two steps the 14-state bench with M2's PID (and the states of
the drive model, :mod:`pipeline.model.drive`, its delay as a Pade approximant; a sampled drive one of its
periods per step, :mod:`pipeline.model.sampled`) is advanced exactly (its ZOH discretisation), with the
identified damping acting on the vibration and the driveline's losses as torques held over the step
(:mod:`pipeline.hil.plant`); the MT backlash, if any, switches between the contact and free-flight
discretisations at the steps.  Every manoeuvre starts in equilibrium at its start speed.  The loop over
drive steps is the HiL itself (a real-time loop of nonlinear models), not a loop over a signal that could
be vectorised.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pipeline.errors import ParameterError
from pipeline.hil.models import RPM, Engine, EngineParams, Vehicle, VehicleParams, road_load
from pipeline.hil.plant import LossParams, large_signal_open_loop, torque_columns
from pipeline.model.drive import Drive
from pipeline.model.params import BenchParameters, Gains, GearPair, stage_values
from pipeline.model.sampled import DiscreteLoop, discrete_loop, steady_motion
from pipeline.model.statespace import StateSpace, close_speed_loop, closed_loop_columns, m2_torque_rows
from pipeline.signals.benchtest import _flank_force, steady_state
from pipeline.signals.simulate import zoh


@dataclass(frozen=True)
class Phase:
    """A phase of a manoeuvre from time ``t`` [s]: the pedal it moves to (over ``ramp`` s) and the key.

    ``pedal=None`` leaves the pedal where it was; in the first phase it is the pedal that holds the start
    speed (a cruise).  A first phase with ``pedal=0`` starts at idle, held by the idle governor.
    """

    t: float
    label: str
    pedal: float | None = None
    ramp: float = 0.0
    key: bool = True


@dataclass(frozen=True)
class Maneuver:
    """A manoeuvre: its phases, the engine speed at t = 0 [rpm] and the duration [s].

    ``neutral``: the DCT's clutches are open (the engine turns on its own, the vehicle stands still).
    ``engine_running``: whether the engine runs at t = 0 (otherwise it stands, at 0 rpm).
    ``after_limiter``: end this many seconds [s] after the redline limiter first cuts the fuel (``duration`` is
    then the longest it runs: in a high gear the engine takes long to get there); None: run ``duration``.
    """

    name: str
    duration: float
    start_rpm: float
    phases: tuple[Phase, ...]
    neutral: bool = False
    engine_running: bool = True
    description: str = ""
    after_limiter: float | None = None

    def __post_init__(self) -> None:
        if not self.phases or self.phases[0].t != 0.0:
            msg = f"manoeuvre {self.name!r}: the first phase must start at t = 0"
            raise ParameterError(msg)
        if any(b.t < a.t for a, b in zip(self.phases, self.phases[1:], strict=False)):
            msg = f"manoeuvre {self.name!r}: the phases must be in time order"
            raise ParameterError(msg)

    def pedal(self, t: float, hold: float) -> float:
        """The pedal [0..1] at ``t`` [s], with ``hold`` the first phase's pedal."""
        value = hold if self.phases[0].pedal is None else self.phases[0].pedal
        for ph in self.phases[1:]:
            if t < ph.t or ph.pedal is None:
                continue
            if ph.ramp > 0 and t < ph.t + ph.ramp:
                value += (ph.pedal - value) * (t - ph.t) / ph.ramp
            else:
                value = ph.pedal
        return value

    def key(self, t: float) -> bool:
        """The ignition key at ``t`` [s]."""
        return next(ph.key for ph in reversed(self.phases) if ph.t <= t)


def maneuvers(engine: EngineParams) -> dict[str, Maneuver]:
    """The default manoeuvres of Sect. 2.2 (start speeds in the engine's speed range, any gear)."""
    idle = engine.idle_rpm
    return {
        "start-up": Maneuver("start-up", 10.0, idle, (
            Phase(0.0, "idle", 0.0), Phase(1.0, "pull away", 0.3, ramp=2.0)),
            description="from idle in gear (the governor holds it), the pedal ramps to 30 % over 2 s"),
        "tip-in": Maneuver("tip-in", 6.0, 1500.0, (
            Phase(0.0, "cruise"), Phase(2.0, "tip-in", 0.8, ramp=0.05)),
            description="cruising at 1500 rpm, the pedal steps to 80 % at 2 s"),
        "tip-out": Maneuver("tip-out", 20.0, 1500.0, (
            Phase(0.0, "cruise"), Phase(1.0, "load", 0.5, ramp=0.2), Phase(2.5, "tip-out", 0.0, ramp=0.05)),
            description="cruising at 1500 rpm, 50 % pedal at 1 s, released at 2.5 s: fuel cut-off, engine braking "
                        "down to idle, where the governor takes over"),
        "run-up": Maneuver("run-up", 60.0, 1500.0, (
            Phase(0.0, "cruise"), Phase(0.5, "full load", 1.0, ramp=0.1)), after_limiter=2.0,
            description="cruising at 1500 rpm, full load from 0.5 s until 2 s on the redline limiter (60 s at "
                        "most: in a high gear the road load holds the engine below the redline)"),
        "coast-down": Maneuver("coast-down", 12.0, 3000.0, (
            Phase(0.0, "cruise"), Phase(1.0, "foot off", 0.0, ramp=0.05)),
            description="cruising at 3000 rpm, foot off at 1 s: coasting with fuel cut off"),
        "engine-start": Maneuver("engine-start", 4.0, 0.0, (
            Phase(0.0, "key off", 0.0, key=False), Phase(0.5, "key on", key=True)),
            neutral=True, engine_running=False,
            description="standing in neutral, key on at 0.5 s: the starter cranks until the engine fires, then idle"),
        "engine-stop": Maneuver("engine-stop", 5.0, idle, (
            Phase(0.0, "idle", 0.0), Phase(1.0, "key off", key=False)),
            neutral=True,
            description="standing in neutral at idle, key off at 1 s: the engine's drag stops it"),
    }


#: The manoeuvres :func:`maneuvers` defines, in order.
MANEUVER_NAMES = ("start-up", "tip-in", "tip-out", "run-up", "coast-down", "engine-start", "engine-stop")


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
    running: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))   # the engine runs
    losses: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))     # (N, 2): DCT, MT loss torques [N m]
    phases: tuple[tuple[float, str], ...] = ()                               # (start [s], label)


class _Plant:
    """The bench's discretised loop for one configuration, and what the HiL reads from its state."""

    def __init__(self, params: BenchParameters, gears: GearPair, gains: Gains, losses: LossParams,
                 dt: float, backlash: float, neutral: bool, drive: Drive | None = None) -> None:
        sv = stage_values(params, gears)
        self.sv, self.params, self.losses, self.neutral = sv, params, losses, neutral
        self.half = 0.5 * backlash
        # inputs: T1, theta_ref, omega_ref, alpha_ref, the contact flank (+1/-1), the DCT and MT losses
        extra = np.column_stack([_flank_force(params, sv.tau2, 12, None) * (params.k_GB2 * self.half),
                                 torque_columns(params, (1, 5))])
        ol = large_signal_open_loop(params, gears, dct_engaged=not neutral)
        self.loop: DiscreteLoop | None = None
        #: how far ahead the reference angle held over a step is taken (its ramp's mean there); a sampled
        #: drive reads it at its instant
        self.ref_lead = 0.5
        if drive is not None and drive.sampled:
            self._sampled(params, gears, gains, drive, dt, backlash, neutral, ol, extra)
            return
        cl = close_speed_loop(ol, gains, drive)
        self.n = cl.n_states
        self.A, self.B = cl.A, np.column_stack([cl.B, closed_loop_columns(ol, gains, drive, extra)])
        self.Ad, self.Bd = zoh(self.A, self.B, dt)
        if backlash > 0:
            free = large_signal_open_loop(params, gears, mt_contact=False, dct_engaged=not neutral)
            cols = closed_loop_columns(free, gains, drive, extra)
            cols[:, 0] = 0.0                             # no flank in contact
            fl = close_speed_loop(free, gains, drive)
            self.Ad0, self.Bd0 = zoh(fl.A, np.column_stack([fl.B, cols]), dt)
        self.F, self.G = m2_torque_rows(ol, gains, drive)
        self.twist = np.zeros(self.n)
        self.twist[4], self.twist[5] = 1.0, -1.0 / sv.tau2

    def _sampled(self, params: BenchParameters, gears: GearPair, gains: Gains, drive: Drive, dt: float,
                 backlash: float, neutral: bool, ol: StateSpace, extra: np.ndarray) -> None:
        """The loop through a sampled drive, one drive period per HiL step (:mod:`pipeline.model.sampled`)."""
        if abs(drive.sample_time_s * (1.0 / dt) - 1.0) > 1e-9:
            msg = (f"hil: a sampled drive (sample_time_s = {drive.sample_time_s:g}) runs the HiL at its own rate: "
                   f"give --rate {1.0 / drive.sample_time_s:g}")
            raise ParameterError(msg)
        self.ref_lead = 0.0
        self.loop = discrete_loop(params, gears, gains, drive, 1, ol=ol, held=extra)
        if backlash > 0:
            free = large_signal_open_loop(params, gears, mt_contact=False, dct_engaged=not neutral)
            cols = extra.copy()
            cols[:, 0] = 0.0                             # no flank in contact
            self.loop0 = discrete_loop(params, gears, gains, drive, 1, ol=free, held=cols)
        self.n = self.loop.Phi.shape[0]
        self.twist = np.zeros(self.n)
        self.twist[4], self.twist[5] = 1.0, -1.0 / self.sv.tau2

    @staticmethod
    def _lift(u: np.ndarray) -> np.ndarray:
        """A sampled loop's inputs from the HiL's: theta_ref, omega_ref, T1, the flank, the losses."""
        return np.array([u[1], u[2], u[0], u[4], u[5], u[6]])

    def steady(self, u0: np.ndarray, u1: np.ndarray) -> np.ndarray:
        """The state of the steady motion under u0 + u1 t (HiL inputs, :meth:`step`'s order)."""
        if self.loop is None:
            return steady_state(self.A, self.B, u0, u1)[0]
        return steady_motion(self.loop, self._lift(u0), self._lift(u1) * self.loop.T)

    def torque(self, x: np.ndarray, u: np.ndarray) -> float:
        """The torque M2 applies at state ``x`` with the step's inputs ``u`` [N m]."""
        if self.loop is None:
            return float(self.F @ x + self.G @ u[:4])
        return float(self.loop.F[0] @ x + self.loop.G[0] @ self._lift(u))

    def contact(self, x: np.ndarray) -> tuple[int, float]:
        """The MT contact (+1, 0, -1) and the MT output torque [N m] at state ``x``."""
        delta = float(x @ self.twist)
        h = self.half
        reg = 1 if delta > h else (-1 if delta < -h else (0 if h > 0 else (1 if delta >= 0 else -1)))
        return reg, (self.params.k_GB2 * (delta - reg * h) if reg != 0 else 0.0)

    def loss_torques(self, x: np.ndarray, wheel_torque: float) -> tuple[float, float]:
        """The DCT's loss on theta2 and the MT's on theta6 [N m] at state ``x``."""
        sv = self.sv
        t_dct = 0.0 if self.neutral else sv.k_GB1 / sv.tau1 * (float(x[1]) / sv.tau1 - float(x[2]))
        return (self.losses.loss(float(x[7]), t_dct, dct=True),
                self.losses.loss(float(x[11]), wheel_torque / sv.tau2, dct=False))

    def step(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The state one drive step on; ``u`` = [T1, theta_ref, omega_ref, alpha_ref, contact, DCT and MT losses]."""
        if self.loop is not None:
            loop = self.loop0 if u[4] == 0.0 else self.loop
            return loop.Phi @ x + loop.B @ self._lift(u)
        if u[4] == 0.0:
            return self.Ad0 @ x + self.Bd0 @ u
        return self.Ad @ x + self.Bd @ u


def _cruise(plant: _Plant, w_ref: float, target_wheel_torque: float) -> tuple[np.ndarray, float, np.ndarray]:
    """The steady state at M2 speed ``w_ref`` [rad/s] where the MT output torque is the target [N m].

    The engine torque T1 is affine in the state's steady solution for given losses; the losses depend on
    that state, so the two are iterated to a fixed point (the losses are a few per cent of the torque).
    """
    u1 = np.array([0.0, w_ref, 0.0, 0.0, 0.0, 0.0, 0.0])

    def solve(T1: float, loss: np.ndarray) -> np.ndarray:
        return plant.steady(np.array([T1, 0.0, w_ref, 0.0, 0.0, *loss]), u1)

    loss = np.zeros(2)
    for _ in range(50):
        x_a = solve(0.0, loss)
        x_b = solve(1.0, loss) - x_a
        T1 = (target_wheel_torque - plant.params.k_GB2 * float(x_a @ plant.twist)) / (
            plant.params.k_GB2 * float(x_b @ plant.twist))
        x = x_a + T1 * x_b
        new = np.array(plant.loss_torques(x, target_wheel_torque))
        if np.max(np.abs(new - loss)) < 1e-10:
            break
        loss = new
    return x, T1, new


def _neutral_state(plant: _Plant, omega_e: float) -> tuple[np.ndarray, float, np.ndarray]:
    """The steady state in neutral with the engine side at ``omega_e`` [rad/s] and the vehicle at rest."""
    x = np.zeros(plant.n)
    x[6] = x[7] = omega_e
    loss = np.array(plant.loss_torques(x, 0.0))
    T1 = -float(loss[0])                       # the engine holds its speed against the DCT's spin loss
    x[0] = T1 / plant.params.k_DMF             # the DMF's static twist
    return x, T1, loss


#: The highest HiL rate [Hz]: a drive's speed loop runs at 1-20 kHz, and the HiL steps one at a time.
MAX_RATE_HZ = 100_000.0


def simulate_hil(params: BenchParameters, gears: GearPair, gains: Gains, vehicle: VehicleParams,
                 engine: EngineParams, man: Maneuver, *, losses: LossParams | None = None, rate: float = 1000.0,
                 backlash: float = 0.0, drive: Drive | None = None) -> HilResult:
    """Run a manoeuvre with the engine and vehicle models closing the loop around the bench.

    ``drive``: the M2 drive around the PID (:mod:`pipeline.model.drive`; None: the ideal drive of Eq. 6).

    Raises
    ------
    ParameterError
        A rate or duration <= 0, or a start speed the engine cannot hold in that gear.
    """
    if not (0 < rate <= MAX_RATE_HZ) or man.duration <= 0:
        msg = (f"hil: the rate must be in (0, {MAX_RATE_HZ:g}] Hz (a drive's loop) and the duration > 0, got "
               f"{rate:g} Hz")
        raise ParameterError(msg)
    losses = LossParams() if losses is None else losses
    dt = 1.0 / rate
    plant = _Plant(params, gears, gains, losses, dt, backlash, man.neutral, drive)
    eng = Engine(engine, dt, running=man.engine_running)
    veh, x, hold = _start(plant, eng, vehicle, man, backlash)
    return _run(plant, eng, veh, man, x, hold, round(man.duration * rate), dt, vehicle.wheel_radius)


def _start(plant: _Plant, eng: Engine, vehicle: VehicleParams, man: Maneuver, backlash: float
           ) -> tuple[Vehicle, np.ndarray, float]:
    """The vehicle, the bench's state (14, more with a drive) and the engine's holding pedal (0-1) at the start."""
    sv = plant.sv
    omega_e = man.start_rpm * RPM if man.engine_running else 0.0
    v0 = 0.0 if man.neutral else omega_e / sv.tau1 * vehicle.wheel_radius
    veh = Vehicle(vehicle, v0)
    if man.neutral:
        x, T1_0, _ = _neutral_state(plant, omega_e)
    else:
        x, T1_0, _ = _cruise(plant, veh.m2_speed(sv.tau2), float(road_load(v0, vehicle)) * vehicle.wheel_radius)
    if man.engine_running:
        hold = eng.settle(omega_e, T1_0, pedal_released=man.phases[0].pedal == 0.0)
    else:
        hold = 0.0
        if abs(T1_0) > 1e-9:
            msg = f"manoeuvre {man.name!r}: a stopped engine cannot start in gear at speed"
            raise ParameterError(msg)
    if backlash > 0:
        side = 1.0 if x @ plant.twist >= 0 else -1.0
        x[:5] += side * plant.half * np.array([sv.tau1, sv.tau1, 1.0, 1.0, 1.0])
    return veh, x, hold


def _run(plant: _Plant, eng: Engine, veh: Vehicle, man: Maneuver, x: np.ndarray, hold: float, n: int, dt: float,
         wheel_radius: float) -> HilResult:
    """``n`` steps of ``dt`` [s] of the bench, the engine and the vehicle in the loop, from the state ``x``."""
    sv = plant.sv
    names = ("pedal", "key", "T1", "T6", "Tw", "v", "wref", "contact", "running")
    out = np.empty((n, len(names)))
    X = np.empty((n, plant.n))
    L = np.empty((n, 2))
    w_ref = veh.m2_speed(sv.tau2)
    th_ref, w_prev = 0.0, w_ref
    u = np.zeros(7)                  # T1, theta_ref, omega_ref, alpha_ref, contact, DCT and MT losses
    act = sv.tau2 / wheel_radius
    limiter_at: float | None = None
    end = n
    for k in range(n):
        if k == end:
            break
        t = k * dt
        reg, Tw = plant.contact(x)
        l_dct, l_mt = plant.loss_torques(x, Tw)
        pedal, key = man.pedal(t, hold), man.key(t)
        T1 = eng.step(pedal, float(x[6]), key)
        veh.step(Tw, dt, actual_speed=float(x[11]) / act)
        w_ref = veh.m2_speed(sv.tau2)
        # the reference angle held over the step is the ramp's mean there (held at its start it would lag
        # by half a step, and Ki times that lag is a torque that no equilibrium has)
        u[:] = (T1, th_ref + plant.ref_lead * w_ref * dt, w_ref, (w_ref - w_prev) / dt, reg, l_dct, l_mt)
        th_ref += w_ref * dt
        w_prev = w_ref
        X[k] = x
        L[k] = (l_dct, l_mt)
        out[k] = (pedal, key, T1, plant.torque(x, u), Tw, veh.v, w_ref, reg, eng.running)
        x = plant.step(x, u)
        if limiter_at is None and eng.limiting:
            limiter_at = t
            if man.after_limiter is not None:
                end = min(n, k + 1 + round(man.after_limiter / dt))
    n = min(n, end)
    out, X, L = out[:n], X[:n], L[:n]
    out_d = {name: out[:, i] for i, name in enumerate(names)}
    phases = tuple((ph.t, ph.label) for ph in man.phases)
    if limiter_at is not None:
        phases = (*phases, (limiter_at, "limiter"))
    return HilResult(t=np.arange(n) * dt, pedal=out_d["pedal"], key=out_d["key"], T1=out_d["T1"], T6=out_d["T6"],
                     wheel_torque=out_d["Tw"], v=out_d["v"], omega_ref=out_d["wref"], theta=X[:, :6],
                     omega=X[:, 6:12], contact=out_d["contact"].astype(np.int8),
                     running=out_d["running"].astype(bool), losses=L, phases=phases)


def describe(r: HilResult) -> str:
    """One line of what a run did: engine speed, vehicle speed and the torques (rpm, km/h, N m)."""
    rpm = r.omega[:, 0] / RPM
    limiter = next((f"; the redline limiter cut in at {t:.2f} s" for t, label in r.phases if label == "limiter"), "")
    return (f"engine {rpm[0]:.0f} -> {rpm[-1]:.0f} rpm (range {rpm.min():.0f}-{rpm.max():.0f}){limiter}, vehicle "
            f"{r.v[0] * 3.6:.1f} -> {r.v[-1] * 3.6:.1f} km/h, engine torque {r.T1.min():.0f} to {r.T1.max():.0f} N m, "
            f"wheel torque {r.wheel_torque.min():.0f} to {r.wheel_torque.max():.0f} N m")
