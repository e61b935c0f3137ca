"""The one table of measured FRFs: what each chirp kind measures and the model FRF each estimate is compared with.

The FRF stage, the fit and the validation all name an FRF by its output and input signal and by the loop
it was measured in; :func:`model_response` is the model side of every such pair.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.errors import ParameterError
from pipeline.model.frf import closed_loop_frf, open_loop_frf, speed_frf
from pipeline.model.params import BenchParameters, Gains, GearPair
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
                   gains: Gains | None, freq: np.ndarray) -> np.ndarray:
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
        out[:, pos] = _response(params, loop, inp, outputs, gears, gains, f[pos])
    return out


def _response(params: BenchParameters, loop: str, inp: str, outputs: tuple[str, ...], gears: GearPair,
              gains: Gains | None, f: np.ndarray) -> np.ndarray:
    """:func:`model_response` on positive frequencies: the named evaluators where they apply, else a state space."""
    if loop == "open" and inp == "T6" and set(outputs) <= {"w1", "w3", "w6"}:
        frf = open_loop_frf(params, gears, f)
        return np.stack([frf.H[("w1", "w3", "w6").index(o), 0] for o in outputs])
    if loop == "closed" and gains is not None:
        if inp == "w_ref" and set(outputs) == {"w6"}:
            return np.stack([closed_loop_frf(params, gears, gains, f, "rst")["G6_RST"]] * len(outputs))
        if inp == "T1" and set(outputs) <= {"w4", "w6"}:
            frf = closed_loop_frf(params, gears, gains, f, "dr")
            return np.stack([frf[{"w4": "G4_DR", "w6": "G6_DR"}[o]] for o in outputs])
        return speed_frf(closed_loop(params, gears, gains), outputs, inp, f)
    return speed_frf(open_loop(params, gears), outputs, inp, f)
