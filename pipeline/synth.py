"""The synthetic test campaign: the paper's experimental programme simulated and logged as a bench would.

Pure: builds :class:`RawTest` values (topics of samples with their times, in the logger's units) from the
model, the excitations and the sensor models; :mod:`pipeline.io.rawlog` writes them as MCAP, HDF5 or CSV
and :mod:`pipeline.io.manifest` writes the campaign manifest.
"""

from __future__ import annotations

import datetime as _dt
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from pipeline import __version__
from pipeline.errors import ConfigError, ParameterError
from pipeline.model.drive import Drive
from pipeline.model.params import TABLE3, BenchParameters, Gains, GearPair
from pipeline.records import RawTest, Topic
from pipeline.signals.benchtest import TestSimulation, open_loop_balance_T6, simulate_test
from pipeline.signals.disturbance import ProcessNoise
from pipeline.signals.excitation import Constant, LogChirp, Step, excitation_entry
from pipeline.signals.sensors import (
    BENCH_SENSORS,
    Encoder,
    Sensors,
    arrival_times_ns,
    drop_mask,
    speed_from_counts,
)

RPM_PER_RAD_S = 60.0 / (2.0 * np.pi)
#: The torque meters' ADC scaling when logged as volts (``LoggerConfig.torque_volts``): N m per volt, and the
#: voltage at zero torque.
TORQUE_N_M_PER_V = 50.0
TORQUE_OFFSET_V = 0.012


@dataclass(frozen=True, slots=True)
class LoggerConfig:
    """How the bench logs: DAQ signals in blocks at ``daq_rate_hz``, drive signals per sample over CAN.

    Attributes
    ----------
    daq_rate_hz : float
        DAQ (and simulation) sample rate [Hz].
    drive_rate_hz : float
        Drive/CAN sample rate [Hz]; must divide ``daq_rate_hz``.
    block_size : int
        DAQ samples per block message.
    jitter_ns : float
        RMS latency of the CAN arrival stamps [ns].
    drop_fraction : float
        Fraction of drive messages lost.
    quadrature : int
        Edges counted per pulse of the square-wave encoders (EM1, EM2; ED has its interpolator).
    stamp_jitter_ns : float
        RMS noise on the drive's own sample stamps ``stamp_ns`` [ns] (an Ethernet or EtherCAT logger's).
    drive_clock_ppm : float
        Rate offset of the drive's clock from the DAQ's [ppm]: its stamps run ``1 + ppm 1e-6`` times as fast.
    reference_on_daq : bool
        Log the M2 speed reference on the DAQ (an analogue copy, at the DAQ's rate) instead of the drive topic.
    torque_volts : bool
        Log the torque meters as ADC volts (``TORQUE_N_M_PER_V`` N m per volt, ``TORQUE_OFFSET_V`` at zero
        torque); the channel map converts them with ``scale`` and ``offset``.
    """

    daq_rate_hz: float = 10_000.0
    drive_rate_hz: float = 1_000.0
    block_size: int = 1000
    jitter_ns: float = 20_000.0
    drop_fraction: float = 0.0
    quadrature: int = 4
    stamp_jitter_ns: float = 0.0
    drive_clock_ppm: float = 0.0
    reference_on_daq: bool = False
    torque_volts: bool = False
    sensors: Sensors = BENCH_SENSORS

    def __post_init__(self) -> None:
        if not self.daq_rate_hz > 0 or not self.drive_rate_hz > 0:
            msg = "rate: sample rates must be > 0 Hz"
            raise ParameterError(msg)
        ratio = self.daq_rate_hz / self.drive_rate_hz
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            msg = (f"rate: the drive rate {self.drive_rate_hz:g} Hz must divide the DAQ rate "
                   f"{self.daq_rate_hz:g} Hz")
            raise ParameterError(msg)
        if self.quadrature not in (1, 2, 4):
            msg = f"quadrature: expected 1, 2 or 4 edges per pulse, got {self.quadrature}"
            raise ParameterError(msg)
        if not 0.0 <= self.drop_fraction < 1.0 or self.jitter_ns < 0 or self.stamp_jitter_ns < 0:
            msg = "drop fraction must be in [0, 1) and jitter >= 0"
            raise ParameterError(msg)
        if abs(self.drive_clock_ppm) > 1000.0:
            msg = f"drive clock offset: expected at most 1000 ppm either way, got {self.drive_clock_ppm}"
            raise ParameterError(msg)
        if abs(1e9 / self.daq_rate_hz - round(1e9 / self.daq_rate_hz)) > 1e-6:
            msg = f"rate: the DAQ sample interval must be a whole number of ns, got {1e9 / self.daq_rate_hz} ns"
            raise ParameterError(msg)


@dataclass(frozen=True, slots=True)
class TestSpec:
    """One test of the programme (excitations in SI: N m, rad/s; times in s)."""

    id: str
    kind: str
    gears: GearPair
    duration: float
    T1: LogChirp | Step | Constant
    T6: LogChirp | Step | Constant | None = None          # open loop
    omega_ref: LogChirp | Step | Constant | None = None   # closed loop
    gains: Gains | None = None
    notes: str = ""


def shaped_profile(params: BenchParameters, gears: GearPair, T6_mean: float, T1: float, *, f0: float, f1: float,
                   amplitude: float, margin: float = 0.5, points: int = 60) -> tuple[tuple[float, float], ...]:
    """Relative amplitude profile of an open-loop torque chirp on T6 that keeps the MT torque one-signed.

    The amplitude at each frequency is the largest that keeps the MT stage torque's oscillation below
    ``margin`` times its mean at the operating point, judged on the model's |T_GB2/T6| taken at its
    largest within +-10 % in frequency (so the sweep stays gentle across a resonance), capped at
    ``amplitude``.  A test engineer designs a shaped chirp the same way from the nominal model.
    """
    from pipeline.model.frf import freqresp
    from pipeline.model.responses import mt_torque_row
    from pipeline.model.statespace import open_loop
    from pipeline.signals.benchtest import steady_state

    ol = open_loop(params, gears)
    C = mt_torque_row(params, gears, ol.A.shape[0])[None, :]
    x0, _ = steady_state(ol.A, ol.B, np.array([T1, T6_mean]), np.zeros(2))
    mean_mt = abs(float(C[0] @ x0))
    fine = np.geomspace(f0 / 1.1, f1 * 1.1, 4000)
    h = np.abs(freqresp(ol.A, ol.B[:, 1:], C, np.zeros((1, 1)), fine)[0, 0])
    f = np.geomspace(f0, f1, points)
    env = np.array([h[(fine >= x / 1.1) & (fine <= x * 1.1)].max() for x in f])
    rel = np.minimum(1.0, margin * mean_mt / (env * amplitude))
    return tuple((float(a), float(round(b, 4))) for a, b in zip(f, rel, strict=True))


#: The default programme's chirps by kind: (f0 [Hz], f1 [Hz], amplitude: N m for a torque, rad/s for the
#: speed reference), M2's mean speed [rad/s], M1's preload [N m], and the open-loop torque chirp's shaping
#: margin (:func:`shaped_profile`).
DEFAULT_CHIRPS: dict[str, tuple[float, float, float]] = {"ol_chirp": (0.5, 250.0, 110.0),
                                                         "rst_chirp": (0.2, 100.0, 2.0),
                                                         "dr_chirp": (0.2, 100.0, 15.0)}
DEFAULT_OMEGA6 = 20.0
DEFAULT_PRELOAD_T1 = 100.0
OL_PROFILE_MARGIN = 0.6


def chirp_test(params: BenchParameters, test_id: str, kind: str, gears: GearPair, duration: float, *, f0: float,
               f1: float, amplitude: float, omega6: float = DEFAULT_OMEGA6, preload_T1: float = DEFAULT_PRELOAD_T1,
               gains: Gains = TABLE3, notes: str = "") -> TestSpec:
    """One chirp test as the programme runs it.

    ``ol_chirp``: a torque chirp on T6 about the torque that balances the open-loop bench at ``omega6``,
    shaped to keep the MT torque one-signed; ``rst_chirp``: a chirp of M2's speed reference about
    ``omega6``; ``dr_chirp``: a torque chirp on T1 about ``preload_T1``.  M1 holds ``preload_T1`` otherwise.
    """
    if kind == "ol_chirp":
        T6_mean = open_loop_balance_T6(params, gears, omega6, preload_T1)
        profile = shaped_profile(params, gears, T6_mean, preload_T1, f0=f0, f1=f1, amplitude=amplitude,
                                 margin=OL_PROFILE_MARGIN)
        return TestSpec(test_id, kind, gears, duration, T1=Constant(preload_T1),
                        T6=LogChirp(f0, f1, duration, mean=T6_mean, amplitude=amplitude, profile=profile), notes=notes)
    if kind == "rst_chirp":
        return TestSpec(test_id, kind, gears, duration, T1=Constant(preload_T1),
                        omega_ref=LogChirp(f0, f1, duration, mean=omega6, amplitude=amplitude), gains=gains,
                        notes=notes)
    if kind == "dr_chirp":
        return TestSpec(test_id, kind, gears, duration, T1=LogChirp(f0, f1, duration, mean=preload_T1,
                                                                    amplitude=amplitude),
                        omega_ref=Constant(omega6), gains=gains, notes=notes)
    msg = f"test {test_id!r}: kind {kind!r} is not a chirp kind ({', '.join(DEFAULT_CHIRPS)})"
    raise ParameterError(msg)


def default_programme(params: BenchParameters, *, duration: float = 60.0, omega6: float = DEFAULT_OMEGA6,
                      preload_T1: float = DEFAULT_PRELOAD_T1, gains: Gains = TABLE3) -> list[TestSpec]:
    """The paper's experimental programme (Sect. 3.3 and 5) with the gains of Table 3.

    - ``ol_chirp``: torque chirp on T6 (Eq. 10), open loop, g1 = 3rd, g2 = 4th (Fig. 15-17);
    - ``rst_chirp``: speed-reference chirp (Eq. 14), g1 = g2 = 5th (Fig. 25);
    - ``dr_chirp``: torque chirp on T1 (Eq. 15), g1 = g2 = 5th (Fig. 26);
    - ``rst_step``: reference step (Fig. 27);
    - ``step_disturbance``: reference step, then a T1 step 2 s later (Fig. 24).

    The mean speed of M2 is ``omega6`` [rad/s] and M1 holds the preload ``preload_T1`` [N m]; in the open
    loop M2's mean torque balances the bench at that speed.  Chirp amplitudes keep every shaft torque
    from changing sign.
    """
    if not duration > 0:
        msg = f"duration: expected > 0 s, got {duration}"
        raise ParameterError(msg)
    ol = GearPair(3, 4)
    cl = GearPair(5, 5)
    notes = {"ol_chirp": "torsional test: shaped torque chirp on M2 (up to 110 N m), open loop",
             "rst_chirp": "reference-tracking chirp on the M2 speed reference",
             "dr_chirp": "disturbance-rejection chirp on M1"}
    chirps = [chirp_test(params, kind, kind, ol if kind == "ol_chirp" else cl, duration, f0=f0, f1=f1,
                         amplitude=amp, omega6=omega6, preload_T1=preload_T1, gains=gains, notes=notes[kind])
              for kind, (f0, f1, amp) in DEFAULT_CHIRPS.items()]
    return [
        *chirps,
        TestSpec("rst_step", "rst_step", cl, 5.0, T1=Constant(preload_T1),
                 omega_ref=Step(1.0, 10.0, omega6), gains=gains, notes="reference step"),
        TestSpec("step_disturbance", "step_disturbance", cl, 6.0, T1=Step(3.0, 20.0, preload_T1),
                 omega_ref=Step(1.0, 10.0, omega6), gains=gains,
                 notes="reference step, then a T1 step 2 s later (Fig. 24)"),
    ]


def spec_entry(spec: TestSpec) -> dict[str, Any]:
    """A test as a manifest ``[[tests]]`` entry (``docs/raw-format.md``): what :func:`programme_from_entries` reads."""
    excitations = [excitation_entry("T1", spec.T1)]
    if spec.T6 is not None:
        excitations.append(excitation_entry("T6", spec.T6))
    if spec.omega_ref is not None:
        excitations.append(excitation_entry("w_ref", spec.omega_ref))
    entry: dict[str, Any] = {
        "id": spec.id, "kind": spec.kind, "g1": spec.gears.g1, "g2": spec.gears.g2,
        "duration_s": spec.duration, "excitation": excitations, "notes": spec.notes,
    }
    if spec.gains is not None:
        entry["gains"] = {"kp": spec.gains.kp, "ki": spec.gains.ki, "kd": spec.gains.kd, "tf": spec.gains.tf}
    return entry


def programme_from_entries(entries: list[dict[str, Any]], where: str) -> list[TestSpec]:
    """The tests of manifest-style entries (a plan's ``[[tests]]``): kind, gears, duration, excitations, gains."""
    from pipeline.model.params import entry_gains
    from pipeline.signals.excitation import excitation_from_entry

    specs = []
    for i, e in enumerate(entries):
        at = f"{where}: test {e.get('id', i)!r}"
        ex = {}
        for j, x in enumerate(e.get("excitation", [])):
            if not isinstance(x, dict) or x.get("signal") not in ("T1", "T6", "w_ref"):
                msg = f"{at}: excitation {j} needs a 'signal' of T1, T6 or w_ref"
                raise ParameterError(msg)
            ex[x["signal"]] = excitation_from_entry(x, where=f"{at}: excitation of {x['signal']!r}")
        if "T1" not in ex or ("T6" in ex) == ("w_ref" in ex):
            msg = f"{at}: needs a T1 excitation and one of T6 (open loop) or w_ref (closed loop)"
            raise ParameterError(msg)
        try:
            gears = GearPair(int(e["g1"]), int(e["g2"]))
            duration = float(e["duration_s"])
        except (KeyError, TypeError, ValueError):
            msg = f"{at}: needs whole gears 'g1', 'g2' and a 'duration_s' in s"
            raise ParameterError(msg) from None
        gains = entry_gains(e)
        if "w_ref" in ex and gains is None:
            gains = TABLE3
        specs.append(TestSpec(str(e["id"]), str(e["kind"]), gears, duration, T1=ex["T1"], T6=ex.get("T6"),
                              omega_ref=ex.get("w_ref"), gains=gains if "w_ref" in ex else None,
                              notes=str(e.get("notes", ""))))
    return specs


def _encoder_speed(sim: TestSimulation, enc: Encoder, dof: int, dt: float, window: int) -> np.ndarray:
    """Speed [rad/s] from an encoder's counts over the last ``window`` samples.

    Speed [rad/s] from an encoder's counts over the last ``window`` samples (a staircase), as a drive or a DAQ counter
    card computes it.  Before t = 0 the bench was already turning at its steady speed, so the first window is
    extrapolated from the initial state.
    """
    pre = sim.theta[0, dof] + sim.omega[0, dof] * dt * np.arange(-window, 0)
    theta = np.concatenate([pre, sim.theta[:, dof]])
    return speed_from_counts(enc.counts(theta), enc.counts_per_rev, dt, window)[window:]


#: (encoder, degree of freedom) of the three encoders
_ENCODERS = (("EM1", 0), ("EM2", 5), ("ED", 2))


def _daq_topic(sim: TestSimulation, log: LoggerConfig, rng: np.random.Generator,
               encoders: dict[str, Encoder]) -> Topic:
    dt = 1.0 / log.daq_rate_hz
    dt_ns = round(1e9 * dt)
    n = sim.t.size
    window = max(1, round(log.daq_rate_hz / 1000.0))            # the DAQ's speeds: counts over 1 ms
    cols: dict[str, np.ndarray] = {
        "T1": log.sensors.t1.measure(sim.T1, dt, rng),
        "T2": log.sensors.t6.measure(sim.T6, dt, rng),
    }
    units = {"T1": "N*m", "T2": "N*m"}
    if log.torque_volts:                 # the ADC's volts
        for k in ("T1", "T2"):
            cols[f"{k}_V"] = np.round(cols.pop(k) / TORQUE_N_M_PER_V + TORQUE_OFFSET_V, 5)
            units[f"{k}_V"] = "V"
            del units[k]
    if log.reference_on_daq and sim.omega_ref is not None:
        cols["speed_ref_rpm"] = np.round(sim.omega_ref * RPM_PER_RAD_S, 6)
        units["speed_ref_rpm"] = "rpm"
    for name, dof in _ENCODERS:
        cols[f"{name}_counts"] = encoders[name].counts(sim.theta[:, dof])
        units[f"{name}_counts"] = "counts"
    for name, dof in _ENCODERS:
        cols[f"{name}_speed_rpm"] = np.round(_encoder_speed(sim, encoders[name], dof, dt, window) * RPM_PER_RAD_S, 4)
        units[f"{name}_speed_rpm"] = "rpm"
    t_ns = np.arange(n, dtype=np.int64) * dt_ns
    return Topic("/daq", "benchcal.DaqBlock", "block", cols, units, t_ns, t_ns, dt_ns=dt_ns,
                 block_size=log.block_size)


def _drive_topics(sim: TestSimulation, log: LoggerConfig, rng: np.random.Generator,
                  encoders: dict[str, Encoder]) -> tuple[Topic, Topic]:
    dt = 1.0 / log.daq_rate_hz
    factor = round(log.daq_rate_hz / log.drive_rate_hz)
    idx = np.arange(0, sim.t.size, factor)
    dt_ns = round(1e9 * dt)
    out = []
    for motor, enc, dof in (("m2", encoders["EM2"], 5), ("m1", encoders["EM1"], 0)):
        speed = _encoder_speed(sim, enc, dof, dt, factor)[idx]      # over the drive's own period
        keep = drop_mask(idx.size, log.drop_fraction, rng)
        t_ns = idx.astype(np.int64) * dt_ns
        log_ns = arrival_times_ns(t_ns, log.jitter_ns, rng)
        if log.drive_clock_ppm or log.stamp_jitter_ns:     # the drive's own clock: offset and jittery
            t_ns = np.maximum(np.round(t_ns * (1.0 + 1e-6 * log.drive_clock_ppm)
                                       + rng.normal(0.0, log.stamp_jitter_ns, t_ns.size)), 0).astype(np.int64)
        if motor == "m2":
            cols = {"speed_rpm": np.round(speed * RPM_PER_RAD_S, 4)}
            if sim.omega_ref is not None and not log.reference_on_daq:   # none in torque mode (open loop)
                cols["speed_ref_rpm"] = np.round(sim.omega_ref[idx] * RPM_PER_RAD_S, 6)
            cols["torque_nm"] = np.round(sim.T6[idx], 3)
            units = {"speed_rpm": "rpm", "speed_ref_rpm": "rpm", "torque_nm": "N*m"}
            schema = "benchcal.DriveM2"
        else:
            cols = {"speed_rpm": np.round(speed * RPM_PER_RAD_S, 4), "torque_setpoint_nm": np.round(sim.T1[idx], 3)}
            units = {"speed_rpm": "rpm", "torque_setpoint_nm": "N*m"}
            schema = "benchcal.DriveM1"
        cols = {k: v[keep] for k, v in cols.items()}
        out.append(Topic(f"/drive/{motor}", schema, "sample", cols, units, t_ns[keep], log_ns[keep]))
    return out[0], out[1]


def log_simulation(sim: TestSimulation, log: LoggerConfig, rng: np.random.Generator,
                   phases: Mapping[str, float] | None = None) -> tuple[Topic, Topic, Topic]:
    """The DAQ, M2-drive and M1-drive topics of a simulated test, through the sensor and logger models.

    ``phases``: encoder (``EM1``, ``EM2``, ``ED``) -> where its counter was zeroed, as a fraction of a count
    (:class:`~pipeline.signals.sensors.Encoder`; default 0, on an edge).
    """
    sn = log.sensors
    encoders = {name: replace(e, name=name, quadrature=log.quadrature, phase=float((phases or {}).get(name, 0.0)))
                for name, e in (("EM1", sn.em1), ("EM2", sn.em2), ("ED", sn.ed))}
    daq = _daq_topic(sim, log, rng, encoders)
    m2, m1 = _drive_topics(sim, log, rng, encoders)
    return daq, m2, m1


def simulate_spec(params: BenchParameters, spec: TestSpec, t: np.ndarray, *, backlash: float = 0.0,
                  drive: Drive | None = None, process: ProcessNoise | None = None,
                  rng: np.random.Generator | None = None) -> TestSimulation:
    """The bench's response to a test's excitations at times ``t`` [s] (no sensors' noise).

    A closed-loop test runs through ``drive`` (None: the ideal drive of Eq. 6); ``process``: unmeasured
    torques on the motors, drawn with ``rng`` (:mod:`pipeline.signals.disturbance`; None: none).
    """
    if spec.T6 is not None:
        return simulate_test(params, spec.gears, t, spec.T1(t), T6=spec.T6(t), backlash=backlash, process=process,
                             rng=rng)
    if spec.omega_ref is not None:
        return simulate_test(params, spec.gears, t, spec.T1(t), omega_ref=spec.omega_ref(t), gains=spec.gains,
                             backlash=backlash, drive=drive, process=process, rng=rng)
    msg = f"test {spec.id!r}: needs a T6 (open loop) or a speed reference (closed loop)"
    raise ParameterError(msg)


def run_test(params: BenchParameters, spec: TestSpec, log: LoggerConfig, rng: np.random.Generator, *,
             backlash: float = 0.0, drive: Drive | None = None, process: ProcessNoise | None = None,
             process_rng: np.random.Generator | None = None, phase_rng: np.random.Generator | None = None
             ) -> RawTest:
    """Simulate and log one test (a closed-loop one through ``drive``).

    ``rng`` draws the sensors' and the logger's noise, ``process_rng`` the unmeasured torques of
    ``process`` (two streams, so that a campaign's sensor noise does not depend on its process noise), and
    ``phase_rng`` where each encoder's counter was zeroed, uniform over one count (None: on an edge).
    Without process noise the angles of two seeds are the same, and with counters zeroed alike so is
    their quantization: the same error in every seed's FRFs, which looks like a bias of the fit.
    """
    dt = 1.0 / log.daq_rate_hz
    n = round(spec.duration * log.daq_rate_hz)
    sim = simulate_spec(params, spec, np.arange(n) * dt, backlash=backlash, drive=drive, process=process,
                        rng=process_rng)
    phases = {name: float(phase_rng.uniform()) for name in ("EM1", "EM2", "ED")} if phase_rng else None
    daq, m2, m1 = log_simulation(sim, log, rng, phases)
    entry = spec_entry(spec)
    if backlash:
        entry["backlash_rad"] = backlash
    return RawTest(entry=entry, topics=(daq, m2, m1), simulation=sim)


def channel_map(log: LoggerConfig) -> dict[str, dict[str, Any]]:
    """The channel map of a synthetic campaign: each model signal from its topic and field, with its unit."""
    q, sn = log.quadrature, log.sensors

    def counts(fld: str, enc: Encoder) -> dict[str, Any]:
        resolution = {"interpolation": enc.interpolation} if enc.interpolation else {"quadrature": q}
        return {"topic": "/daq", "field": fld, "unit": "counts", "ppr": enc.ppr, **resolution}

    out: dict[str, dict[str, Any]] = {
        "T1": {"topic": "/daq", "field": "T1", "unit": "N*m", "bandwidth_hz": sn.t1.bandwidth_hz},
        "T6": {"topic": "/daq", "field": "T2", "unit": "N*m", "bandwidth_hz": sn.t6.bandwidth_hz},
        "w1": counts("EM1_counts", sn.em1), "w3": counts("ED_counts", sn.ed), "w6": counts("EM2_counts", sn.em2),
        "w1_daq": {"topic": "/daq", "field": "EM1_speed_rpm", "unit": "rpm"},
        "w3_daq": {"topic": "/daq", "field": "ED_speed_rpm", "unit": "rpm"},
        "w6_daq": {"topic": "/daq", "field": "EM2_speed_rpm", "unit": "rpm"},
        "w_ref": {"topic": "/drive/m2", "field": "speed_ref_rpm", "unit": "rpm", "command": True},
        "w6_drive": {"topic": "/drive/m2", "field": "speed_rpm", "unit": "rpm"},
        "T6_drive": {"topic": "/drive/m2", "field": "torque_nm", "unit": "N*m"},
        "w1_drive": {"topic": "/drive/m1", "field": "speed_rpm", "unit": "rpm"},
        "T1_set": {"topic": "/drive/m1", "field": "torque_setpoint_nm", "unit": "N*m", "command": True},
    }
    for name, meter in (("T1", sn.t1), ("T6", sn.t6)):   # the ADC's range, in the logged unit
        if meter.full_scale_nm is not None:
            lo, hi = -meter.full_scale_nm, meter.full_scale_nm
            if log.torque_volts:
                lo, hi = lo / TORQUE_N_M_PER_V + TORQUE_OFFSET_V, hi / TORQUE_N_M_PER_V + TORQUE_OFFSET_V
            out[name]["range"] = [round(lo, 9), round(hi, 9)]
            out[name]["resolution"] = meter.resolution / TORQUE_N_M_PER_V if log.torque_volts else meter.resolution
    if log.torque_volts:                 # SI = volts * scale + offset
        for name, fld in (("T1", "T1_V"), ("T6", "T2_V")):
            out[name].update({"field": fld, "scale": TORQUE_N_M_PER_V, "offset": -TORQUE_N_M_PER_V * TORQUE_OFFSET_V})
    if log.reference_on_daq:
        out["w_ref"] = {"topic": "/daq", "field": "speed_ref_rpm", "unit": "rpm", "command": True}
    return out


def topic_layouts(log: LoggerConfig) -> dict[str, dict[str, Any]]:
    """Where each topic keeps its samples and times (the manifest's ``[topics]`` table)."""
    return {
        "/daq": {"layout": "block", "t0": "t0_ns", "dt": "dt_ns", "time_unit": "ns"},
        "/drive/m2": {"layout": "sample", "time": "stamp_ns", "time_unit": "ns"},
        "/drive/m1": {"layout": "sample", "time": "stamp_ns", "time_unit": "ns"},
    }


def wall_clock_ns(start_time: str | None) -> int:
    """``--start-time`` as ns since 1970 (UTC when it names no zone); 0 without one.

    Raises
    ------
    ConfigError
        Not an ISO 8601 time, or one before 2000 (which a log would take for a clock since power-up).
    """
    if start_time is None:
        return 0
    try:
        t = _dt.datetime.fromisoformat(start_time.replace("Z", "+00:00"))
    except ValueError:
        msg = f"--start-time: expected an ISO 8601 time such as 2026-11-30T08:00:00Z, got {start_time!r}"
        raise ConfigError(msg) from None
    if t.tzinfo is None:
        t = t.replace(tzinfo=_dt.UTC)
    if t.year < 2000:
        msg = f"--start-time: expected a time from 2000 on (a wall clock), got {start_time!r}"
        raise ConfigError(msg)
    return round(t.timestamp() * 1e9)


def on_wall_clock(test: RawTest, clock_ns: int) -> tuple[RawTest, int]:
    """A test logged by a recorder on wall-clock time from ``clock_ns`` [ns since 1970], and the next test's start.

    Every topic's log times (``log_ns``, the logger's arrival stamps) move by ``clock_ns``; the samples' own
    stamps stay (the device's clock).  The next test starts 30 s after this one ends.
    """
    moved = replace(test, topics=tuple(replace(t, log_ns=t.log_ns + clock_ns) for t in test.topics))
    end = max(int(t.t_ns[-1]) for t in test.topics if t.t_ns.size)
    return moved, clock_ns + end + 30_000_000_000


def campaign_manifest(name: str, seed: int, fmt: str, encoding: str, log: LoggerConfig,
              topics: dict[str, dict[str, object]], entries: list[dict[str, Any]], date: str | None = None,
              process: ProcessNoise | None = None) -> dict[str, Any]:
    """The manifest of a synthetic campaign: its tables (campaign, logger, topics, channels) and test entries."""
    return {
        "campaign": {
            "name": name, "description": "Synthetic campaign: the paper's experimental programme "
            "simulated with the 6-DOF model and logged through the sensor models",
            "generator": f"benchcal {__version__}", "seed": seed, "bench_params": "bench.toml",
            **({"date": date} if date else {}),
            **({"process_noise": process.to_mapping()} if process is not None else {}),
        },
        "logger": {"format": fmt, "encoding": encoding if fmt == "mcap" else "", "daq_rate_hz": log.daq_rate_hz,
                   "input_hold_hz": log.daq_rate_hz,
                   "drive_rate_hz": log.drive_rate_hz, "block_size": log.block_size,
                   "jitter_ns": log.jitter_ns, "drop_fraction": log.drop_fraction,
                   "stamp_jitter_ns": log.stamp_jitter_ns, "drive_clock_ppm": log.drive_clock_ppm,
                   "reference_on_daq": log.reference_on_daq, "torque_volts": log.torque_volts,
                   "quadrature": log.quadrature},
        "topics": topics,
        "channels": channel_map(log),
        "tests": entries,
    }
