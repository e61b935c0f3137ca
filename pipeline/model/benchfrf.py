"""FRFs of a described bench (``docs/bench-format.md``): the open loop, and the loop of its speed-controlled motor.

The open loop is M q'' + C q' + K q = E u from the builder (:meth:`pipeline.model.bench.Bench.mck`), its
outputs every body's speed (a body behind a gear through its row of the gear map), its inputs the motors'
torques.  The closed loop is the paper's (Eq. 6-9, 12-13) for any bench: the speed-controlled motor's
drive runs the PID on its own body's speed, through the drive model (:func:`pipeline.model.frf.loop_terms`),
so that with P the open loop's FRF, s the controlled motor's input and b its body,

    reference tracking  y / omega_ref = P[y, s] C_ref / (1 + P[b, s] C_fb),
    disturbance         y / T_d       = P[y, d] - P[y, s] C_fb P[b, d] / (1 + P[b, s] C_fb),

for every body y and every torque-controlled motor d.  The tracking FRFs are reduced to the controlled
body's shaft (each times the ratio of the controlled body's rigid-body speed to its own), so that they all
tend to 1 at low frequency: for the paper's bench G6_RST and G4_RST = tau2 omega4 / omega_ref (Eq. 12);
the disturbance FRFs are the bodies' own speeds, G4_DR and G6_DR (Eq. 13).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from pipeline.errors import ConfigError
from pipeline.model.bench import Assembly, Bench, Motor, reduction
from pipeline.model.drive import IDEAL, Drive
from pipeline.model.frf import check_freq, freqresp, loop_terms
from pipeline.model.params import Gains

if TYPE_CHECKING:
    from pipeline.model.frf import Plant
    from pipeline.model.statespace import StateSpace
    from pipeline.model.timeresp import StepResponse, StepScenario


@dataclass(frozen=True)
class BenchFRF:
    """FRFs of a described bench on a frequency grid.

    Attributes
    ----------
    freq : (k,) ndarray
        Frequencies [Hz].
    H : (n_out, n_in, k) complex ndarray
        The responses: speeds [rad/s] over torques [N m] (``(rad/s)/(N m)``), or over the speed reference
        (dimensionless).
    outputs : tuple of str
        ``w_BODY`` per row (a body's speed).
    inputs : tuple of str
        The motors' torque inputs (or ``w_ref``) per column.
    """

    freq: np.ndarray
    H: np.ndarray
    outputs: tuple[str, ...]
    inputs: tuple[str, ...]


def speed_state_space(assembly: Assembly) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The state space x = [q, q'] of an assembly, its outputs every body's speed, its inputs the motors'.

    Parameters
    ----------
    assembly : Assembly
        From :meth:`pipeline.model.bench.Bench.mck`.

    Returns
    -------
    A, B, C, D : ndarray
        (2n, 2n) [1/s], (2n, n_motors), (n_bodies, 2n), (n_bodies, n_motors).
    """
    n = assembly.M.shape[0]
    Minv = np.linalg.inv(assembly.M)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-Minv @ assembly.K, -Minv @ assembly.C]])
    B = np.vstack([np.zeros_like(assembly.E), Minv @ assembly.E])
    C = np.hstack([np.zeros_like(assembly.rows), assembly.rows])
    return A, B, C, np.zeros((C.shape[0], B.shape[1]))


def open_loop_frf(bench: Bench, freq_hz: np.ndarray, chosen: Mapping[str, str] | None = None,
                  values: Mapping[str, Any] | None = None) -> BenchFRF:
    """Every body's speed over every motor's torque, the loop open (both motors torque-controlled).

    Parameters
    ----------
    bench : Bench
        The bench.
    freq_hz : (k,) ndarray
        Frequencies [Hz] > 0.
    chosen : mapping, optional
        Stage -> gear label.
    values : mapping, optional
        Parameter values that replace the description's.

    Returns
    -------
    BenchFRF
        ``H`` (n_bodies, n_motors, k) [(rad/s)/(N m)].
    """
    return _open_loop(bench, bench.mck(chosen, values), freq_hz)


def _open_loop(bench: Bench, a: Assembly, freq_hz: np.ndarray) -> BenchFRF:
    f = check_freq(freq_hz)
    H = freqresp(*speed_state_space(a), f)
    return BenchFRF(f, H, tuple(f"w_{b}" for b in a.bodies), tuple(m.input for m in bench.motors))


def closed_loop_frfs(bench: Bench, freq_hz: np.ndarray, gains: Gains | np.ndarray, drive: Drive = IDEAL,
                     chosen: Mapping[str, str] | None = None, values: Mapping[str, Any] | None = None
                     ) -> tuple[BenchFRF, BenchFRF]:
    """The reference-tracking and the disturbance-rejection FRFs with the speed-controlled motor's PID.

    Parameters
    ----------
    bench : Bench
        The bench; exactly one of its motors is speed-controlled.
    freq_hz : (k,) ndarray
        Frequencies [Hz] > 0.
    gains : Gains or (n_sets, 4) array_like
        The PID: Kp [N m/(rad/s)], Ki [N m/rad], Kd [N m/(rad/s^2)], tF [s]; or rows of them, evaluated
        together (the open loop once, the loop algebra vectorised over the sets).
    drive : Drive
        The drive around the PID (its lag, delay and filters; a sampled speed loop is not supported here).
    chosen : mapping, optional
        Stage -> gear label.
    values : mapping, optional
        Parameter values that replace the description's.

    Returns
    -------
    rst : BenchFRF
        ``H`` (n_bodies, 1, k): each body's speed reduced to the controlled body's shaft over omega_ref
        ((n_bodies, 1, n_sets, k) for rows of gains).
    dr : BenchFRF
        ``H`` (n_bodies, n_torque_motors, k) [(rad/s)/(N m)]: each body's speed over each torque-controlled
        motor's torque ((n_bodies, n_torque_motors, n_sets, k) for rows of gains).

    Raises
    ------
    ConfigError
        No speed-controlled motor, or more than one; a sampled drive.
    """
    s = _speed_motor(bench, drive)
    a = bench.mck(chosen, values)
    ol = _open_loop(bench, a, freq_hz)
    b = a.bodies.index(bench.motors[s].body)
    c_fb, c_ref = loop_terms(gains, 2.0 * np.pi * ol.freq, drive)     # (k,) or (n_sets, k)
    P = ol.H if c_fb.ndim == 1 else ol.H[:, :, None, :]              # (n_bodies, n_motors, [1,] k)
    den = 1.0 + P[b, s] * c_fb
    red = _body_reduction(bench, a).reshape((-1,) + (1,) * c_fb.ndim)
    rst = (red / red[b]) * P[:, s] * c_ref / den
    torque = [i for i, m in enumerate(bench.motors) if m.control == "torque"]
    dr = np.stack([P[:, d] - P[:, s] * c_fb * P[b, d] / den for d in torque], axis=1) if torque \
        else np.zeros((P.shape[0], 0, *c_fb.shape), dtype=complex)
    return (BenchFRF(ol.freq, rst[:, None], ol.outputs, ("w_ref",)),
            BenchFRF(ol.freq, dr, ol.outputs, tuple(bench.motors[i].input for i in torque)))


#: A choice of a described bench's gears, hashable: (stage, gear label) pairs.
Selection = tuple[tuple[str, str], ...]


@dataclass(frozen=True)
class StageGears:
    """A described bench's selection of gears in the place of the paper's gear pair (the tuning's ``pairs``).

    Attributes
    ----------
    selection : Selection
        (stage, gear label) pairs; ``()`` for a bench without stages.
    """

    selection: Selection = ()

    def __str__(self) -> str:
        """``g1=3 g2=4``, or ``default`` for a bench without stages."""
        return " ".join(f"{s}={g}" for s, g in self.selection) or "default"


def bench_response(bench: Bench, loop: str, inp: str, outputs: tuple[str, ...], chosen: Mapping[str, str] | None,
                   gains: Gains | None, freq_hz: np.ndarray, values: Mapping[str, Any] | None = None,
                   drive: Drive = IDEAL) -> np.ndarray:
    """The model FRF of body speeds ``outputs`` to ``inp`` on a described bench, as a test measures it.

    The counterpart of :func:`pipeline.model.responses.model_response` for any bench: the speeds are the
    bodies' own (not reduced to a shaft), so that an encoder's FRF is compared with its body's.  The open
    loop is solved in second-order form per frequency (Z = K - w^2 M + j w C, P = j w R Z^-1 E, R the bodies'
    rows; equal to :func:`open_loop_frf`'s state space to round-off), the closed loop by the loop algebra of
    :func:`closed_loop_frfs`.

    Parameters
    ----------
    bench : Bench
        The bench.
    loop : {"open", "closed"}
        Every motor torque-controlled, or the speed-controlled motor's PID closed around its body.
    inp : str
        A motor's torque input (``T_load``) [N m]; in the closed loop a torque-controlled motor's, or
        ``w_ref`` [rad/s].
    outputs : tuple of str
        ``w_BODY`` speeds [rad/s].
    chosen : mapping or None
        Stage -> gear label.
    gains : Gains or None
        The PID; required in the closed loop.
    freq_hz : (k,) ndarray
        Frequencies [Hz] > 0.
    values : mapping, optional
        Parameter values that replace the description's.
    drive : Drive
        The drive around the PID (continuous).

    Returns
    -------
    (n_out, k) complex ndarray
        (rad/s)/(N m), or (rad/s)/(rad/s) over ``w_ref``.

    Raises
    ------
    ConfigError
        An unknown loop, input or output, or a closed loop without gains.
    """
    a = bench.mck(chosen, values)
    w = 2.0 * np.pi * check_freq(freq_hz)
    _, _, P = _second_order(a, w)
    rows = _output_rows(bench, outputs)
    return np.stack([_measured(bench, a, P, P[:, y], loop, inp, gains, w, drive) for y in rows])


def bench_response_sensitivity(bench: Bench, loop: str, inp: str, output: str, chosen: Mapping[str, str] | None,
                               gains: Gains | None, freq_hz: np.ndarray, names: tuple[str, ...],
                               values: Mapping[str, Any] | None = None, drive: Drive = IDEAL
                               ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`bench_response` of one output and its derivatives with respect to damping parameters.

    C affine in each parameter p (:attr:`~pipeline.model.bench.Bench.affine_damping_names`), the open
    loop's derivative is dP/dp = w^2 R Z^-1 (dC/dp) Z^-1 E; the closed loop's follow from P's by the loop
    algebra (the quotient rule on :func:`closed_loop_frfs`' formulas).

    Parameters
    ----------
    bench, loop, inp, chosen, gains, freq_hz, values, drive
        As :func:`bench_response`.
    output : str
        One ``w_BODY`` speed.
    names : tuple of str
        Damping parameters, each in :attr:`~pipeline.model.bench.Bench.affine_damping_names`.

    Returns
    -------
    H : (k,) complex ndarray
        The response (as :func:`bench_response`).
    dH : (n_names, k) complex ndarray
        dH/dp [response per N m s/rad].

    Raises
    ------
    ConfigError
        A parameter C is not affine in, or what :func:`bench_response` refuses.
    """
    bad = [n for n in names if n not in bench.affine_damping_names]
    if bad:
        msg = f"bench {bench.name!r}: no analytic derivative for {bad[0]!r} (not a damping C is affine in)"
        raise ConfigError(msg)
    a = bench.mck(chosen, values)
    w = 2.0 * np.pi * check_freq(freq_hz)
    Z, ZE, P = _second_order(a, w)
    y = _output_rows(bench, (output,))[0]
    H = _measured(bench, a, P, P[:, y], loop, inp, gains, w, drive)
    s = _speed_motor(bench, drive) if loop == "closed" else 0
    b = a.bodies.index(bench.motors[s].body)
    R = a.rows[[y, b]].T.astype(complex)                                     # the two bodies the loop needs
    RZ = np.swapaxes(np.linalg.solve(np.swapaxes(Z, 1, 2), np.broadcast_to(R, (w.size, *R.shape))), 1, 2)
    dC = bench.damping_derivatives(names, chosen, values)
    dP = (w**2)[None, :, None, None] * ((RZ[None] @ dC[:, None]) @ ZE[None])   # (p, k, [y, b], m)
    if loop == "open":
        return H, dP[:, :, 0, _input_index(bench, tuple(m.input for m in bench.motors), inp)]
    assert gains is not None                       # _measured refused a closed loop without gains
    c_fb, c_ref = loop_terms(gains, w, drive)
    den = 1.0 + P[:, b, s] * c_fb
    dy, db = dP[:, :, 0], dP[:, :, 1]
    if inp == "w_ref":
        return H, c_ref * (dy[..., s] / den - P[:, y, s] * c_fb * db[..., s] / den**2)
    j = _input_index(bench, tuple(m.input for m in bench.motors), inp)
    return H, (dy[..., j] - c_fb * (dy[..., s] * P[:, b, j] + P[:, y, s] * db[..., j]) / den
               + P[:, y, s] * c_fb**2 * P[:, b, j] * db[..., s] / den**2)


def _second_order(a: Assembly, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Z = K - w^2 M + j w C per frequency (k, n, n), Z^-1 E (k, n, m) and P = j w R Z^-1 E (k, n_bodies, m)."""
    Z = a.K[None] - (w**2)[:, None, None] * a.M[None] + 1j * w[:, None, None] * a.C[None]
    ZE = np.linalg.solve(Z, np.broadcast_to(a.E.astype(complex), (w.size, *a.E.shape)))
    return Z, ZE, 1j * w[:, None, None] * (a.rows[None] @ ZE)


def _output_rows(bench: Bench, outputs: tuple[str, ...]) -> list[int]:
    names = tuple(f"w_{b.name}" for b in bench.bodies)
    bad = [o for o in outputs if o not in names]
    if bad:
        msg = f"bench {bench.name!r}: output {bad[0]!r} is not a body's speed ({', '.join(names)})"
        raise ConfigError(msg)
    return [names.index(o) for o in outputs]


def _measured(bench: Bench, a: Assembly, P: np.ndarray, Py: np.ndarray, loop: str, inp: str, gains: Gains | None,
              w: np.ndarray, drive: Drive) -> np.ndarray:
    """One body's FRF to ``inp`` from the open loop P (k, n_bodies, m) and that body's row Py (k, m) of it."""
    motors = tuple(m.input for m in bench.motors)
    if loop == "open":
        return Py[:, _input_index(bench, motors, inp)]
    if loop != "closed" or gains is None:
        msg = f"bench {bench.name!r}: loop {loop!r}: expected 'open', or 'closed' with the drive's gains"
        raise ConfigError(msg)
    s = _speed_motor(bench, drive)
    b = a.bodies.index(bench.motors[s].body)
    c_fb, c_ref = loop_terms(gains, w, drive)
    den = 1.0 + P[:, b, s] * c_fb
    if inp == "w_ref":
        return Py[:, s] * c_ref / den
    torque = tuple(m.input for m in bench.motors if m.control == "torque")
    j = motors.index(torque[_input_index(bench, torque, inp)])
    return Py[:, j] - Py[:, s] * c_fb * P[:, b, j] / den


def _input_index(bench: Bench, inputs: tuple[str, ...], inp: str) -> int:
    if inp not in inputs:
        msg = f"bench {bench.name!r}: input {inp!r}: expected one of {', '.join(inputs) or 'none'} in this loop"
        raise ConfigError(msg)
    return inputs.index(inp)


@dataclass(frozen=True, eq=False)
class BenchModel:
    """A described bench with values for some of its parameters: what the fit varies on any bench.

    The paper's :class:`~pipeline.model.params.BenchParameters` plays this part for Eq. 1; this one holds a
    :class:`~pipeline.model.bench.Bench` and the values that replace its description's (a fit's damping).

    Attributes
    ----------
    bench : Bench
        The description.
    values : dict of str to float
        Parameter values [SI] that replace the description's.
    """

    bench: Bench
    values: dict[str, float] = field(default_factory=dict)

    @property
    def scalar_names(self) -> tuple[str, ...]:
        """The parameters with one number (not one per gear): those a fit may free."""
        return tuple(n for n, v in self.bench.parameters.items() if isinstance(v, int | float))

    def value(self, name: str) -> float:
        """A scalar parameter's value [SI]; ConfigError for an unknown or a per-gear one."""
        if name not in self.scalar_names:
            msg = (f"bench {self.bench.name!r}: no scalar parameter {name!r} "
                   f"({', '.join(self.scalar_names) or 'none'})")
            raise ConfigError(msg)
        return float(self.values.get(name, self.bench.parameters[name]))

    def with_values(self, **values: float) -> BenchModel:
        """The model with ``values`` replacing its own (unknown names refused when it is assembled)."""
        return BenchModel(self.bench, {**self.values, **{k: float(v) for k, v in values.items()}})

    def response(self, loop: str, inp: str, outputs: tuple[str, ...], gears: Selection, gains: Gains | None,
                 freq_hz: np.ndarray, drive: Drive = IDEAL) -> np.ndarray:
        """:func:`bench_response` of this model in the selection ``gears``."""
        return bench_response(self.bench, loop, inp, outputs, dict(gears), gains, freq_hz, self.values, drive)


def rigid_speeds(bench: Bench, chosen: Mapping[str, str] | None = None, values: Mapping[str, Any] | None = None
                 ) -> np.ndarray:
    """Each body's speed [rad/s] when the bench turns rigidly, the controlled motor's body at 1 rad/s.

    Parameters
    ----------
    bench : Bench
        The bench (one speed-controlled motor).
    chosen : mapping, optional
        Stage -> gear label.
    values : mapping, optional
        Parameter values that replace the description's.

    Returns
    -------
    (n_bodies,) ndarray
        In the description's order of the bodies.
    """
    a = bench.mck(chosen, values)
    red = _body_reduction(bench, a)
    return red[a.bodies.index(controlled_motor(bench).body)] / red


def rigid_inertia(bench: Bench, chosen: Mapping[str, str] | None = None, values: Mapping[str, Any] | None = None
                  ) -> float:
    """The bench's inertia [kg m^2] turning rigidly, seen at the controlled motor's body.

    Twice its kinetic energy with the controlled body at 1 rad/s (every body at :func:`rigid_speeds`).

    Parameters
    ----------
    bench : Bench
        The bench (one speed-controlled motor).
    chosen : mapping, optional
        Stage -> gear label.
    values : mapping, optional
        Parameter values that replace the description's.

    Returns
    -------
    float
    """
    a = bench.mck(chosen, values)
    speeds = rigid_speeds(bench, chosen, values)
    q = speeds[[a.bodies.index(c) for c in a.coordinates]]
    return float(q @ a.M @ q)


def _body_reduction(bench: Bench, a: Assembly) -> np.ndarray:
    """Each body's factor to the first body's shaft: its kept coordinate's, over its row's gear factor."""
    red = reduction(bench, a)                            # per kept coordinate
    col = np.argmax(np.abs(a.rows), axis=1)
    return red[col] / a.rows[np.arange(a.rows.shape[0]), col]


def bench_plant(bench: Bench, chosen: Mapping[str, str] | None = None, values: Mapping[str, Any] | None = None,
                drive: Drive = IDEAL) -> Plant:
    """The open loop the speed loop sees, as :func:`pipeline.model.frf.make_plant` gives it for the paper's bench.

    Outputs (the ``[calibration]`` body ``bounded``, the controlled motor's body) and inputs (the
    ``disturbance`` motor's torque, the controlled motor's torque) in the places of the paper's (omega4,
    omega6) and (T1, T6), and the bounded body's reduction to the controlled shaft as ``tau2``: so that the
    Table 2 metrics (:func:`pipeline.model.requirements.requirement_metrics`) hold for any described bench,
    G6 meaning the controlled body and G4 the bounded one; the tuning's search takes it through
    :func:`pipeline.tune.grid.loop_plant`.

    Parameters
    ----------
    bench : Bench
        The bench: one speed-controlled motor, and ``[calibration]`` naming ``bounded`` and ``disturbance``.
    chosen : mapping, optional
        Stage -> gear label.
    values : mapping, optional
        Parameter values that replace the description's.
    drive : Drive
        The drive around the PID (not a sampled one).

    Returns
    -------
    Plant

    Raises
    ------
    ConfigError
        Not one speed-controlled motor, no ``[calibration]``, a sampled drive.
    """
    from pipeline.model.frf import Plant, modal_form

    s = _speed_motor(bench, drive)
    if not bench.bounded or not bench.disturbance:
        msg = (f"bench {bench.name!r}: Table 2's metrics need [calibration] bounded = BODY and disturbance = "
               "MOTOR (docs/bench-format.md)")
        raise ConfigError(msg)
    a = bench.mck(chosen, values)
    A, B, C, D = speed_state_space(a)
    ctrl = a.bodies.index(bench.motors[s].body)
    out = [a.bodies.index(bench.bounded), ctrl]
    inp = [next(i for i, m in enumerate(bench.motors) if m.name == bench.disturbance), s]
    mf = modal_form(A, B[:, inp], C[out], D[np.ix_(out, inp)])
    lam = mf.lam
    osc = lam[(lam.imag > 0) & (np.abs(lam) > 1e-9 * np.max(np.abs(lam)))]
    red = _body_reduction(bench, a)
    return Plant(gears=None, tau2=float(red[out[0]] / red[ctrl]), modal=mf,
                 ol_freq_hz=np.sort(osc.imag / (2.0 * np.pi)), drive=drive)


def controlled_motor(bench: Bench) -> Motor:
    """The bench's one speed-controlled motor (:class:`~pipeline.model.bench.Motor`).

    Parameters
    ----------
    bench : Bench
        The bench.

    Returns
    -------
    Motor

    Raises
    ------
    ConfigError
        None, or more than one.
    """
    return bench.motors[_speed_motor(bench, IDEAL)]


def disturbance_motor(bench: Bench) -> Motor | None:
    """The torque-controlled motor whose torque disturbs the loop: ``[calibration] disturbance``, else the first.

    Parameters
    ----------
    bench : Bench
        The bench.

    Returns
    -------
    Motor or None
        None when no motor is torque-controlled.
    """
    torque = [m for m in bench.motors if m.control == "torque"]
    return next((m for m in torque if m.name == bench.disturbance), torque[0] if torque else None)


def _speed_motor(bench: Bench, drive: Drive) -> int:
    """The index of the bench's one speed-controlled motor (a loop needs exactly one, and a continuous drive)."""
    speed = [i for i, m in enumerate(bench.motors) if m.control == "speed"]
    if len(speed) != 1:
        msg = (f"bench {bench.name!r}: a closed loop needs exactly one speed-controlled motor, got "
               f"{len(speed)} ({', '.join(bench.motors[i].name for i in speed) or 'none'})")
        raise ConfigError(msg)
    if drive.sampled:
        msg = f"bench {bench.name!r}: a sampled speed loop is modelled for the paper's bench only (drive sample_time_s)"
        raise ConfigError(msg)
    return speed[0]


def closed_loop_state_space(bench: Bench, gains: Gains, chosen: Mapping[str, str] | None = None,
                            values: Mapping[str, Any] | None = None) -> StateSpace:
    """Eq. 9 for any described bench: the speed-controlled motor's PID (Eq. 6-7) closed around its body.

    T_s = Kp (omega_ref - omega_b) + Ki (theta_ref - theta_b) + Kd (alpha_ref_F - alpha_b_F), the derivative
    band-limited by tF on both the body's acceleration and the reference's, as
    :func:`pipeline.model.statespace.close_speed_loop` has it for the paper's bench (the ideal drive of Eq. 6).

    Parameters
    ----------
    bench : Bench
        The bench (one speed-controlled motor).
    gains : Gains
        The PID.
    chosen : mapping, optional
        Stage -> gear label.
    values : mapping, optional
        Parameter values that replace the description's.

    Returns
    -------
    StateSpace
        States ``theta_C``, ``omega_C`` per kept coordinate C, then ``alpha_F`` and ``alpha_ref_F``; inputs
        each torque-controlled motor's torque, then ``theta_ref``, ``omega_ref``, ``alpha_ref``; every state
        an output.  For ``paper-dct-mt`` the matrices are Eq. 9's.
    """
    from pipeline.model.statespace import StateSpace

    s = _speed_motor(bench, IDEAL)
    a = bench.mck(chosen, values)
    A, B, _, _ = speed_state_space(a)
    n2 = A.shape[0]
    row = a.rows[a.bodies.index(bench.motors[s].body)]
    c_th, c_w = np.concatenate([row, np.zeros_like(row)]), np.concatenate([np.zeros_like(row), row])
    torque = [i for i, m in enumerate(bench.motors) if m.control == "torque"]
    k = len(torque)
    F = np.zeros(n2 + 2)
    F[:n2] = -gains.kp * c_w - gains.ki * c_th
    F[n2], F[n2 + 1] = -gains.kd, gains.kd
    G = np.zeros(k + 3)
    G[k], G[k + 1] = gains.ki, gains.kp                      # theta_ref, omega_ref
    Acl, Bcl = np.zeros((n2 + 2, n2 + 2)), np.zeros((n2 + 2, k + 3))
    Acl[:n2, :n2] = A
    Acl[:n2, :] += np.outer(B[:, s], F)
    Bcl[:n2, :k] = B[:, torque]
    Bcl[:n2, :] += np.outer(B[:, s], G)
    Acl[n2, :] = c_w @ Acl[:n2, :] / gains.tf                 # the body's acceleration, band-limited
    Acl[n2, n2] -= 1.0 / gains.tf
    Bcl[n2, :] = c_w @ Bcl[:n2, :] / gains.tf
    Acl[n2 + 1, n2 + 1] = -1.0 / gains.tf
    Bcl[n2 + 1, k + 2] = 1.0 / gains.tf
    states = (*(f"theta_{c}" for c in a.coordinates), *(f"omega_{c}" for c in a.coordinates), "alpha_F", "alpha_ref_F")
    inputs = (*(bench.motors[i].input for i in torque), "theta_ref", "omega_ref", "alpha_ref")
    return StateSpace(Acl, Bcl, np.eye(n2 + 2), np.zeros((n2 + 2, k + 3)), states, inputs, states)


def bench_step(bench: Bench, gains: Gains, scenario: StepScenario | None = None,
               chosen: Mapping[str, str] | None = None, values: Mapping[str, Any] | None = None) -> StepResponse:
    """The Fig. 24 scenario on a described bench: a speed-reference step, then the disturbance motor's step.

    Parameters
    ----------
    bench : Bench
        The bench: one speed-controlled motor, a ``[calibration] disturbance`` motor (else its first
        torque-controlled one); the controlled motor's body must keep its own angle (not a gear's output).
    gains : Gains
        The PID.
    scenario : StepScenario, optional
        The steps (default Fig. 24's: 10 rad/s, then 20 N m 2 s later).
    chosen : mapping, optional
        Stage -> gear label.
    values : mapping, optional
        Parameter values that replace the description's.

    Returns
    -------
    StepResponse
        The controlled body's speed [rad/s] against time [s] (in ``omega6``).

    Raises
    ------
    ConfigError
        No torque-controlled motor to step, or a controlled body behind a gear.
    """
    from pipeline.model.timeresp import StepScenario, step_of

    sys = closed_loop_state_space(bench, gains, chosen, values)
    dist = disturbance_motor(bench)
    if dist is None:
        msg = f"bench {bench.name!r}: the Fig. 24 scenario steps a torque-controlled motor, and it has none"
        raise ConfigError(msg)
    body = controlled_motor(bench).body
    if f"omega_{body}" not in sys.states:
        msg = f"bench {bench.name!r}: the controlled body {body!r} sits behind a gear (give it its own angle)"
        raise ConfigError(msg)
    return step_of(sys, f"omega_{body}", dist.input, scenario or StepScenario())
