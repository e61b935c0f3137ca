"""The M2 drive as it is: torque lag, computation delay, speed filter, set-point weights, reference filter.

Eq. 6 of the paper is an ideal continuous PID whose torque acts on M2 at once.  A real drive's current loop
lags the PID's command, its speed loop computes with a delay, its speed measurement is filtered, it may
weight the set-point in the P and D terms, and it may filter the speed command.  With the drive's
responses (``s = j omega``)

- ``D(s) = exp(-s delay_s) / (1 + s torque_lag_s)``: the applied torque behind the PID's command;
- ``M(s) = 1 / (1 + s speed_filter_s)``: the fed-back speed (and its angle and acceleration) behind omega6;
- ``R(s) = 1 / (1 + s reference_filter_s)``: the filtered speed command;

the torque of M2 is

    T6 = D (C_ref omega_ref - C_fb M omega6),
    C_fb  = Kp + Ki/s + Kd s/(tF s + 1)                              (Eq. 6 on the measurement),
    C_ref = (b Kp + c Kd s/(tF s + 1)) R + (Ki/s) (R, or 1 if theta_ref integrates the raw command),

with ``b = setpoint_weight_p`` and ``c = setpoint_weight_d``: (1, 1) is Eq. 6, (0, 1) puts the P term on the
measurement (PI-D), (0, 0) both P and D (I-PD).  Every key defaults to the ideal drive, so that a bench
without a ``[drive]`` section gives exactly what Eq. 6 gives.

The delay is evaluated exactly in the frequency domain (``exp(-j omega delay_s)``, no Padé
approximation: the FRFs and the requirement metrics); a state space (the time responses, the modes) holds
it as a Padé approximant of order 6 (:data:`pipeline.model.statespace.PADE_ORDER`), which every output that
uses it says.

A sampled speed loop (``sample_time_s`` > 0) computes Eq. 6 at t_k = k T from the samples of theta6, omega6
and the reference, applies the command ``delay_s`` later and holds it over T (zero-order hold); the speed
filter and the prefilter are then digital, the derivative a backward difference
(:func:`pipeline.model.frf.sampled_terms`).  Its FRFs and requirement metrics are exact (the response's
fundamental, :class:`pipeline.model.frf.PulseForm`), and so are its time responses and modes at the
sample instants (:mod:`pipeline.model.sampled`, which the simulated tests of ``synth``, the fit's
estimator correction, ``plan`` and the HiL run); the continuous state space of Eq. 9 does not hold it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from pipeline.errors import ParameterError

#: What each key of a ``[drive]`` section means, with its unit (``docs/model.md``, ``benchcal model --help``).
DRIVE_KEYS: dict[str, str] = {
    "torque_lag_s": "first-order lag of the applied torque behind the PID's command (current loop) [s]",
    "delay_s": "computation delay of the speed loop [s]",
    "speed_filter_s": "first-order filter of the fed-back speed [s]",
    "setpoint_weight_p": "set-point weight b of the P term (1: Eq. 6; 0: P on the measurement) [-]",
    "setpoint_weight_d": "set-point weight c of the D term (1: Eq. 6; 0: D on the measurement) [-]",
    "reference_filter_s": "first-order prefilter of the speed reference [s]",
    "reference_integrates": "what theta_ref integrates: 'filtered' (the prefiltered command) or 'raw'",
    "sample_time_s": "sample time of a discrete speed loop (zero-order hold; 0: continuous) [s]",
}

#: The drive's time constants [s] (each >= 0; the ones ``fit --drive-params`` can estimate).
DRIVE_TIME_CONSTANTS: tuple[str, ...] = ("torque_lag_s", "delay_s", "speed_filter_s", "reference_filter_s")


@dataclass(frozen=True)
class Drive:
    """The M2 drive around the PID of Eq. 6 (module doc); the defaults are the ideal drive of the paper.

    Attributes
    ----------
    torque_lag_s : float
        Time constant of the applied torque's first-order lag [s], >= 0.
    delay_s : float
        Computation delay [s], >= 0.
    speed_filter_s : float
        Time constant of the fed-back speed's first-order filter [s], >= 0.
    setpoint_weight_p, setpoint_weight_d : float
        Set-point weights b and c [-], in [0, 1].
    reference_filter_s : float
        Time constant of the speed reference's first-order prefilter [s], >= 0.
    reference_integrates : {"filtered", "raw"}
        Whether theta_ref integrates the prefiltered command or the raw one.
    sample_time_s : float
        Sample time of a discrete speed loop [s], >= 0 (0: continuous).
    """

    torque_lag_s: float = 0.0
    delay_s: float = 0.0
    speed_filter_s: float = 0.0
    setpoint_weight_p: float = 1.0
    setpoint_weight_d: float = 1.0
    reference_filter_s: float = 0.0
    reference_integrates: str = "filtered"
    sample_time_s: float = 0.0

    def __post_init__(self) -> None:
        """Check every key (a one-line error naming it); whole numbers are kept as floats."""
        for key in (*DRIVE_TIME_CONSTANTS, "sample_time_s"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v < 0:
                msg = f"drive {key!r}: expected a finite number of seconds >= 0, got {v!r}"
                raise ParameterError(msg)
            object.__setattr__(self, key, float(v))
        for key in ("setpoint_weight_p", "setpoint_weight_d"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, int | float) or not 0.0 <= v <= 1.0:
                msg = f"drive {key!r}: expected a number in [0, 1], got {v!r}"
                raise ParameterError(msg)
            object.__setattr__(self, key, float(v))
        if self.reference_integrates not in ("filtered", "raw"):
            msg = f"drive 'reference_integrates': expected 'filtered' or 'raw', got {self.reference_integrates!r}"
            raise ParameterError(msg)

    @property
    def ideal(self) -> bool:
        """Whether this is the ideal drive of Eq. 6 (every key at its default)."""
        return self == IDEAL

    @property
    def exact_in_time(self) -> bool:
        """Whether its time responses are exact: a sampled loop's, or a continuous one's without a delay.

        A continuous loop's delay is a Padé approximant in the state space.
        """
        return self.sampled or self.delay_s == 0.0

    @property
    def sampled(self) -> bool:
        """Whether the speed loop runs discretely (``sample_time_s`` > 0)."""
        return self.sample_time_s > 0.0

    def delay_samples(self) -> tuple[int, float]:
        """A sampled loop's delay as whole samples and the rest: delay_s = ell T + d, 0 <= d < T.

        Returns
        -------
        ell : int
        d : float
            [s]
        """
        T = self.sample_time_s
        ell = math.floor(self.delay_s / T + 1e-12)
        return ell, max(self.delay_s - ell * T, 0.0)

    @classmethod
    def from_mapping(cls, table: Mapping[str, Any], source: str = "drive") -> Drive:
        """A drive from a ``[drive]`` table; an unknown key is refused by name."""
        if not isinstance(table, Mapping):
            msg = f"{source}: [drive] must be a table of {', '.join(DRIVE_KEYS)}"
            raise ParameterError(msg)
        for key in table:
            if key not in DRIVE_KEYS:
                msg = f"{source}: unknown drive key {key!r} (expected {', '.join(DRIVE_KEYS)})"
                raise ParameterError(msg)
        try:
            return cls(**dict(table))
        except ParameterError as err:
            msg = f"{source}: {err}"
            raise ParameterError(msg) from None

    def to_mapping(self) -> dict[str, Any]:
        """The keys that differ from the ideal drive (an empty mapping for it)."""
        return {k: v for k, v in asdict(self).items() if v != getattr(IDEAL, k)}

    def describe(self) -> str:
        """One line: what the drive adds to Eq. 6, or "ideal (Eq. 6)"."""
        m = self.to_mapping()
        return "ideal (Eq. 6)" if not m else ", ".join(f"{k} = {v:g}" if isinstance(v, float) else f"{k} = {v}"
                                                        for k, v in m.items())

    def responses(self, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``D``, ``M``, ``R`` (module doc) at angular frequencies ``omega`` [rad/s], each of its shape."""
        jw = 1j * np.asarray(omega, dtype=float)
        D = np.exp(-jw * self.delay_s) / (1.0 + jw * self.torque_lag_s)
        M = 1.0 / (1.0 + jw * self.speed_filter_s)
        R = 1.0 / (1.0 + jw * self.reference_filter_s)
        return D, M, R


#: The ideal drive of Eq. 6.
IDEAL = Drive()
