"""Stage ``frf``: Welch FRFs, coherence and validity bands of the chirp tests, with the model FRF beside.

``processed/NAME/tests/<id>.h5`` -> ``processed/NAME/frf/<id>.h5``.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from pipeline import __version__
from pipeline.errors import BenchcalError, ConfigError, FormatError
from pipeline.io.atomic import atomic_path
from pipeline.io.config import load_params
from pipeline.io.store import read_test_record
from pipeline.model.frf import closed_loop_frf, open_loop_frf, speed_frf, zoh_factor
from pipeline.model.params import BenchParameters, Gains, GearPair, entry_gains
from pipeline.model.statespace import closed_loop, open_loop
from pipeline.signals.benchtest import TestSimulation, simulate_record
from pipeline.signals.conditioning import TestRecord
from pipeline.signals.spectral import (
    ESTIMATORS,
    WelchSettings,
    default_nperseg,
    lpm_dof,
    lpm_frf,
    validity_band,
    welch_frf,
)
from pipeline.stages.common import StageResult, find_excitation

#: The FRFs each chirp kind defines: (input, [outputs]) and their names.
KIND_FRFS: dict[str, tuple[str, tuple[str, ...], tuple[str, ...]]] = {
    "ol_chirp": ("T6", ("w1", "w3", "w6"), ("w1_T6", "w3_T6", "w6_T6")),
    "rst_chirp": ("w_ref", ("w6",), ("G6_RST",)),
    "dr_chirp": ("T1", ("w6",), ("G6_DR",)),
}
Progress = Callable[[str, int, int], None]


@dataclass(frozen=True)
class FrfSettings:
    """Settings of the FRF stage."""

    estimator: str = "H1"
    coherence_threshold: float = 0.9
    welch: WelchSettings = field(default_factory=WelchSettings)
    #: The local polynomial method (``estimator = "lpm"``): half width n [bins] and polynomial order, and
    #: the largest relative standard error of a valid bin (its equivalent coherence threshold
    #: 1/(1 + 2 max_rel_error^2) replaces ``coherence_threshold``).
    lpm_half_width: int = 24
    lpm_order: int = 2
    max_rel_error: float = 0.02
    #: Segment overlap (fraction) when ``welch.noverlap`` is not given.  75 %: the squared Hann window then
    #: adds up to a constant, so every instant of a chirp weighs the same in Puu and Puy, and the ringing
    #: of a lightly damped mode is not weighted differently from the excitation that caused it (at 50 %
    #: the estimate of the synthetic chirp is 16 % off at the 58 Hz mode without any noise, at 75 % 8 %).
    overlap: float = 0.75

    def __post_init__(self) -> None:
        if not 0.0 <= self.overlap < 1.0:
            msg = f"overlap: expected 0 <= overlap < 1, got {self.overlap}"
            raise ConfigError(msg)
        if self.estimator not in (*ESTIMATORS, "lpm"):
            msg = f"estimator: expected one of {', '.join(ESTIMATORS)}, lpm, got {self.estimator!r}"
            raise ConfigError(msg)
        if self.lpm_order < 0 or self.lpm_half_width < 1 or lpm_dof(self.lpm_half_width, self.lpm_order) < 1:
            msg = (f"lpm: half width {self.lpm_half_width} and order {self.lpm_order}: expected order >= 0 and "
                   f"2n+1 > 2(order+1) bins, so that the noise keeps a degree of freedom")
            raise ConfigError(msg)
        if not 0.0 < self.max_rel_error < 1.0:
            msg = f"max relative error: expected 0 < value < 1, got {self.max_rel_error}"
            raise ConfigError(msg)
        if not 0.0 < self.coherence_threshold < 1.0:
            msg = f"coherence threshold: expected 0 < threshold < 1, got {self.coherence_threshold}"
            raise ConfigError(msg)


@dataclass(frozen=True, eq=False)
class FrfResult:
    """The FRFs of one test."""

    test_id: str
    kind: str
    input: str
    names: tuple[str, ...]
    outputs: tuple[str, ...]
    freq: np.ndarray
    H: np.ndarray            # (n_out, n_f)
    coherence: np.ndarray    # (n_out, n_f)
    valid: np.ndarray        # (n_out, n_f) bool
    band: np.ndarray         # (n_out, 2) Hz
    model: np.ndarray        # (n_out, n_f) model FRF (with the input hold, if the logger gives one)
    Puu: np.ndarray
    Pyy: np.ndarray
    nperseg: int
    n_segments: int
    settings: dict[str, Any]
    sigma: np.ndarray | None = None    # (n_out, n_f) standard error of H (lpm only)


def _excitation_band(entry: dict[str, Any], signal: str) -> tuple[float | None, float | None]:
    ex = find_excitation(entry, signal, "log_chirp")
    if ex is None:
        return None, None
    lo, hi = sorted((float(ex["f0_hz"]), float(ex["f1_hz"])))
    return lo, hi


def _gains(entry: dict[str, Any]) -> Gains:
    gains = entry_gains(entry)
    if gains is None:
        msg = f"test {entry['id']!r}: a closed-loop test needs its [tests.gains] (kp, ki, kd, tf)"
        raise ConfigError(msg)
    return gains


def model_frf(params: BenchParameters, entry: dict[str, Any], kind: str, inp: str, outs: tuple[str, ...],
              freq: np.ndarray) -> np.ndarray:
    """The model FRF of outputs ``outs`` (speeds w1..w6) to ``inp`` for the test's gears (and gains)."""
    gears = GearPair(entry["g1"], entry["g2"])
    f = np.where(freq > 0, freq, np.nan)
    fpos = f[np.isfinite(f)]
    out = np.full((len(outs), freq.size), np.nan + 0j)
    if kind == "ol_chirp" and inp == "T6" and outs == ("w1", "w3", "w6"):
        H = open_loop_frf(params, gears, fpos).H[:, 0]
    elif kind == "rst_chirp" and inp == "w_ref" and outs == ("w6",):
        H = closed_loop_frf(params, gears, _gains(entry), fpos, "rst")["G6_RST"][None]
    elif kind == "dr_chirp" and inp == "T1" and outs == ("w6",):
        H = closed_loop_frf(params, gears, _gains(entry), fpos, "dr")["G6_DR"][None]
    else:
        ss = open_loop(params, gears) if kind == "ol_chirp" else closed_loop(params, gears, _gains(entry))
        H = speed_frf(ss, outs, inp, fpos)
    out[:, np.isfinite(f)] = H
    return out


def sensor_response(bandwidth_hz: float | None, freq: np.ndarray) -> np.ndarray:
    """First-order response 1/(1 + j f/fc) of a sensor of bandwidth ``fc`` [Hz] (1 without one)."""
    if not bandwidth_hz:
        return np.ones(freq.shape, dtype=complex)
    return 1.0 / (1.0 + 1j * freq / float(bandwidth_hz))


def held_sensor_response(bandwidth_hz: float | None, hold_hz: float, freq: np.ndarray) -> np.ndarray:
    """What a first-order sensor of bandwidth ``fc`` [Hz] does to a signal held at ``hold_hz``, sampled at
    the hold instants, over the hold itself: the exact discrete response (1 - a) z^-1 / (1 - a z^-1),
    a = exp(-2 pi fc T), z = exp(j 2 pi f T), T = 1/hold_hz, divided by the hold's
    :func:`~pipeline.model.frf.zoh_factor` (which the plant sees as well).  It tends to
    1/(1 + j f/fc) for f << hold_hz; the difference is the sensor's aliasing of the hold's steps.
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
    def of_campaign(cls, processed: Path) -> MeasurementChain:
        """The chain of an ingested campaign (``processed/NAME/logger.json``; none without one)."""
        logger = logger_info(processed)
        channels = logger.get("channels", {})
        bandwidths = {k: float(v["bandwidth_hz"]) for k, v in channels.items()
                      if isinstance(v, dict) and v.get("bandwidth_hz")}
        commands = frozenset(k for k, v in channels.items() if isinstance(v, dict) and v.get("command") is True)
        return cls(logger.get("input_hold_hz"), bandwidths, commands)

    def input_hold_hz(self, inp: str) -> float | None:
        """The hold that enters FRFs of input ``inp``: ``hold_hz`` for a logged command, else None."""
        return self.hold_hz if inp in self.commands else None

    def response(self, freq: np.ndarray, inp: str, out: str) -> np.ndarray:
        """The factor on the model FRF ``out``/``inp`` at ``freq`` [Hz]: the hold of a commanded input
        (:func:`pipeline.model.frf.zoh_factor`) times S_out/S_in.

        A sensor on a held input (a torque meter on a motor whose drive holds its torque at ``hold_hz``)
        sees a staircase: its samples are those of :func:`held_sensor_response`, not of the continuous
        first-order S (0.19 deg apart at 100 Hz for a 1 kHz meter held at 10 kHz).
        """
        hold = self.input_hold_hz(inp)
        chain = zoh_factor(freq, hold) if hold else np.ones(np.shape(freq), complex)
        bw_in = self.bandwidths.get(inp)
        s_in = held_sensor_response(bw_in, self.hold_hz, freq) if self.hold_hz and not hold else \
            sensor_response(bw_in, freq)
        return chain * sensor_response(self.bandwidths.get(out), freq) / s_in


def frf_outputs(rec: TestRecord) -> tuple[str, list[tuple[str, str]]]:
    """The input of a chirp test's FRFs and its (output, FRF name) pairs: the kind's, then the entry's
    ``frf_pairs`` (named ``<out>_<in>``).

    Raises
    ------
    ConfigError
        A ``frf_pairs`` entry that is not ``[input, output]`` with the kind's input.
    """
    inp, outs, names = KIND_FRFS[rec.kind]
    pairs = list(zip(outs, names, strict=True))
    for p in rec.entry.get("frf_pairs", []):
        if not (isinstance(p, list) and len(p) == 2 and p[0] == inp):
            msg = f"test {rec.test_id!r}: frf_pairs entries must be [input, output] with input {inp!r}, got {p!r}"
            raise ConfigError(msg)
        pairs.append((p[1], f"{p[1]}_{p[0]}"))
    return inp, pairs


def estimate_test(rec: TestRecord, params: BenchParameters, settings: FrfSettings,
                  chain: MeasurementChain | None = None) -> FrfResult:
    """FRFs of one ingested chirp test (Welch, or the local polynomial method).

    The model FRF stored beside each estimate is seen through the same measurement ``chain``
    (:class:`MeasurementChain`: a commanded input's hold and the first-order sensors).
    """
    chain = chain or MeasurementChain()
    if rec.kind not in KIND_FRFS:
        msg = f"test {rec.test_id!r}: kind {rec.kind!r} defines no FRF (chirp kinds: {', '.join(KIND_FRFS)})"
        raise ConfigError(msg)
    inp, outputs = frf_outputs(rec)
    pairs = [(inp, o, n) for o, n in outputs]
    for _, o, _ in pairs:
        if o not in rec.signals or inp not in rec.signals:
            missing = inp if inp not in rec.signals else o
            msg = f"test {rec.test_id!r}: signal {missing!r} is not in the ingested record"
            raise FormatError(msg)
    f_lo, f_hi = _excitation_band(rec.entry, inp)
    outs_all = tuple(o for _, o, _ in pairs)
    u, ys = rec.signals[inp].values, [rec.signals[o].values for o in outs_all]
    sigma = None
    if settings.estimator == "lpm":
        lp = lpm_frf(u, ys, rec.fs, f_lo or 0.0, f_hi or rec.fs / 2, half_width=settings.lpm_half_width,
                     order=settings.lpm_order)
        freq, H, coh, sigma, Puu, Pyy = lp.freq, lp.H, lp.equivalent_coherence(), lp.sigma, lp.Puu, lp.Pyy
        threshold = 1.0 / (1.0 + 2.0 * settings.max_rel_error**2)
        nper, n_seg = rec.n, 1
        method: dict[str, Any] = {"lpm": {"half_width": lp.half_width, "order": lp.order, "dof": lp.dof,
                                          "max_rel_error": settings.max_rel_error}}
        # a bin whose 2n+1 window reaches past the chirp's band fits a polynomial to bins without
        # excitation: 20 standard errors off at the synthetic chirp's start, so it is not valid
        reach = lp.half_width * rec.fs / rec.n
        valid_lo = f_lo + reach if f_lo is not None else None
        valid_hi = f_hi - reach if f_hi is not None else None
    else:
        nper = settings.welch.nperseg or default_nperseg(rec.n, rec.fs, f_lo)
        noverlap = settings.welch.noverlap if settings.welch.noverlap is not None else int(round(settings.overlap * nper))
        ws = replace(settings.welch, nperseg=nper, noverlap=noverlap)
        est = welch_frf(u, ys, rec.fs, ws)
        freq, H, coh, Puu, Pyy, n_seg = est.freq, est.frf(settings.estimator), est.coherence(), est.Puu, est.Pyy, \
            est.n_segments
        threshold = settings.coherence_threshold
        method = {"welch": asdict(ws)}
        valid_lo, valid_hi = f_lo, f_hi
    valid, bands = [], []
    for i in range(len(pairs)):
        m, lo, hi = validity_band(freq, coh[i], threshold, valid_lo, valid_hi)
        valid.append(m)
        bands.append((lo, hi))
    model = model_frf(params, rec.entry, rec.kind, inp, outs_all, freq)
    model = model * np.array([chain.response(freq, inp, o) for o in outs_all])
    bw = chain.bandwidths
    s = {"estimator": settings.estimator, "coherence_threshold": threshold, **method,
         "input_hold_hz": chain.input_hold_hz(inp),
         "sensor_bandwidths_hz": {k: bw[k] for k in (inp, *outs_all) if k in bw}}
    return FrfResult(test_id=rec.test_id, kind=rec.kind, input=inp, names=tuple(n for *_, n in pairs),
                     outputs=outs_all, freq=freq, H=H, coherence=coh, valid=np.array(valid),
                     band=np.array(bands, dtype=float), model=model, Puu=Puu, Pyy=Pyy, nperseg=nper,
                     n_segments=n_seg, settings=s, sigma=sigma)


#: Degree of freedom (0-based) of each speed signal a simulation gives.
_SPEED_DOF = {f"w{i}": i - 1 for i in range(1, 7)}


def estimator_bias(rec: TestRecord, params: BenchParameters, settings: dict[str, Any],
                   input_hold_hz: float | None, simulated: tuple[TestSimulation, int] | None = None
                   ) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """What the FRF estimator itself does to the model: the test simulated with ``params`` (same inputs,
    gears and gains), estimated with the same Welch settings and estimator as the measurement
    (``settings``, the FRF file's ``settings_json``), over the model FRF seen through the input hold.

    For a lightly damped mode swept by a chirp the Welch estimate is biased even without noise (the
    windows cut the ringing that outlasts the excitation): this factor is that bias, by FRF name, as
    ``(freq, factor)`` on the estimate's bins.  Multiplying the model by it compares like with like.
    ``simulated`` is the test's :func:`~pipeline.signals.benchtest.simulate_record` when already at hand.
    """
    inp, outputs = frf_outputs(rec)
    pairs = [(o, n) for o, n in outputs if o in _SPEED_DOF]
    sim, m = simulated or simulate_record(rec, params, input_hold_hz)
    u = {"T1": sim.T1, "T6": sim.T6, "w_ref": sim.omega_ref}[inp][::m]
    ys = [sim.omega[::m, _SPEED_DOF[o]] for o, _ in pairs]
    if settings.get("estimator") == "lpm":
        lo, hi = _excitation_band(rec.entry, inp)
        lp = settings["lpm"]
        est = lpm_frf(u, ys, rec.fs, lo or 0.0, hi or rec.fs / 2, half_width=lp["half_width"], order=lp["order"])
        freq, Hs = est.freq, est.H
    else:
        w = settings.get("welch", {})
        ws = WelchSettings(nperseg=w.get("nperseg"), noverlap=w.get("noverlap"), window=w.get("window", "hann"),
                           detrend=w.get("detrend", "constant"), average=w.get("average", "mean"))
        welch = welch_frf(u, ys, rec.fs, ws)
        freq, Hs = welch.freq, welch.frf(settings.get("estimator", "H1"))
    model = model_frf(params, rec.entry, rec.kind, inp, tuple(o for o, _ in pairs), freq)
    model = model * zoh_factor(freq, rec.fs * m)
    with np.errstate(divide="ignore", invalid="ignore"):
        return {n: (freq, Hs[i] / model[i]) for i, (_, n) in enumerate(pairs)}


def write_frf(path: Path, r: FrfResult, source_sha256: str) -> Path:
    """Write an FRF result as HDF5 (atomically)."""
    with atomic_path(path) as tmp, h5py.File(tmp, "w", track_order=True) as f:
        f.attrs.update({"benchcal_file": "frf", "tool_version": __version__, "test_id": r.test_id, "kind": r.kind,
                        "input": r.input, "nperseg": r.nperseg, "n_segments": r.n_segments,
                        "settings_json": json.dumps(r.settings, sort_keys=True), "source_sha256": source_sha256})
        f.create_dataset("freq", data=r.freq).attrs["unit"] = "Hz"
        f.create_dataset("Puu", data=r.Puu)
        for i, name in enumerate(r.names):
            g = f.create_group(name)
            g.attrs.update({"input": r.input, "output": r.outputs[i], "band_low_hz": r.band[i, 0],
                            "band_high_hz": r.band[i, 1]})
            g.create_dataset("H", data=r.H[i])
            g.create_dataset("coherence", data=r.coherence[i])
            g.create_dataset("valid", data=r.valid[i])
            g.create_dataset("model", data=r.model[i])
            g.create_dataset("Pyy", data=r.Pyy[i])
            if r.sigma is not None:
                g.create_dataset("sigma", data=r.sigma[i])
    return Path(path)


def read_frf(path: Path) -> dict[str, dict[str, Any]]:
    """The FRFs of a file written by :func:`write_frf`, by name (freq, H, coherence, valid, model, band)."""
    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("benchcal_file") != "frf":
                msg = f"{path}: not a benchcal FRF file"
                raise FormatError(msg)
            freq = f["freq"][...]
            out = {}
            for name, g in f.items():
                if isinstance(g, h5py.Group):
                    out[name] = {"freq": freq, "H": g["H"][...], "coherence": g["coherence"][...],
                                 "valid": g["valid"][...], "model": g["model"][...],
                                 "band": (float(g.attrs["band_low_hz"]), float(g.attrs["band_high_hz"])),
                                 "input": str(g.attrs["input"]), "output": str(g.attrs["output"]),
                                 "sigma": g["sigma"][...] if "sigma" in g else None}
            return out
    except OSError as err:
        msg = f"{path}: cannot read the FRF file: {err}"
        raise FormatError(msg) from None


def campaign_params(processed: Path) -> BenchParameters:
    """The campaign's bench parameters (``bench.toml`` copied by ingest), else Table 1."""
    p = processed / "bench.toml"
    return load_params(p if p.is_file() else None)


def frf_campaign(processed: Path, settings: FrfSettings = FrfSettings(), *, input_hold_hz: float | None = None,
                 progress: Progress | None = None) -> StageResult:
    """FRFs of every chirp test of an ingested campaign; other kinds are skipped, failures isolated.

    ``input_hold_hz`` overrides the logged hold rate of commanded inputs.
    """
    processed = Path(processed)
    files = sorted((processed / "tests").glob("*.h5"))
    if not files:
        msg = f"{processed}: no ingested tests (run 'benchcal ingest' first)"
        raise ConfigError(msg)
    params = campaign_params(processed)
    chain = MeasurementChain.of_campaign(processed)
    if input_hold_hz is not None:
        chain = replace(chain, hold_hz=input_hold_hz)
    res = StageResult()
    for i, path in enumerate(files):
        if progress:
            progress(path.stem, i, len(files))
        try:
            rec = read_test_record(path)
            if rec.kind not in KIND_FRFS:
                res.skipped.append(rec.test_id)
                continue
            r = estimate_test(rec, params, settings, chain)
            res.written[rec.test_id] = write_frf(processed / "frf" / f"{rec.test_id}.h5", r,
                                                 str(rec.provenance.get("source_sha256", "")))
        except BenchcalError as err:
            res.failed[path.stem] = str(err)
    return res


def logger_info(processed: Path) -> dict[str, Any]:
    """What ingest kept of the manifest's [logger] and [channels] (``logger.json``), or {}."""
    p = processed / "logger.json"
    return json.loads(p.read_text()) if p.is_file() else {}
