"""Chirp tests of a described bench (``docs/bench-format.md``), simulated, and their FRFs estimated.

The three chirp kinds of the paper's campaigns, on any bench with one speed-controlled motor:

- ``ol_chirp``: the loop open, a torque chirp on the speed-controlled motor (the paper's T6 chirp);
- ``rst_chirp``: the loop closed by the motor's PID, a chirp on its speed reference (G6_RST's test);
- ``dr_chirp``: the loop closed, a torque chirp on the disturbance motor (G6_DR's).

Each test is simulated exactly with the inputs held (ZOH, :data:`HOLD_OVERSAMPLING` times faster than the log) on
the bench's state space
(:func:`pipeline.model.benchfrf.speed_state_space`, :func:`~pipeline.model.benchfrf.closed_loop_state_space`)
while the bench turns at a steady speed; an unmeasured broadband torque acts on every motor (the process
noise that makes two seeds differ), and every encoder of the description counts its body's angle, zeroed at
an angle of its own.  The FRF of each encoder's body speed (central differences of the counts, as ingest
derives speeds) to the commanded input is a Welch estimate with its coherence; the factor the model is seen
through (the input's hold, the differences) is returned with it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from pipeline.errors import ConfigError
from pipeline.model.bench import Bench
from pipeline.model.benchfrf import (
    Selection,
    closed_loop_state_space,
    controlled_motor,
    disturbance_motor,
    rigid_speeds,
    speed_state_space,
)
from pipeline.model.frf import zoh_factor
from pipeline.model.params import Gains
from pipeline.signals.benchtest import reference_angle
from pipeline.signals.conditioning import differentiate
from pipeline.signals.excitation import LogChirp
from pipeline.signals.sensors import Encoder
from pipeline.signals.simulate import simulate
from pipeline.signals.spectral import WelchSettings, default_nperseg, validity_band, welch_frf

#: The chirp kinds a described bench's campaign runs, and the loop each runs in.
CHIRP_LOOPS: dict[str, str] = {"ol_chirp": "open", "rst_chirp": "closed", "dr_chirp": "closed"}


@dataclass(frozen=True)
class BenchChirp:
    """One chirp test of a described bench.

    Attributes
    ----------
    test_id : str
        Its name.
    kind : {"ol_chirp", "rst_chirp", "dr_chirp"}
        What is swept (module doc).
    gears : Selection
        The stages' gears, (stage, label) pairs.
    chirp : LogChirp
        The swept input: a torque [N m] or the speed reference [rad/s].
    gains : Gains or None
        The PID of the closed loop (None in the open loop).
    """

    test_id: str
    kind: str
    gears: Selection
    chirp: LogChirp
    gains: Gains | None = None


@dataclass(frozen=True)
class BenchNoise:
    """What the simulated bench adds to its response.

    Attributes
    ----------
    torque_nm : float
        RMS of the unmeasured broadband torque on every motor [N m] (white over the sampling band).
    speed_rad_s : float
        The steady speed of the controlled motor's body [rad/s] the test runs at (the encoders count it).
    """

    torque_nm: float = 0.05
    speed_rad_s: float = 50.0


@dataclass(frozen=True, eq=False)
class ChirpEstimate:
    """The FRFs one simulated chirp test gives: each encoder body's speed over the swept input.

    Attributes
    ----------
    test : BenchChirp
        The test.
    loop, input : str
        ``open``/``closed``; the swept input (a motor's torque input or ``w_ref``).
    outputs : tuple of str
        ``w_BODY`` per FRF.
    freq : (k,) ndarray
        [Hz]
    H, coherence : (n_out, k) ndarray
        The H1 estimates and their coherence.
    valid : (n_out, k) bool ndarray
        The bins inside each FRF's validity band.
    chain : (k,) complex ndarray
        The factor the model FRF is seen through: the drive's hold of the input
        (:func:`~pipeline.model.frf.zoh_factor`) and the speeds' central differences (sin(w T)/(w T)).
    n_segments : int
        Welch averages.
    """

    test: BenchChirp
    loop: str
    input: str
    outputs: tuple[str, ...]
    freq: np.ndarray
    H: np.ndarray
    coherence: np.ndarray
    valid: np.ndarray
    chain: np.ndarray
    n_segments: int


def chirp_input(bench: Bench, kind: str) -> tuple[str, str]:
    """The loop a chirp kind runs in and the input it sweeps on ``bench``.

    Parameters
    ----------
    bench : Bench
        The bench (one speed-controlled motor).
    kind : str
        A key of :data:`CHIRP_LOOPS`.

    Returns
    -------
    loop, input : str

    Raises
    ------
    ConfigError
        An unknown kind, or a ``dr_chirp`` on a bench with no torque-controlled motor.
    """
    if kind not in CHIRP_LOOPS:
        msg = f"chirp kind {kind!r}: expected one of {', '.join(CHIRP_LOOPS)}"
        raise ConfigError(msg)
    if kind == "ol_chirp":
        return "open", controlled_motor(bench).input
    if kind == "rst_chirp":
        return "closed", "w_ref"
    dist = disturbance_motor(bench)
    if dist is None:
        msg = f"bench {bench.name!r}: a dr_chirp sweeps a torque-controlled motor, and it has none"
        raise ConfigError(msg)
    return "closed", dist.input


def speed_channel(body: str) -> str:
    """The channel (and FRF output) name of a body's speed [rad/s]: ``w_BODY``."""
    return f"w_{body}"


def kind_channels(bench: Bench, kind: str) -> tuple[str, ...]:
    """The channels a chirp test of ``kind`` needs on ``bench``: its swept input and every encoder's body speed.

    Parameters
    ----------
    bench : Bench
        The bench.
    kind : str
        A key of :data:`CHIRP_LOOPS`.

    Returns
    -------
    tuple of str
        The swept input (a motor's torque input or ``w_ref``), then ``w_BODY`` per encoder.
    """
    _, swept = chirp_input(bench, kind)
    return (swept, *dict.fromkeys(speed_channel(s.on) for s in bench.sensors if s.kind == "encoder"))


def _system(bench: Bench, test: BenchChirp, values: dict[str, Any]
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """A, B, the angle rows of every body over the states, and the inputs' names."""
    a = bench.mck(dict(test.gears), values)
    if CHIRP_LOOPS[test.kind] == "open":
        A, B, _, _ = speed_state_space(a)
        theta = np.hstack([a.rows, np.zeros_like(a.rows)])
        return A, B, theta, [m.input for m in bench.motors]
    if test.gains is None:
        msg = f"test {test.test_id!r}: a closed-loop chirp needs the drive's gains"
        raise ConfigError(msg)
    sys = closed_loop_state_space(bench, test.gains, dict(test.gears), values)
    n = a.rows.shape[1]
    theta = np.hstack([a.rows, np.zeros((a.rows.shape[0], sys.A.shape[0] - n))])
    return sys.A, sys.B, theta, list(sys.inputs)


#: How many times faster than the log the drives hold their inputs (the bench's actuators run faster than
#: its logger): the hold's images alias into the logged band by about (f / f_hold)^2, 0.7 % at 400 Hz for a
#: hold at a 5 kHz log rate, 0.01 % at eight times it.
HOLD_OVERSAMPLING = 8


def simulate_angles(bench: Bench, test: BenchChirp, fs: float, rng: np.random.Generator,
                    values: dict[str, Any] | None = None, noise: BenchNoise = BenchNoise()
                    ) -> tuple[np.ndarray, dict[str, np.ndarray], dict[str, Encoder]]:
    """The commanded input and every encoder's body angle [rad] of one chirp test, logged at ``fs``.

    The drives hold their inputs at :data:`HOLD_OVERSAMPLING` times ``fs``; the logger samples the command
    and the angles at ``fs``.

    Parameters
    ----------
    bench : Bench
        The bench: its encoders are what is logged.
    test : BenchChirp
        The test (its chirp's ``t_start + t1`` is the record's length).
    fs : float
        The log's sample rate [Hz].
    rng : numpy.random.Generator
        The process noise's and the encoders' zero angles' draws.
    values : dict, optional
        Parameter values that replace the description's (the truth of a synthetic campaign).
    noise : BenchNoise
        The unmeasured torques and the steady speed.

    Returns
    -------
    u : (N,) ndarray
        The swept input's samples (N m or rad/s).
    angles : dict of str to (N,) ndarray
        Each encoder's body angle [rad], by the encoder's name, the steady rotation included.
    encoders : dict of str to Encoder
        Each encoder's counter, zeroed at an angle of its own (:meth:`~pipeline.signals.sensors.Encoder.counts`).
    """
    k = HOLD_OVERSAMPLING
    dt = 1.0 / (fs * k)
    t = np.arange(round((test.chirp.t_start + test.chirp.t1) * fs) * k + 1) * dt
    u = test.chirp(t)
    A, B, theta_rows, inputs = _system(bench, test, dict(values or {}))
    _, swept = chirp_input(bench, test.kind)
    U = np.zeros((t.size, len(inputs)))
    motors = [i for i, name in enumerate(inputs) if name in {m.input for m in bench.motors}]
    U[:, motors] = rng.normal(0.0, noise.torque_nm, (t.size, len(motors)))
    U[:, inputs.index("omega_ref" if swept == "w_ref" else swept)] += u
    if swept == "w_ref":                                    # the PID's angle and acceleration references
        U[:, inputs.index("theta_ref")] = reference_angle(u, dt)
        U[:, inputs.index("alpha_ref")] = np.gradient(u, dt)
    sensors = [s for s in bench.sensors if s.kind == "encoder"]
    body_index = {b.name: i for i, b in enumerate(bench.bodies)}
    rows = simulate(A, B, U, dt, C=theta_rows[[body_index[s.on] for s in sensors]])[::k]
    steady = rigid_speeds(bench, dict(test.gears), values) * noise.speed_rad_s
    angles, encoders = {}, {}
    for j, s in enumerate(sensors):
        encoders[s.name] = Encoder(s.name, s.ppr, s.quadrature, s.interpolation or None, phase=float(rng.uniform()))
        angles[s.name] = rows[:, j] + steady[body_index[s.on]] * t[::k]
    return u[::k], angles, encoders


def simulate_chirp(bench: Bench, test: BenchChirp, fs: float, rng: np.random.Generator,
                   values: dict[str, Any] | None = None, noise: BenchNoise = BenchNoise(), *, counted: bool = True
                   ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The commanded input and every encoder's body speed [rad/s] of one chirp test, logged at ``fs``.

    Parameters
    ----------
    bench, test, fs, rng, values, noise
        As :func:`simulate_angles`.
    counted : bool
        Whether the encoders count (False: the exact angles are differenced, the estimator-bias pass's
        record).

    Returns
    -------
    u : (N,) ndarray
        The swept input's samples (N m or rad/s).
    speeds : dict of str to (N,) ndarray
        ``w_BODY`` of each encoder's body, from its counts [rad/s].
    """
    u, angles, encoders = simulate_angles(bench, test, fs, rng, values, noise)
    on = {s.name: s.on for s in bench.sensors}
    speeds = {}
    for name, theta in angles.items():
        enc = encoders[name]
        logged = enc.counts(theta) * (2.0 * np.pi / enc.counts_per_rev) if counted else theta
        speeds[speed_channel(on[name])] = differentiate(logged, fs)
    return u, speeds


def estimate_chirp(bench: Bench, test: BenchChirp, fs: float, rng: np.random.Generator,
                   values: dict[str, Any] | None = None, noise: BenchNoise = BenchNoise(),
                   coherence_min: float = 0.9, *, counted: bool = True, welch: WelchSettings | None = None,
                   estimator: str = "H1") -> ChirpEstimate:
    """Simulate one chirp test (:func:`simulate_chirp`) and estimate its FRFs inside the chirp's band.

    Parameters
    ----------
    bench, test, fs, rng, values, noise, counted
        As :func:`simulate_chirp`.
    coherence_min : float
        The lowest coherence of a valid bin.
    welch : WelchSettings, optional
        The estimate's segments and window (default scipy's: half-overlapping Hann segments of
        :func:`~pipeline.signals.spectral.default_nperseg`); a campaign's FRF file's, to measure its bias.
    estimator : str
        ``H1`` (default), ``H2`` or ``Hv``.

    Returns
    -------
    ChirpEstimate
    """
    u, speeds = simulate_chirp(bench, test, fs, rng, values, noise, counted=counted)
    lo_hz, hi_hz = sorted((test.chirp.f0, test.chirp.f1))
    welch = welch or WelchSettings(nperseg=default_nperseg(u.size, fs, lo_hz))
    est = welch_frf(u, list(speeds.values()), fs, welch)
    H, coh = est.frf(estimator), est.coherence()
    valid = np.array([validity_band(est.freq, c, coherence_min, lo_hz, hi_hz)[0] for c in coh])
    loop, swept = chirp_input(bench, test.kind)
    return ChirpEstimate(test, loop, swept, tuple(speeds), est.freq, H, coh, valid, chirp_chain(est.freq, fs),
                         est.n_segments)


def chirp_chain(freq_hz: np.ndarray, fs: float) -> np.ndarray:
    """What a simulated chirp's logging does to an FRF: the drives' hold and the speeds' central differences.

    Parameters
    ----------
    freq_hz : (k,) ndarray
        Frequencies [Hz].
    fs : float
        The log's rate [Hz] (the hold runs :data:`HOLD_OVERSAMPLING` times faster).

    Returns
    -------
    (k,) complex ndarray
        ``zoh_factor(f, HOLD_OVERSAMPLING fs) sin(2 pi f / fs) / (2 pi f / fs)``.
    """
    f = np.asarray(freq_hz, dtype=float)
    return zoh_factor(f, fs * HOLD_OVERSAMPLING) * np.sinc(2.0 * f / fs)
