"""Excitation signals of the bench tests (Sect. 3.3 and 5): logarithmic chirps, steps, delayed steps.

Every excitation is a function of time [s] and returns the signal in its own unit (N m for a torque,
rad/s for a speed reference).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from pipeline.errors import ParameterError


@dataclass(frozen=True, slots=True)
class LogChirp:
    """``mean + amplitude * sin(phi(t))`` with the logarithmic frequency law of Eq. (11).

    f(t) = f0 (f1/f0)^(t/t1) is the *instantaneous* frequency [Hz]: the phase is its integral,
    phi(t) = 2 pi f0 t1 ((f1/f0)^(t/t1) - 1) / ln(f1/f0).  (Eq. 10, 14 and 15 print sin(2 pi f(t) t); taken
    literally that sweeps an instantaneous frequency of f(t) (1 + t ln(f1/f0)/t1), up to ln(f1/f0) + 1
    times f1 at t1, so the integral form is used.)  Before ``t_start`` and after ``t_start + t1`` the
    signal holds its mean.

    With a ``profile`` of (frequency [Hz], relative amplitude) points the amplitude follows the
    instantaneous frequency, ``amplitude * interp(log f(t))`` (a shaped chirp: strong where the driveline
    is insensitive, gentle across the resonances that would reverse the shaft torques).

    Attributes
    ----------
    f0, f1 : float
        Start and end frequency [Hz], 0 < f0 != f1.
    t1 : float
        Sweep duration [s].
    mean, amplitude : float
        Offset and amplitude in the signal's unit.
    t_start : float
        Start of the sweep [s].
    """

    f0: float
    f1: float
    t1: float
    mean: float = 0.0
    amplitude: float = 1.0
    t_start: float = 0.0
    profile: tuple[tuple[float, float], ...] = ()

    def __post_init__(self) -> None:
        if self.profile:
            fr = [p[0] for p in self.profile]
            if any(b <= a for a, b in itertools.pairwise(fr)) or min(fr) <= 0:
                msg = "chirp: the amplitude profile needs increasing frequencies > 0 Hz"
                raise ParameterError(msg)
        if not (self.f0 > 0 and self.f1 > 0 and self.f0 != self.f1):
            msg = f"chirp: need 0 < f0 != f1, got f0={self.f0}, f1={self.f1}"
            raise ParameterError(msg)
        if not self.t1 > 0:
            msg = f"chirp: duration t1 must be > 0 s, got {self.t1}"
            raise ParameterError(msg)

    def phase(self, t: np.ndarray) -> np.ndarray:
        """Phase phi(t) [rad] (0 outside the sweep window).

        Parameters
        ----------
        t : (n,) ndarray
            Times [s].

        Returns
        -------
        (n,) ndarray
            [rad]
        """
        tau = np.clip(np.asarray(t, dtype=float) - self.t_start, 0.0, self.t1)
        r = math.log(self.f1 / self.f0)
        return 2.0 * np.pi * self.f0 * self.t1 / r * np.expm1(r * tau / self.t1)

    def frequency(self, t: np.ndarray) -> np.ndarray:
        """Instantaneous frequency f(t) [Hz] inside the sweep (Eq. 11).

        Parameters
        ----------
        t : (n,) ndarray
            Times [s] inside the sweep.

        Returns
        -------
        (n,) ndarray
            [Hz]
        """
        tau = np.clip(np.asarray(t, dtype=float) - self.t_start, 0.0, self.t1)
        return self.f0 * (self.f1 / self.f0) ** (tau / self.t1)

    def __call__(self, t: np.ndarray) -> np.ndarray:
        """Signal value at times ``t`` [s]."""
        t = np.asarray(t, dtype=float)
        inside = (t >= self.t_start) & (t <= self.t_start + self.t1)
        amp = self.amplitude * self.envelope(self.frequency(t)) if self.profile else self.amplitude
        return self.mean + amp * np.where(inside, np.sin(self.phase(t)), 0.0)

    def envelope(self, freq: np.ndarray) -> np.ndarray:
        """Relative amplitude at instantaneous frequencies ``freq`` [Hz] (1 without a profile).

        Parameters
        ----------
        freq : (n,) ndarray
            Instantaneous frequencies [Hz].

        Returns
        -------
        (n,) ndarray
            The amplitude relative to the chirp's (dimensionless).
        """
        if not self.profile:
            return np.ones(np.shape(freq))
        fr = np.log([p[0] for p in self.profile])
        return np.interp(np.log(freq), fr, [p[1] for p in self.profile])


@dataclass(frozen=True, slots=True)
class Step:
    """``initial`` before ``t_step`` [s], ``initial + height`` from then on (a delayed step when t_step > 0)."""

    t_step: float
    height: float
    initial: float = 0.0

    def __call__(self, t: np.ndarray) -> np.ndarray:
        """Signal value at times ``t`` [s]."""
        t = np.asarray(t, dtype=float)
        return self.initial + np.where(t >= self.t_step, self.height, 0.0)


@dataclass(frozen=True, slots=True)
class Constant:
    """A constant signal (e.g. the preload torque)."""

    value: float = 0.0

    def __call__(self, t: np.ndarray) -> np.ndarray:
        """Signal value at times ``t`` [s]."""
        return np.full(np.shape(t), float(self.value))


Excitation = LogChirp | Step | Constant


def excitation_entry(signal: str, ex: Excitation) -> dict[str, Any]:
    """The manifest form of an excitation (a ``[[tests.excitation]]`` table, ``docs/raw-format.md``).

    Parameters
    ----------
    signal : str
        The excited signal (``T1``, ``T6``, ``w_ref``).
    ex : Excitation
        The excitation.

    Returns
    -------
    dict
        The table's keys and values (SI: N m, rad/s, s, Hz).
    """
    if isinstance(ex, LogChirp):
        out: dict[str, Any] = {"signal": signal, "type": "log_chirp", "f0_hz": ex.f0, "f1_hz": ex.f1,
                               "t1_s": ex.t1, "t_start_s": ex.t_start, "mean": ex.mean, "amplitude": ex.amplitude}
        if ex.profile:
            out["profile"] = [list(p) for p in ex.profile]
        return out
    if isinstance(ex, Step):
        return {"signal": signal, "type": "step", "t_step_s": ex.t_step, "initial": ex.initial,
                "height": ex.height}
    return {"signal": signal, "type": "constant", "value": ex.value}


def excitation_from_entry(d: dict[str, Any], *, where: str = "excitation") -> Excitation:
    """The excitation of a manifest ``[[tests.excitation]]`` table (the inverse of :func:`excitation_entry`).

    Parameters
    ----------
    d : dict
        The table.
    where : str
        Where it is, for the error messages.

    Returns
    -------
    Excitation

    Raises
    ------
    ParameterError
        An unknown ``type``, a missing key or a value of the wrong type, naming ``where`` and the key.
    """
    kind = d.get("type")
    keys = {"log_chirp": ("f0_hz", "f1_hz", "t1_s"), "step": ("t_step_s", "height"), "constant": ("value",)}
    if kind not in keys:
        msg = f"{where}: unknown excitation type {kind!r}; expected one of {', '.join(keys)}"
        raise ParameterError(msg)
    for k in keys[kind]:
        if not isinstance(d.get(k), int | float) or isinstance(d.get(k), bool):
            msg = f"{where}: {kind} needs a number {k!r}, got {d.get(k)!r}"
            raise ParameterError(msg)
    if kind == "log_chirp":
        profile = tuple((float(a), float(b)) for a, b in d.get("profile", []))
        return LogChirp(float(d["f0_hz"]), float(d["f1_hz"]), float(d["t1_s"]), mean=float(d.get("mean", 0.0)),
                        amplitude=float(d.get("amplitude", 1.0)), t_start=float(d.get("t_start_s", 0.0)),
                        profile=profile)
    if kind == "step":
        return Step(float(d["t_step_s"]), float(d["height"]), float(d.get("initial", 0.0)))
    return Constant(float(d["value"]))


def find_excitation(entry: dict[str, Any], signal: str, kind: str) -> dict[str, Any] | None:
    """The test entry's excitation of ``signal`` of type ``kind`` (``log_chirp``, ``step``, ...), if any.

    Parameters
    ----------
    entry : dict
        A test's manifest entry.
    signal : str
        The signal.
    kind : str
        The excitation's ``type``.

    Returns
    -------
    dict or None
        The ``[[tests.excitation]]`` table.
    """
    return next((e for e in entry.get("excitation", []) if e.get("signal") == signal and e.get("type") == kind),
                None)
