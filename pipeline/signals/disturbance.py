"""Unmeasured torques on the bench: the motors' torque ripple and a load disturbance (process noise).

A motor's air-gap torque is not the torque its drive commands: a permanent-magnet machine adds harmonics of
the rotor's revolution (cogging, the slot and the inverter's harmonics; orders of the mechanical revolution)
and a broadband part (current-loop noise, PWM).  The torque meters see the commanded torque, so that these
torques are *unmeasured* inputs: they move the speeds without showing in T1 or T6, lower the FRFs'
coherence and, in the closed loop, are what the drive's PID rejects.  A load disturbance (a slow random
torque on M2's side: bearing friction that varies, the coupling's own unbalance) adds the low frequencies.

:class:`ProcessNoise` holds the levels (N m rms) and :meth:`ProcessNoise.torques` draws one test's torques on
M1 and M2.  The simulation adds them to the bodies' equations (:func:`pipeline.signals.benchtest.simulate_test`),
not to what the meters measure.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
import scipy.signal

from pipeline.errors import ParameterError

#: The default ripple orders: once per revolution (the rotor's eccentricity and unbalance) and the 6th and
#: 12th electrical harmonics of a machine of 4 pole pairs (24 and 48 per mechanical revolution).
RIPPLE_ORDERS = (1.0, 24.0, 48.0)


@dataclass(frozen=True, slots=True)
class ProcessNoise:
    """The unmeasured torques of the bench's motors and load (every level an rms [N m]; 0 turns a part off).

    The defaults are those of a quiet industrial bench: ripple of about 0.1 % of the motors' rated torque
    of some 200 N m, a broadband part half that, and a slow load torque.

    Attributes
    ----------
    ripple_nm : float
        Each motor's harmonic ripple, all orders together [N m rms], shared equally among the orders.
    ripple_orders : tuple of float
        The orders of the ripple, per mechanical revolution of the motor's rotor.
    broadband_nm : float
        Each motor's broadband torque noise [N m rms], white up to ``broadband_hz``.
    broadband_hz : float
        The broadband part's bandwidth [Hz] (a 2nd-order Butterworth low-pass).
    load_nm : float
        The load disturbance on M2 [N m rms]: white noise through a first-order low-pass at ``load_hz``.
    load_hz : float
        The load disturbance's corner frequency [Hz].
    """

    ripple_nm: float = 0.1
    ripple_orders: tuple[float, ...] = RIPPLE_ORDERS
    broadband_nm: float = 0.05
    broadband_hz: float = 500.0
    load_nm: float = 0.1
    load_hz: float = 1.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "ripple_orders":
                if not v or not all(isinstance(k, int | float) and math.isfinite(k) and k > 0 for k in v):
                    msg = f"process noise ripple_orders: expected orders > 0 per revolution, got {v!r}"
                    raise ParameterError(msg)
                continue
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v < 0:
                msg = f"process noise {f.name}: expected a finite number >= 0, got {v!r}"
                raise ParameterError(msg)
            if f.name.endswith("_hz") and v <= 0:
                msg = f"process noise {f.name}: expected a frequency > 0 Hz, got {v!r}"
                raise ParameterError(msg)

    @property
    def quiet(self) -> bool:
        """Whether every level is 0 (the simulation then draws nothing)."""
        return self.ripple_nm == 0 and self.broadband_nm == 0 and self.load_nm == 0

    @classmethod
    def from_mapping(cls, values: dict[str, Any], where: str) -> ProcessNoise:
        """The process noise of a ``[process]`` table (the defaults for a key not given).

        Parameters
        ----------
        values : dict
            Key -> value, the attributes' names.
        where : str
            The file, for the error messages.

        Returns
        -------
        ProcessNoise

        Raises
        ------
        ParameterError
            On an unknown key or a value out of range.
        """
        if not isinstance(values, dict):
            msg = f"{where}: [process] must be a table"
            raise ParameterError(msg)
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            msg = f"{where}: [process] has unknown key {unknown[0]!r} (expected {', '.join(sorted(known))})"
            raise ParameterError(msg)
        kw = dict(values)
        if "ripple_orders" in kw:
            orders = kw["ripple_orders"]
            kw["ripple_orders"] = tuple(orders) if isinstance(orders, list | tuple) else (orders,)
        try:
            return cls(**kw)
        except ParameterError as e:
            msg = f"{where}: {e}"
        raise ParameterError(msg) from None

    def to_mapping(self) -> dict[str, Any]:
        """The ``[process]`` table of these levels (:meth:`from_mapping`'s inverse)."""
        return {f.name: (list(getattr(self, f.name)) if f.name == "ripple_orders" else getattr(self, f.name))
                for f in fields(self)}

    def torques(self, t: np.ndarray, speeds: tuple[float, float], rng: np.random.Generator) -> np.ndarray:
        """One test's unmeasured torques on M1 and M2 at the sample times ``t``.

        The ripple's phase follows each rotor at its mean speed (the operating point's; a chirp of a few
        rad/s modulates it little), each order with a random phase; the broadband and load parts are
        filtered Gaussian noise scaled to their rms over the test.

        Parameters
        ----------
        t : (N,) ndarray
            Uniform sample times [s].
        speeds : (float, float)
            The mean speeds of M1 and M2 [rad/s].
        rng : numpy.random.Generator
            For the phases and the noise.

        Returns
        -------
        (N, 2) ndarray
            The torques on M1 and M2 [N m].
        """
        t = np.asarray(t, dtype=float)
        n = t.size
        out = np.zeros((n, 2))
        if n < 2 or self.quiet:
            return out
        fs = 1.0 / float(t[1] - t[0])
        orders = np.asarray(self.ripple_orders, dtype=float)
        amp = self.ripple_nm * math.sqrt(2.0 / orders.size)
        for j, omega in enumerate(speeds):
            if self.ripple_nm > 0:
                phase = rng.uniform(0.0, 2.0 * np.pi, orders.size)
                out[:, j] += amp * np.sin(np.outer(t, orders * abs(float(omega))) + phase).sum(axis=1)
            if self.broadband_nm > 0:
                out[:, j] += self.broadband_nm * _coloured(rng, n, _butter(self.broadband_hz, fs))
        if self.load_nm > 0:
            a = math.exp(-2.0 * math.pi * self.load_hz / fs)
            out[:, 1] += self.load_nm * _coloured(rng, n, (np.array([[1.0 - a, 0.0, 0.0, 1.0, -a, 0.0]])))
        return out


#: The ideal bench of the model's own tests: no unmeasured torque.
QUIET = ProcessNoise(ripple_nm=0.0, broadband_nm=0.0, load_nm=0.0)


def _butter(f_hz: float, fs: float) -> np.ndarray:
    """A 2nd-order Butterworth low-pass at ``f_hz`` as second-order sections (all-pass when at or above Nyquist)."""
    if f_hz >= 0.5 * fs:
        return np.array([[1.0, 0.0, 0.0, 1.0, 0.0, 0.0]])
    return np.asarray(scipy.signal.butter(2, f_hz, fs=fs, output="sos"))


def _coloured(rng: np.random.Generator, n: int, sos: np.ndarray) -> np.ndarray:
    """Gaussian noise through ``sos``, scaled to unit rms over its ``n`` samples (the filter's start skipped)."""
    skip = 16384
    x = scipy.signal.sosfilt(sos, rng.standard_normal(n + skip))[skip:]
    x = x - x.mean()
    rms = float(np.sqrt(np.mean(x * x)))
    return x / rms if rms > 0 else x
