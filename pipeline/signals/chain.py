"""The measurement chain: what the bench's holds and sensors do to a measured FRF.

A commanded input held by the drive (zero-order hold), first-order sensors on the inputs and outputs,
and a sensor on a held input seen through the staircase it measures.  The factor :meth:`MeasurementChain.response`
multiplies a model FRF so that model and estimate are seen the same way.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from pipeline.model.drive import Drive
from pipeline.model.frf import zoh_factor


def sensor_response(bandwidth_hz: float | None, freq: np.ndarray) -> np.ndarray:
    """First-order response 1/(1 + j f/fc) of a sensor of bandwidth ``fc`` [Hz] (1 without one).

    Parameters
    ----------
    bandwidth_hz : float or None
        fc [Hz].
    freq : (n,) ndarray
        [Hz]

    Returns
    -------
    (n,) complex ndarray
    """
    if not bandwidth_hz:
        return np.ones(freq.shape, dtype=complex)
    return 1.0 / (1.0 + 1j * freq / float(bandwidth_hz))


def held_sensor_response(bandwidth_hz: float | None, hold_hz: float, freq: np.ndarray) -> np.ndarray:
    """What a first-order sensor does to a held signal, over the hold itself.

    What a first-order sensor of bandwidth ``fc`` [Hz] does to a signal held at ``hold_hz``, sampled at the hold
    instants, over the hold itself: the exact discrete response (1 - a) z^-1 / (1 - a z^-1), a = exp(-2 pi fc T), z =
    exp(j 2 pi f T), T = 1/hold_hz, divided by the hold's :func:`~pipeline.model.frf.zoh_factor` (which the plant sees
    as well).  It tends to 1/(1 + j f/fc) for f << hold_hz; the difference is the sensor's aliasing of the hold's
    steps.

    Parameters
    ----------
    bandwidth_hz : float or None
        fc [Hz] (None: an ideal sensor, 1).
    hold_hz : float
        The hold's rate [Hz].
    freq : (n,) ndarray
        [Hz]

    Returns
    -------
    (n,) complex ndarray
    """
    if not bandwidth_hz:
        return np.ones(np.shape(freq), dtype=complex)
    T = 1.0 / float(hold_hz)
    a = np.exp(-2.0 * np.pi * float(bandwidth_hz) * T)
    zi = np.exp(-2j * np.pi * np.asarray(freq, dtype=float) * T)
    return (1.0 - a) * zi / (1.0 - a * zi) / zoh_factor(freq, hold_hz)


@dataclass(frozen=True)
class MeasurementChain:
    """What the logging does to an FRF, from the campaign's ``logger.json``.

    ``hold_hz``: the rate at which the bench's actuators hold their digital inputs (ZOH).  It enters an FRF
    only through an input logged as the command itself (``commands``: channels marked ``command = true``
    in the channel map, e.g. the drive's speed reference): the plant sees that command held.  An input
    measured by a sensor (a torque meter) is measured after the hold, like the outputs, so the hold
    cancels from the ratio.  ``bandwidths``: first-order sensors [Hz] by channel, ``S = 1/(1 + j f/fc)``.
    """

    hold_hz: float | None = None
    bandwidths: dict[str, float] = field(default_factory=dict)
    commands: frozenset[str] = frozenset()

    @classmethod
    def from_logger(cls, logger: dict[str, Any]) -> MeasurementChain:
        """The chain described by what ingest kept of a manifest.

        The chain described by what ingest kept of a manifest (``logger.json``: ``input_hold_hz`` and ``channels``);
        none for an empty document.

        Parameters
        ----------
        logger : dict
            ``logger.json``.

        Returns
        -------
        MeasurementChain
        """
        channels = logger.get("channels", {})
        bandwidths = {k: float(v["bandwidth_hz"]) for k, v in channels.items()
                      if isinstance(v, dict) and v.get("bandwidth_hz")}
        commands = frozenset(k for k, v in channels.items() if isinstance(v, dict) and v.get("command") is True)
        return cls(logger.get("input_hold_hz"), bandwidths, commands)

    def through(self, drive: Drive) -> MeasurementChain:
        """The chain a closed-loop FRF is seen through with ``drive``.

        A sampled drive (``sample_time_s``) reads its speed reference at its own instants: the record's
        hold of that command never reaches the bench, so it is no longer a held input.

        Parameters
        ----------
        drive : Drive
            The drive the loop closes through.

        Returns
        -------
        MeasurementChain
        """
        if not drive.sampled:
            return self
        return replace(self, commands=self.commands - {"w_ref"})

    def input_hold_hz(self, inp: str) -> float | None:
        """The hold that enters FRFs of input ``inp``: ``hold_hz`` for a logged command, else None.

        Parameters
        ----------
        inp : str
            The input signal.

        Returns
        -------
        float or None
            [Hz]
        """
        return self.hold_hz if inp in self.commands else None

    def response(self, freq: np.ndarray, inp: str, out: str) -> np.ndarray:
        """The factor on the model FRF ``out``/``inp`` at ``freq`` [Hz].

        The factor on the model FRF ``out``/``inp`` at ``freq`` [Hz]: the hold of a commanded input
        (:func:`pipeline.model.frf.zoh_factor`) times S_out/S_in.

        A sensor on a held input (a torque meter on a motor whose drive holds its torque at ``hold_hz``)
        sees a staircase: its samples are those of :func:`held_sensor_response`, not of the continuous
        first-order S (0.19 deg apart at 100 Hz for a 1 kHz meter held at 10 kHz).

        Parameters
        ----------
        freq : (n,) ndarray
            [Hz]
        inp, out : str
            The FRF's input and output signals.

        Returns
        -------
        (n,) complex ndarray
        """
        hold = self.input_hold_hz(inp)
        chain = zoh_factor(freq, hold) if hold else np.ones(np.shape(freq), complex)
        bw_in = self.bandwidths.get(inp)
        s_in = held_sensor_response(bw_in, self.hold_hz, freq) if self.hold_hz and not hold else \
            sensor_response(bw_in, freq)
        return chain * sensor_response(self.bandwidths.get(out), freq) / s_in
