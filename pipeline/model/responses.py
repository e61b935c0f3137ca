"""The one table of measured FRFs: what each chirp kind measures and the model FRF each estimate is compared with.

The FRF stage, the fit and the validation all name an FRF by its output and input signal and by the loop
it was measured in; :func:`model_response` is the model side of every such pair.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from pipeline.errors import ParameterError
from pipeline.model.drive import IDEAL, Drive
from pipeline.model.frf import closed_loop_frf, freqresp, open_loop_frf, sampled_closed_loop, speed_frf
from pipeline.model.linalg import balanced_eig
from pipeline.model.params import BenchParameters, Gains, GearPair, stage_values
from pipeline.model.statespace import closed_loop, open_loop

#: Loops an FRF can be measured in.
LOOPS = ("open", "closed")
#: Speed signals (outputs of every FRF), w1..w6 = theta1'..theta6' [rad/s].
SPEEDS = tuple(f"w{i}" for i in range(1, 7))


@dataclass(frozen=True)
class ChirpFrfs:
    """The FRFs a chirp kind defines: the loop, the excited input, and its default outputs with their names.

    Attributes
    ----------
    loop : str
        ``"open"`` (M2 torque-driven) or ``"closed"`` (M2 in speed control by the drive PID).
    input : str
        The excited signal: ``T6`` [N m], ``w_ref`` [rad/s] or ``T1`` [N m].
    outputs : tuple of str
        The speeds whose FRF to ``input`` the kind always measures.
    names : tuple of str
        Their names (``w3_T6``: theta3'/T6; ``G6_RST``: theta6'/omega_ref; ``G6_DR``: theta6'/T1).
    """

    loop: str
    input: str
    outputs: tuple[str, ...]
    names: tuple[str, ...]


#: What each chirp kind measures.  A test entry's ``frf_pairs`` adds ``[input, output]`` pairs, named
#: ``<output>_<input>``.
CHIRP_FRFS: dict[str, ChirpFrfs] = {
    "ol_chirp": ChirpFrfs("open", "T6", ("w1", "w3", "w6"), ("w1_T6", "w3_T6", "w6_T6")),
    "rst_chirp": ChirpFrfs("closed", "w_ref", ("w6",), ("G6_RST",)),
    "dr_chirp": ChirpFrfs("closed", "T1", ("w6",), ("G6_DR",)),
}


def model_response(params: BenchParameters, loop: str, inp: str, outputs: tuple[str, ...], gears: GearPair,
                   gains: Gains | None, freq: np.ndarray, drive: Drive = IDEAL) -> np.ndarray:
    """The model FRF of speeds ``outputs`` to ``inp`` in the given loop.

    Parameters
    ----------
    params : BenchParameters
        The bench.
    loop : {"open", "closed"}
        Open loop (Eq. 4: inputs T1, T6) or closed loop with the drive PID (Eq. 9: inputs T1, w_ref).
    inp : str
        ``T1`` or ``T6`` [N m], or ``w_ref`` [rad/s] (closed loop only).
    outputs : tuple of str
        Speeds ``w1``..``w6`` [rad/s].
    gears : GearPair
        The DCT and MT gears.
    gains : Gains or None
        The drive's PID gains; required in the closed loop.
    freq : (n_freq,) ndarray
        Frequencies [Hz]; bins at or below 0 Hz come back NaN.
    drive : Drive
        The drive the closed loop runs through (:mod:`pipeline.model.drive`).

    Returns
    -------
    (n_out, n_freq) complex ndarray
        Output over input, e.g. (rad/s)/(N m) or (rad/s)/(rad/s).

    Raises
    ------
    ParameterError
        An unknown loop, a closed loop without gains, or a signal that is not an input or a speed.
    """
    if loop not in LOOPS:
        msg = f"loop: expected one of {', '.join(LOOPS)}, got {loop!r}"
        raise ParameterError(msg)
    if loop == "closed" and gains is None:
        msg = "a closed-loop FRF needs the drive's gains (kp, ki, kd, tf)"
        raise ParameterError(msg)
    bad = [o for o in outputs if o not in SPEEDS]
    if bad:
        msg = f"output: expected speeds w1..w6, got {bad[0]!r}"
        raise ParameterError(msg)
    f = np.asarray(freq, dtype=float)
    pos = f > 0
    out = np.full((len(outputs), f.size), np.nan + 0j)
    if pos.any():
        out[:, pos] = _response(params, loop, inp, outputs, gears, gains, f[pos], drive)
    return out


def _response(params: BenchParameters, loop: str, inp: str, outputs: tuple[str, ...], gears: GearPair,
              gains: Gains | None, f: np.ndarray, drive: Drive = IDEAL) -> np.ndarray:
    """:func:`model_response` on positive frequencies: the named evaluators where they apply, else a state space."""
    if loop == "open" and inp == "T6" and set(outputs) <= {"w1", "w3", "w6"}:
        frf = open_loop_frf(params, gears, f)
        return np.stack([frf.H[("w1", "w3", "w6").index(o), 0] for o in outputs])
    if loop == "closed" and gains is not None:
        if inp == "w_ref" and set(outputs) == {"w6"}:
            return np.stack([closed_loop_frf(params, gears, gains, f, "rst", drive)["G6_RST"]] * len(outputs))
        if inp == "T1" and set(outputs) <= {"w4", "w6"}:
            frf = closed_loop_frf(params, gears, gains, f, "dr", drive)
            return np.stack([frf[{"w4": "G4_DR", "w6": "G6_DR"}[o]] for o in outputs])
        if drive.sampled:
            rows = np.eye(12)[[6 + SPEEDS.index(o) for o in outputs]]
            return sampled_closed_loop(params, gears, gains, drive, inp, rows, f)
        return speed_frf(closed_loop(params, gears, gains, drive=drive), outputs, inp, f)
    return speed_frf(open_loop(params, gears), outputs, inp, f)


def _input_vector(sys_inputs: tuple[str, ...], inp: str, jw: np.ndarray) -> np.ndarray:
    """The input weights (n_in, n_freq) that make ``inp`` from a state space's inputs (the RST vector for w_ref)."""
    u = np.zeros((len(sys_inputs), jw.size), dtype=complex)
    if inp in sys_inputs:
        u[sys_inputs.index(inp)] = 1.0
        return u
    if inp == "w_ref" and sys_inputs[1:] == ("theta_ref", "omega_ref", "alpha_ref"):
        u[1], u[2], u[3] = 1.0 / jw, 1.0, jw
        return u
    msg = f"input: {inp!r} is not an input of this system ({', '.join(sys_inputs)})"
    raise ParameterError(msg)


#: Parameters that A is affine in, with B, C, D independent of them: their derivative is exact by a unit step.
AFFINE_PREFIXES = ("c", "k")


def _system(params: BenchParameters, loop: str, gears: GearPair, gains: Gains | None, drive: Drive = IDEAL) -> Any:
    if loop == "closed" and gains is not None:
        return closed_loop(params, gears, gains, drive=drive)
    return open_loop(params, gears)


def affine_derivatives(params: BenchParameters, loop: str, gears: GearPair, gains: Gains | None,
                       names: tuple[str, ...], drive: Drive = IDEAL) -> np.ndarray:
    """dA/dp (len(names), n, n) for damping or stiffness parameters: A(p + 1) - A(p), exact since A is affine in p.

    It does not depend on the value of any of them, so a fit computes it once per FRF.

    Parameters
    ----------
    params : BenchParameters
        The bench.
    loop : {"open", "closed"}
        Which state space.
    gears : GearPair
        The gear pair.
    gains : Gains or None
        The drive PID (closed loop).
    names : tuple of str
        Table 1 damping or stiffness symbols.
    drive : Drive
        The drive the closed loop runs through.

    Returns
    -------
    (len(names), n, n) ndarray
        dA/dp per unit of each parameter [SI].
    """
    bad = [n for n in names if not n.startswith(AFFINE_PREFIXES)]
    if bad:
        msg = f"response_sensitivity: {bad[0]!r} is not a damping or stiffness parameter"
        raise ParameterError(msg)
    A = _system(params, loop, gears, gains, drive).A
    if not names:
        return np.zeros((0, *A.shape))
    return np.stack([_system(params.with_values(**{n: getattr(params, n) + 1.0}), loop, gears, gains, drive).A - A
                     for n in names])


def response_sensitivity(params: BenchParameters, loop: str, inp: str, output: str, gears: GearPair,
                         gains: Gains | None, freq: np.ndarray, names: tuple[str, ...],
                         dA: np.ndarray | None = None, drive: Drive = IDEAL) -> tuple[np.ndarray, np.ndarray]:
    """A speed's FRF and its derivatives with respect to damping or stiffness parameters, analytically.

    With H(s) = c (sI - A)^-1 B u(s) and A affine in each parameter p (a damping or stiffness coefficient
    enters A linearly and leaves B, C, D alone; :func:`affine_derivatives`, or ``dA`` when given),

        dH/dp (s) = c (sI - A)^-1 (dA/dp) (sI - A)^-1 B u(s) = sum_kl a_k G_kl b_l(s) / ((s - lam_k)(s - lam_l))

    in the eigenbasis of A (a = c V, b = V^-1 B u, G = V^-1 dA/dp V): one eigendecomposition for every
    parameter and frequency.  ``freq`` [Hz] > 0.

    Parameters
    ----------
    params : BenchParameters
        The bench.
    loop : {"open", "closed"}
        Which state space.
    inp : str
        The input (``T1``, ``T6`` or ``w_ref``).
    output : str
        The speed (``w1`` .. ``w6``).
    gears : GearPair
        The gear pair.
    gains : Gains or None
        The drive PID (closed loop).
    freq : (n_freq,) ndarray
        Frequencies [Hz] > 0.
    names : tuple of str
        Table 1 damping or stiffness symbols.
    dA : ndarray, optional
        :func:`affine_derivatives` for these, when already computed.
    drive : Drive
        The drive the closed loop runs through (a delay as the state space's Padé approximant).

    Returns
    -------
    H : (n_freq,) complex ndarray
    dH : (len(names), n_freq) complex ndarray
        dH/dp per unit of each parameter [SI].
    """
    if loop == "closed" and gains is None:
        msg = "a closed-loop FRF needs the drive's gains (kp, ki, kd, tf)"
        raise ParameterError(msg)
    if dA is None:
        dA = affine_derivatives(params, loop, gears, gains, names, drive)
    sys = _system(params, loop, gears, gains, drive)
    row = sys.states.index("omega" + output[1:])
    jw = 2j * np.pi * np.asarray(freq, dtype=float)
    e = balanced_eig(sys.A)
    W = e.scale[:, None] * e.V                                   # A = W diag(lam) W^-1
    Winv = e.Vinv / e.scale[None, :]
    u = _input_vector(sys.inputs, inp, jw)
    a = sys.C[row] @ W                                           # (n,)
    b = Winv @ (sys.B @ u)                                       # (n, n_f)
    T = 1.0 / (jw[:, None] - e.lam[None, :])                     # (n_f, n)
    aT = a[None, :] * T
    Tb = T * b.T
    H = np.sum(aT * b.T, axis=1) + sys.D[row] @ u
    G = Winv @ dA @ W                                            # (n_p, n, n)
    dH = np.sum(np.matmul(aT[None, :, :], G) * Tb[None, :, :], axis=2)
    return H, dH


def mt_torque_row(params: BenchParameters, gears: GearPair, n_states: int) -> np.ndarray:
    """The output row of the MT stage's torque k_GB2 (theta5 - theta6/tau2) [N m] over a state vector.

    Parameters
    ----------
    params : BenchParameters
        The bench.
    gears : GearPair
        The gear pair.
    n_states : int
        12 (open loop) or 14 (closed loop).

    Returns
    -------
    (n_states,) ndarray
        [N m/rad] over the angles, 0 elsewhere.
    """
    c = np.zeros(n_states)
    c[4], c[5] = params.k_GB2, -params.k_GB2 / stage_values(params, gears).tau2
    return c


def mt_torque_response(params: BenchParameters, loop: str, inp: str, gears: GearPair, gains: Gains | None,
                       freq: np.ndarray, drive: Drive = IDEAL) -> np.ndarray:
    """The MT stage torque's FRF to ``inp`` [N m per unit of the input] at ``freq`` [Hz] > 0.

    Parameters
    ----------
    params : BenchParameters
        The bench.
    loop : {"open", "closed"}
        Which state space.
    inp : str
        ``T1``, ``T6`` or ``w_ref``.
    gears : GearPair
        The gear pair.
    gains : Gains or None
        The drive PID (closed loop).
    freq : (n,) ndarray
        Frequencies [Hz] > 0.
    drive : Drive
        The drive the closed loop runs through (a delay as the state space's Pade approximant).

    Returns
    -------
    (n,) complex ndarray
    """
    f = np.asarray(freq, dtype=float)
    if loop == "closed" and gains is not None and drive.sampled:
        return sampled_closed_loop(params, gears, gains, drive, inp, mt_torque_row(params, gears, 12)[None, :], f)[0]
    sys = _system(params, loop, gears, gains, drive)
    c = mt_torque_row(params, gears, sys.A.shape[0])[None, :]
    G = freqresp(sys.A, sys.B, c, np.zeros((1, sys.B.shape[1])), f)[0]      # (n_in, n_f)
    return np.sum(G * _input_vector(sys.inputs, inp, 2j * np.pi * f), axis=0)
