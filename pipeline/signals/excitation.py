"""Excitation signals of the bench tests (Sect. 3.3 and 5): logarithmic chirps, steps, delayed steps.

Every excitation is a function of time [s] and returns the signal in its own unit (N m for a torque,
rad/s for a speed reference).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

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

    def __post_init__(self) -> None:
        if not (self.f0 > 0 and self.f1 > 0 and self.f0 != self.f1):
            msg = f"chirp: need 0 < f0 != f1, got f0={self.f0}, f1={self.f1}"
            raise ParameterError(msg)
        if not self.t1 > 0:
            msg = f"chirp: duration t1 must be > 0 s, got {self.t1}"
            raise ParameterError(msg)

    def phase(self, t: np.ndarray) -> np.ndarray:
        """Phase phi(t) [rad] (0 outside the sweep window)."""
        tau = np.clip(np.asarray(t, dtype=float) - self.t_start, 0.0, self.t1)
        r = math.log(self.f1 / self.f0)
        return 2.0 * np.pi * self.f0 * self.t1 / r * np.expm1(r * tau / self.t1)

    def frequency(self, t: np.ndarray) -> np.ndarray:
        """Instantaneous frequency f(t) [Hz] inside the sweep (Eq. 11)."""
        tau = np.clip(np.asarray(t, dtype=float) - self.t_start, 0.0, self.t1)
        return self.f0 * (self.f1 / self.f0) ** (tau / self.t1)

    def __call__(self, t: np.ndarray) -> np.ndarray:
        """Signal value at times ``t`` [s]."""
        t = np.asarray(t, dtype=float)
        inside = (t >= self.t_start) & (t <= self.t_start + self.t1)
        return self.mean + self.amplitude * np.where(inside, np.sin(self.phase(t)), 0.0)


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
