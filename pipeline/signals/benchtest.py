"""Simulation of the bench's tests around an operating point, linear or with MT backlash.

A test starts from the steady state of its operating point (the mean speed and the preload torque), so
that it shows no start-up transient, and is simulated with the inputs held over each sample (ZOH).  With
``backlash > 0`` the MT stage spring (k_GB2) has a dead band of that total clearance [rad]: inside it the
teeth lose contact and carry no torque (Sect. 5, Fig. 27).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from pipeline.errors import ParameterError
from pipeline.model.drive import Drive
from pipeline.model.params import BenchParameters, Gains, GearPair, entry_gains, stage_values
from pipeline.model.statespace import (
    StateSpace,
    closed_loop,
    closed_loop_columns,
    m2_torque_rows,
    mck,
    open_loop,
    pid_torque,
)
from pipeline.records import TestRecord
from pipeline.signals.disturbance import ProcessNoise
from pipeline.signals.excitation import excitation_from_entry
from pipeline.signals.simulate import Regime, simulate, simulate_deadband


@dataclass(frozen=True, eq=False)
class TestSimulation:
    """Time histories of one simulated test (SI units).

    Attributes
    ----------
    t : (N,) ndarray
        Sample times [s], uniform.
    theta, omega : (N, 6) ndarray
        Angles [rad] and speeds [rad/s] of the six inertias.
    T1, T6 : (N,) ndarray
        Torques applied by M1 and M2 [N m].
    omega_ref : (N,) ndarray or None
        M2 speed reference [rad/s] (closed loop only).
    T_GB2 : (N,) ndarray
        Torque in the MT stage spring [N m] (zero while the teeth are inside the backlash).
    T_SA2 : (N,) ndarray
        Torque in half shaft SA2, entering the MT [N m].
    contact : (N,) int8 ndarray
        MT teeth contact: +1 drive flank, -1 coast flank, 0 inside the clearance.
    """

    t: np.ndarray
    theta: np.ndarray
    omega: np.ndarray
    T1: np.ndarray
    T6: np.ndarray
    omega_ref: np.ndarray | None
    T_GB2: np.ndarray
    T_SA2: np.ndarray
    contact: np.ndarray


def steady_state(A: np.ndarray, B: np.ndarray, u0: np.ndarray, u1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """x(t) = x0 + x1 t, the response of dx/dt = A x + B u to u(t) = u0 + u1 t that has no transient.

    Solves A x1 + B u1 = 0 and A x0 + B u0 = x1 jointly (least squares where A is singular, as with the
    open loop's rigid-body mode).

    Parameters
    ----------
    A : (n, n) ndarray
        State matrix.
    B : (n, m) ndarray
        Input matrix.
    u0, u1 : (m,) ndarray
        The input's value at t = 0 and its slope [per s].

    Returns
    -------
    x0 : (n,) ndarray
    x1 : (n,) ndarray
        The state's slope [per s].

    Raises
    ------
    ParameterError
        If no such steady state exists (e.g. an open-loop torque imbalance with no damping to ground).
    """
    n = A.shape[0]
    if np.linalg.cond(A) < 1e12:                       # the closed loop: A is regular
        x1 = -np.linalg.solve(A, B @ u1)
        x0 = np.linalg.solve(A, x1 - B @ u0)
        return x0, x1
    M = np.block([[A, -np.eye(n)], [np.zeros((n, n)), A]])
    rhs = -np.concatenate([B @ u0, B @ u1])
    sol, *_ = np.linalg.lstsq(M, rhs, rcond=None)
    for _ in range(3):                                 # iterative refinement of the residual
        sol += np.linalg.lstsq(M, rhs - M @ sol, rcond=None)[0]
    if np.linalg.norm(M @ sol - rhs) > 1e-8 * max(1.0, float(np.linalg.norm(rhs))):
        msg = "operating point: the inputs admit no steady state (torques out of balance)"
        raise ParameterError(msg)
    return sol[:n], sol[n:]


def open_loop_balance_T6(params: BenchParameters, gears: GearPair, omega6: float, T1: float) -> float:
    """M2 torque [N m] that holds the open-loop bench at M2 speed ``omega6`` [rad/s] against ``T1`` [N m].

    At a steady rigid rotation the torques balance the damping to ground: r^T E u = r^T C r omega,
    with r the rigid-body shape.

    Parameters
    ----------
    params : BenchParameters
        The bench.
    gears : GearPair
        The gear pair.
    omega6 : float
        [rad/s]
    T1 : float
        [N m]

    Returns
    -------
    float
        [N m]
    """
    m = mck(params, gears)
    r = np.array([m.tau1, m.tau1, 1.0, 1.0, 1.0, m.tau2]) / m.tau2    # theta6 = 1
    return float((r @ m.C @ r * omega6 - r[0] * T1) / r[5])


def _flank_force(params: BenchParameters, tau2: float, n: int, tf: float | None) -> np.ndarray:
    """State-derivative offset of the positive contact flank per unit of k_GB2 b/2 (the dead band's shift).

    On the flank the spring torque is k (delta - b/2) instead of k delta: the equations gain the force
    +k b/2 along the twist vector a = [0, 0, 0, 0, 1, -1/tau2], i.e. the accelerations M^-1 a k b/2.
    """
    f = np.zeros(n)
    f[10] = 1.0 / params.I5
    f[11] = -1.0 / (tau2 * params.I6)
    if tf is not None:
        f[12] = f[11] / tf           # the filtered acceleration of theta6 sees it too
    return f


def _check_times(t: np.ndarray) -> float:
    """The sample interval [s] of uniform sample times ``t`` (at least 2)."""
    if t.size < 2:
        msg = "t: a test needs at least 2 samples"
        raise ParameterError(msg)
    dt = float(t[1] - t[0])
    if not np.allclose(np.diff(t), dt, rtol=1e-9, atol=1e-12):
        msg = "t: sample times must be uniform"
        raise ParameterError(msg)
    return dt


def reference_angle(w_ref: np.ndarray, dt: float) -> np.ndarray:
    """theta_ref: the speed reference's running integral to each sample instant (trapezoidal), as a drive keeps it.

    Parameters
    ----------
    w_ref : (N,) ndarray
        Speed reference samples [rad/s].
    dt : float
        Sample interval [s].

    Returns
    -------
    (N,) ndarray
        [rad], 0 at the first sample.
    """
    return np.concatenate([[0.0], np.cumsum(0.5 * (w_ref[1:] + w_ref[:-1]) * dt)])


def _inputs(T1: np.ndarray, T6: np.ndarray | None, w_ref: np.ndarray | None, dt: float
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The input samples (N, n_in) and the steady state's inputs u0 and their rate u1.

    Closed loop (``w_ref``): the angle reference is the integral of omega_ref up to each sample instant,
    held like every other input, so that the simulated loop is the model's times the hold's factor
    (zoh_factor).  (Held at its mid-step value instead, it would lead the other inputs by half a sample:
    +0.2 % and +0.06 deg on G6_RST at 10-20 Hz.)  The held ramp of a constant reference lags the ramp by
    half a step on average, so the initial steady state is that of a ramp started half a step back.
    """
    if w_ref is not None:
        th_ref = reference_angle(w_ref, dt)
        a_ref = np.gradient(w_ref, dt)
        u = np.column_stack([T1, th_ref, w_ref, a_ref])
        return u, np.array([T1[0], -0.5 * dt * w_ref[0], w_ref[0], 0.0]), np.array([0.0, w_ref[0], 0.0, 0.0])
    u = np.column_stack([T1, np.broadcast_to(np.asarray(T6, dtype=float), (T1.size,))])
    return u, u[0].copy(), np.zeros(2)


def _states(params: BenchParameters, tau1: float, tau2: float, lin: StateSpace,
            system: Callable[[bool], StateSpace], gains: Gains | None, u: np.ndarray, dt: float, x0: np.ndarray,
            backlash: float, extra: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The states, the MT flank in contact (+1, 0, -1) and the MT torque T_GB2 [N m], linear or with backlash.

    ``extra``: further input columns (the unmeasured torques'), the same in every regime (they enter where
    the motors' torques do, which the teeth's contact does not change); ``u`` holds their inputs last.
    """
    n = lin.n_states
    twist = _twist(tau2, n)
    B = lin.B if extra is None else np.column_stack([lin.B, extra])
    if backlash == 0.0:
        x = simulate(lin.A, B, u, dt, x0)
        return x, np.where(x @ twist >= 0.0, 1, -1).astype(np.int8), params.k_GB2 * (x @ twist)
    free = system(False)
    B_free = free.B if extra is None else np.column_stack([free.B, extra])
    f = _flank_force(params, tau2, n, gains.tf if gains is not None else None) * (params.k_GB2 * 0.5 * backlash)
    regimes = {1: Regime(lin.A, B, f), 0: Regime(free.A, B_free, np.zeros(n)), -1: Regime(lin.A, B, -f)}
    # start on the flank the preload loads: shift the upstream side (theta1..theta5) rigidly by b/2
    side = 1.0 if x0 @ twist >= 0.0 else -1.0
    shift = np.zeros(n)
    shift[:5] = side * 0.5 * backlash * np.array([tau1, tau1, 1.0, 1.0, 1.0])
    x, contact = simulate_deadband(regimes, twist, backlash, u, dt, x0 + shift)
    delta = x @ twist
    return x, contact, params.k_GB2 * (delta - contact * 0.5 * backlash) * (contact != 0)


def _twist(tau2: float, n: int) -> np.ndarray:
    """The row of the MT stage's twist theta5 - theta6/tau2 [rad] over ``n`` states."""
    twist = np.zeros(n)
    twist[4], twist[5] = 1.0, -1.0 / tau2
    return twist


def _unmeasured_columns(lin: StateSpace, params: BenchParameters, gears: GearPair, gains: Gains | None,
                        drive: Drive | None) -> np.ndarray:
    """The input columns (n, 2) of unmeasured torques on M1 and M2 in ``lin`` (the open or the closed loop).

    On M1 a torque enters as T1 does; on M2, in the open loop as T6 does, in the closed loop where the loop
    reads the bench's acceleration too (:func:`pipeline.model.statespace.closed_loop_columns`).
    """
    if gains is None:
        return lin.B[:, :2]
    ol = open_loop(params, gears)
    return np.column_stack([lin.B[:, 0], closed_loop_columns(ol, gains, drive, ol.B[:, 1:2])])


def _check_test_inputs(T6: np.ndarray | None, omega_ref: np.ndarray | None, gains: Gains | None,
                       backlash: float) -> None:
    """Raise ParameterError unless the inputs name one loop (T6, or omega_ref with gains) and backlash >= 0."""
    if backlash < 0:
        msg = f"backlash: the clearance must be >= 0 rad, got {backlash}"
        raise ParameterError(msg)
    closed = omega_ref is not None
    if closed == (T6 is not None) or (closed and gains is None):
        msg = "simulate_test: give either T6 (open loop) or omega_ref and gains (closed loop)"
        raise ParameterError(msg)


def _m2_torque(gains: Gains | None, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """M2's torque [N m] at each sample: the PID's from the states ``x`` (closed loop), else the input's."""
    if gains is None:
        return u[:, 1]
    F, G = pid_torque(gains)
    return x @ F + u @ G


def simulate_test(
    params: BenchParameters, gears: GearPair, t: np.ndarray, T1: np.ndarray, *,
    T6: np.ndarray | None = None, omega_ref: np.ndarray | None = None, gains: Gains | None = None,
    backlash: float = 0.0, drive: Drive | None = None, process: ProcessNoise | None = None,
    rng: np.random.Generator | None = None,
) -> TestSimulation:
    """Simulate one bench test from the steady state of its initial inputs.

    Open loop (``T6`` given): both motor torques are inputs.  Closed loop (``omega_ref`` and ``gains``
    given): M2 runs the speed PID; theta_ref is the running integral of omega_ref (trapezoidal, to each
    sample instant) and alpha_ref its derivative (central differences), as the drive derives them.
    Every input is held over each sample (ZOH), as a digital drive holds its setpoints: seen through the
    samples, the response lags the continuous model by half a sample (1.8 deg at 100 Hz at 10 kHz).

    Parameters
    ----------
    params, gears
        The bench.
    t : (N,) ndarray
        Uniform sample times [s].
    T1 : (N,) ndarray
        M1 torque [N m].
    T6 : (N,) ndarray, optional
        M2 torque [N m] (open loop).
    omega_ref : (N,) ndarray, optional
        M2 speed reference [rad/s] (closed loop).
    gains : Gains, optional
        Drive PID gains (closed loop).
    backlash : float
        Total angular clearance of the MT stage [rad] (0: linear).
    drive : Drive, optional
        The drive around the PID (closed loop; :mod:`pipeline.model.drive`; a continuous loop's delay as the
        state space's Pade approximant, a sampled loop exactly, :func:`_sampled_test`); None: Eq. 6.
    process : ProcessNoise, optional
        Unmeasured torques on M1 and M2 (:mod:`pipeline.signals.disturbance`), drawn with ``rng`` at the
        operating point's speeds: they act on the bodies but are not in the returned ``T1``/``T6`` (what the
        meters see).  None or quiet: none.
    rng : numpy.random.Generator, optional
        For ``process`` (required with it).

    Returns
    -------
    TestSimulation
    """
    driven = drive is not None and not drive.ideal and gains is not None
    if driven and backlash:
        msg = "simulate_test: the MT backlash with a drive model is not modelled yet (give backlash 0 or no drive)"
        raise ParameterError(msg)
    t = np.asarray(t, dtype=float)
    N = t.size
    dt = _check_times(t)
    _check_test_inputs(T6, omega_ref, gains, backlash)
    closed = omega_ref is not None
    sv = stage_values(params, gears)
    T1 = np.broadcast_to(np.asarray(T1, dtype=float), (N,))
    noisy = process is not None and not process.quiet
    if noisy and rng is None:
        msg = "simulate_test: process noise needs a random generator (rng)"
        raise ParameterError(msg)
    if driven and drive is not None and drive.sampled and gains is not None and omega_ref is not None:
        return _sampled_test(params, gears, t, T1, np.broadcast_to(np.asarray(omega_ref, dtype=float), (N,)),
                             gains, drive, process if noisy else None, rng)

    def system(contact: bool) -> StateSpace:
        if gains is not None:
            return closed_loop(params, gears, gains, mt_contact=contact, drive=drive)
        return open_loop(params, gears, mt_contact=contact)

    lin = system(True)
    w_ref = np.broadcast_to(np.asarray(omega_ref, dtype=float), (N,)) if closed else None
    u, u0, u1 = _inputs(T1, T6, w_ref, dt)
    x0, _ = steady_state(lin.A, lin.B, u0, u1)
    if noisy and process is not None and rng is not None:
        d = process.torques(t, (float(x0[6]), float(x0[11])), rng)
        x, contact, T_GB2 = _states(params, sv.tau1, sv.tau2, lin, system, gains, np.column_stack([u, d]), dt, x0,
                                    backlash, _unmeasured_columns(lin, params, gears, gains, drive))
    else:
        x, contact, T_GB2 = _states(params, sv.tau1, sv.tau2, lin, system, gains, u, dt, x0, backlash)
    theta, omega = x[:, :6], x[:, 6:12]
    if driven and gains is not None:
        F, G = m2_torque_rows(open_loop(params, gears), gains, drive)
        T6_out = x @ F + u @ G
    else:
        T6_out = _m2_torque(gains, x, u)
    T_SA2 = params.k_SA2 * (theta[:, 3] - theta[:, 4]) + params.c_SA2 * (omega[:, 3] - omega[:, 4])
    return TestSimulation(t=t, theta=theta, omega=omega, T1=np.array(T1), T6=np.asarray(T6_out),
                          omega_ref=np.array(w_ref) if w_ref is not None else None, T_GB2=T_GB2, T_SA2=T_SA2,
                          contact=contact)


def _sampled_test(params: BenchParameters, gears: GearPair, t: np.ndarray, T1: np.ndarray, w_ref: np.ndarray,
                  gains: Gains, drive: Drive, process: ProcessNoise | None = None,
                  rng: np.random.Generator | None = None) -> TestSimulation:
    """A closed-loop test through a sampled drive (:mod:`pipeline.model.sampled`), from its steady motion.

    The drive samples the reference (theta_ref the integral of omega_ref to each of its instants) every
    ``sample_time_s``, which must be a whole number of the record's samples.  Unmeasured torques
    (``process``): M1's is held over each sample as T1 is, M2's at its mean over each drive period (the
    loop's further held input; the ripple's orders lie far below the drive's rate).
    """
    from pipeline.model.sampled import discrete_loop, ramp_inputs, simulate_sampled, steady_motion

    dt = float(t[1] - t[0])
    n_sub = round(drive.sample_time_s / dt)
    if n_sub < 1 or abs(n_sub * dt - drive.sample_time_s) > 1e-9 * drive.sample_time_s:
        msg = (f"drive sample_time_s = {drive.sample_time_s:g}: a simulated test's sample interval ({dt:g} s) must "
               f"divide it")
        raise ParameterError(msg)
    K = -(-t.size // n_sub)
    pad = K * n_sub - t.size
    th_ref = reference_angle(w_ref, dt)
    th_k = np.pad(th_ref, (0, pad), mode="edge")[::n_sub]
    w_k = np.pad(w_ref, (0, pad), mode="edge")[::n_sub]
    ol = open_loop(params, gears)
    if process is None or rng is None:
        loop = discrete_loop(params, gears, gains, drive, n_sub)
        z0 = steady_motion(loop, *ramp_inputs(loop, float(w_ref[0]), np.full(n_sub, T1[0])))
        x, T6 = simulate_sampled(loop, th_k, w_k, np.pad(T1, (0, pad), mode="edge"), z0)
    else:
        loop = discrete_loop(params, gears, gains, drive, n_sub, held=ol.B[:, 1:2])
        z0 = steady_motion(loop, *ramp_inputs(loop, float(w_ref[0]), np.append(np.full(n_sub, T1[0]), 0.0)))
        speeds = loop.C[0, :, :] @ z0 + loop.D[0] @ np.concatenate([[0.0, w_ref[0]], np.full(n_sub, T1[0]), [0.0]])
        d = np.pad(process.torques(t, (float(speeds[6]), float(speeds[11])), rng), ((0, pad), (0, 0)), mode="edge")
        x, T6 = simulate_sampled(loop, th_k, w_k, np.pad(T1, (0, pad), mode="edge") + d[:, 0], z0,
                                 held=d[:, 1].reshape(K, n_sub).mean(axis=1)[:, None])
    x, T6 = x[:t.size], T6[:t.size]
    theta, omega = x[:, :6], x[:, 6:12]
    tau2 = stage_values(params, gears).tau2
    T_GB2 = params.k_GB2 * (theta[:, 4] - theta[:, 5] / tau2)
    T_SA2 = params.k_SA2 * (theta[:, 3] - theta[:, 4]) + params.c_SA2 * (omega[:, 3] - omega[:, 4])
    return TestSimulation(t=t, theta=theta, omega=omega, T1=np.array(T1), T6=T6, omega_ref=np.array(w_ref),
                          T_GB2=T_GB2, T_SA2=T_SA2, contact=np.where(T_GB2 >= 0.0, 1, -1).astype(np.int8))


def _entry_input(rec: TestRecord, signal: str, t: np.ndarray) -> np.ndarray:
    """The commanded input ``signal`` at ``t``: the manifest's excitation, else the measured signal."""
    entry = next((e for e in rec.entry.get("excitation", []) if e.get("signal") == signal), None)
    if entry is not None:             # the manifest's times count from the test's first sample, not the log's clock
        return excitation_from_entry(entry, where=f"test {rec.test_id!r}: excitation of {signal!r}")(t - rec.t0)
    if signal not in rec.signals:
        msg = f"test {rec.test_id!r}: no excitation of {signal!r} in the manifest and no {signal!r} signal"
        raise ParameterError(msg)
    return np.interp(t, rec.time(), rec.signals[signal].values)


def simulate_record(rec: TestRecord, params: BenchParameters, hold_hz: float | None, drive: Drive | None = None
                    ) -> tuple[TestSimulation, int]:
    """The model's version of an ingested test, simulated.

    The model's version of an ingested test: its inputs (the manifest's excitations, else the measured signals), gears
    and gains, simulated from the steady state with the inputs held at ``hold_hz`` (rounded to a whole multiple m of
    the record's rate; the record's rate without one).

    Returns the simulation and m: ``sim.omega[::m]`` lies on the record's time base.

    Parameters
    ----------
    rec : TestRecord
        The ingested test.
    params : BenchParameters
        The model.
    hold_hz : float or None
        The input hold's rate [Hz].
    drive : Drive, optional
        The drive a closed-loop test ran through (None: the ideal drive of Eq. 6).

    Returns
    -------
    sim : TestSimulation
        The states, torques and speeds at the hold's rate.
    m : int
        The hold's multiple of the record's rate.
    """
    m = max(1, round(hold_hz / rec.fs)) if hold_hz else 1
    t = rec.t0 + np.arange(rec.n * m) / (rec.fs * m)
    gears = GearPair(rec.entry["g1"], rec.entry["g2"])
    T1 = _entry_input(rec, "T1", t)
    gains = entry_gains(rec.entry)
    if gains is None:
        return simulate_test(params, gears, t, T1, T6=_entry_input(rec, "T6", t)), m
    return simulate_test(params, gears, t, T1, omega_ref=_entry_input(rec, "w_ref", t), gains=gains, drive=drive), m
