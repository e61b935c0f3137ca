"""Stage ``validate``: the experiment against the model -> ``processed/NAME/validation.h5``.

- Frequency domain: every measured FRF against the model (identified parameters, the gains the drive ran
  with) inside its validity band; the Table 2 requirements on the measured closed-loop FRFs where the band
  holds them, beside the model's values.
- Time domain: every step test against its simulation with the same input.
- Linearity: torque sign inversions in the measured T6 and T1 and in the model's MT torque (preload too
  small for the excitation), and where the coherence drops inside the chirp's band.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pipeline import __version__
from pipeline.errors import BenchcalError, ConfigError
from pipeline.io.config import load_params, load_requirements
from pipeline.io.results import read_h5_attrs, write_arrays_h5
from pipeline.io.store import read_test_record
from pipeline.io.tables import to_json
from pipeline.model.frf import make_plant
from pipeline.model.params import BenchParameters, GearPair, entry_gains
from pipeline.model.requirements import Requirements, requirement_metrics
from pipeline.signals.benchtest import TestSimulation, simulate_record
from pipeline.signals.conditioning import Channel, TestRecord
from pipeline.signals.excitation import LogChirp, excitation_from_entry
from pipeline.stages.common import find_excitation
from pipeline.stages.frf import (
    KIND_FRFS,
    MeasurementChain,
    estimator_bias,
    model_frf,
    read_frf,
)
from pipeline.stages.steps import STEP_KINDS, step_metrics
from pipeline.validate.core import (
    IMPACT_RATIO,
    frf_error,
    impact_ratio,
    measured_metrics,
    rms,
    sign_inversions,
)

#: Step metrics compared between measurement and simulation.
STEP_COMPARED = ("rise_time", "settling_time", "overshoot_pct", "peak", "peak_time", "final")
DIST_COMPARED = ("peak_deviation", "peak_deviation_pct", "peak_time", "recovery_time")
#: A measured FRF further from the model than this (worst |error|) is reported as a finding.
MISMATCH_DB, MISMATCH_DEG = 3.0, 20.0


@dataclass
class Validation:
    """What ``validate`` found: every table of ``validation.h5``'s ``summary_json``, and the arrays."""

    params_source: str
    frf: list[dict[str, Any]] = field(default_factory=list)
    requirements: list[dict[str, Any]] = field(default_factory=list)
    steps: list[dict[str, Any]] = field(default_factory=list)
    step_errors: list[dict[str, Any]] = field(default_factory=list)
    findings: list[dict[str, Any]] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)
    arrays: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def passed(self) -> bool:
        """Every requirement evaluated passed."""
        return all(r["passed"] for r in self.requirements)

    def summary(self) -> dict[str, Any]:
        """Everything but the arrays, as plain data."""
        return {"params_source": self.params_source, "passed": self.passed, "frf": self.frf,
                "requirements": self.requirements, "steps": self.steps, "step_errors": self.step_errors,
                "findings": self.findings, "failed": self.failed}


def _finding(test_id: str, check: str, severity: str, message: str, **where: float | None) -> dict[str, Any]:
    return {"test_id": test_id, "check": check, "severity": severity, "message": message,
            "time_s": where.get("time_s"), "frequency_hz": where.get("frequency_hz")}


def _chirp_frequency(rec: TestRecord, t: float) -> float | None:
    for e in rec.entry.get("excitation", []):
        if e.get("type") == "log_chirp":
            ch = excitation_from_entry(e)
            assert isinstance(ch, LogChirp)
            if ch.t_start <= t <= ch.t_start + ch.t1:
                return float(ch.frequency(np.array([t]))[0])
    return None


def linearity_findings(rec: TestRecord, sim: TestSimulation, m: int) -> list[dict[str, Any]]:
    """Torque sign inversions in the measured T6 and T1, and in the model's MT torque T_GB2 (the preload
    check) with the impact peaks they leave in the measured T6 against the simulation."""
    out = []
    t = rec.time()

    def where(time: float) -> tuple[float | None, str]:
        f = _chirp_frequency(rec, time)
        return f, f" (chirp at {f:.3g} Hz)" if f else ""

    for name in ("T6", "T1"):
        if name in rec.signals:
            inv = sign_inversions(t, rec.signals[name].values)
            if inv.count:
                f, at = where(float(inv.times[0]))
                out.append(_finding(rec.test_id, "torque_sign_inversion", "info",
                                    f"measured {name} changes sign {inv.count} times (range {inv.minimum:.4g} to "
                                    f"{inv.maximum:.4g} N m), first at {inv.times[0]:.4g} s{at}",
                                    time_s=float(inv.times[0]), frequency_hz=f))
    inv = sign_inversions(sim.t, sim.T_GB2)
    if inv.count:
        f, at = where(float(inv.times[0]))
        text = (f"the model's MT torque changes sign {inv.count} times (range {inv.minimum:.4g} to "
                f"{inv.maximum:.4g} N m), first at {inv.times[0]:.4g} s{at}: the preload is too small for the "
                "excitation, so gear backlash opens a dead band there")
        if "T6" in rec.signals:
            ratio = impact_ratio(t, rec.signals["T6"].values - sim.T6[::m], inv.times)
            text += (f"; measured T6 departs from the linear model there by {ratio:.3g}x its RMS residual "
                     "elsewhere: impact peaks (dead band, Fig. 27)" if ratio > IMPACT_RATIO else
                     f"; no impact peaks in the measured T6 (residual there {ratio:.3g}x the RMS elsewhere)")
        out.append(_finding(rec.test_id, "preload", "warning", text, time_s=float(inv.times[0]), frequency_hz=f))
    return out


def _frf_part(v: Validation, processed: Path, rec: TestRecord, params: BenchParameters,
              chain_of: MeasurementChain, groups: dict[tuple, dict[str, Any]],
              simulated: tuple[TestSimulation, int]) -> None:
    path = processed / "frf" / f"{rec.test_id}.h5"
    frfs = read_frf(path)
    bias = estimator_bias(rec, params, json.loads(read_h5_attrs(path)["settings_json"]), chain_of.hold_hz,
                          simulated)
    ex = next((e for e in rec.entry.get("excitation", []) if e.get("type") == "log_chirp"), None)
    gains = entry_gains(rec.entry)
    gears = GearPair(rec.entry["g1"], rec.entry["g2"])
    for name, x in frfs.items():
        lo, hi = x["band"]
        sel = x["valid"] & (x["freq"] >= lo) & (x["freq"] <= hi)
        f = x["freq"][sel]
        if f.size == 0:
            v.findings.append(_finding(rec.test_id, "coherence", "warning",
                                       f"{name}: no bin reaches the coherence threshold; nothing to compare"))
            continue
        chain = chain_of.response(f, x["input"], x["output"])
        model = model_frf(params, rec.entry, rec.kind, x["input"], (x["output"],), f)[0] * chain
        err = frf_error(f, x["H"][sel], model)
        # the model as the estimator sees it: what is left is the model's error, not the estimator's
        model_est = model * bias[name][1][sel] if name in bias else model
        err_est = frf_error(f, x["H"][sel], model_est)
        v.frf.append({"test_id": rec.test_id, "name": name, "kind": rec.kind, "gears": str(gears),
                      "band_low_hz": lo, "band_high_hz": hi, **err.summary(),
                      **{f"{k}_est": val for k, val in err_est.summary().items() if k != "bins"}})
        key = f"frf/{rec.test_id}/{name}"
        v.arrays.update({f"{key}/freq": f, f"{key}/measured": x["H"][sel], f"{key}/model": model,
                         f"{key}/model_estimated": model_est,
                         f"{key}/mag_error_db": err.mag_db, f"{key}/phase_error_deg": err.phase_deg})
        if abs(err.mag_db_worst) > MISMATCH_DB or abs(err.phase_deg_worst) > MISMATCH_DEG:
            v.findings.append(_finding(rec.test_id, "model_mismatch", "warning",
                                       f"{name}: measured differs from the model by {err.mag_db_worst:+.2f} dB at "
                                       f"{err.f_mag_worst_hz:.4g} Hz and {err.phase_deg_worst:+.1f} deg at "
                                       f"{err.f_phase_worst_hz:.4g} Hz (RMS {err.mag_db_rms:.2f} dB, "
                                       f"{err.phase_deg_rms:.1f} deg)", frequency_hz=err.f_mag_worst_hz))
        if ex is not None:
            f0, f1 = sorted((float(ex["f0_hz"]), float(ex["f1_hz"])))
            if hi < 0.9 * f1:
                v.findings.append(_finding(rec.test_id, "coherence_drop", "info",
                                           f"{name}: coherence falls below the threshold above {hi:.4g} Hz; the "
                                           f"chirp reaches {f1:.4g} Hz", frequency_hz=hi))
            if lo > 1.1 * f0:
                v.findings.append(_finding(rec.test_id, "coherence_drop", "info",
                                           f"{name}: coherence reaches the threshold only from {lo:.4g} Hz; the "
                                           f"chirp starts at {f0:.4g} Hz", frequency_hz=lo))
        if name in ("G6_RST", "G6_DR") and gains is not None:
            g = groups.setdefault((str(gears), gains), {"tests": [], "measured": {}})
            g["tests"].append(rec.test_id)
            as_estimated = measured_metrics(name, f, model_est / chain)
            for metric, mm in measured_metrics(name, f, x["H"][sel] / chain).items():
                g["measured"][metric] = (mm, rec.test_id, as_estimated[metric].value)


def _requirements_part(v: Validation, params: BenchParameters, req: Requirements,
                       groups: dict[tuple, dict[str, Any]]) -> None:
    for (gears, gains), g in groups.items():
        model = requirement_metrics(make_plant(params, GearPair.parse(gears)),
                                    np.array([[gains.kp, gains.ki, gains.kd, gains.tf]]))
        for metric, kind, limit in req.limits():
            mv = float(model[metric][0])
            meas, test_id, as_est = g["measured"].get(metric, (None, None, None))
            value = meas.value if meas is not None and meas.value is not None else None
            note = meas.note if meas is not None else ("theta4' is not measured" if metric.startswith("G4") else
                                                       "no test measures it")
            used = value if value is not None else mv
            ok = used <= limit if kind == "max" else used >= limit
            v.requirements.append({"gears": gears, "gains": {"kp": gains.kp, "ki": gains.ki, "kd": gains.kd,
                                                             "tf": gains.tf},
                                   "metric": metric, "kind": kind, "limit": limit, "model": mv,
                                   "model_as_estimated": as_est, "measured": value,
                                   "test_id": test_id, "note": note, "source": "measured" if value is not None
                                   else "model", "passed": bool(ok)})


def _step_part(v: Validation, rec: TestRecord, sim: TestSimulation, m: int) -> None:
    if "w6" not in rec.signals:
        msg = f"test {rec.test_id!r}: a step test needs the signal 'w6'"
        raise ConfigError(msg)
    measured = step_metrics(rec)
    sim_rec = TestRecord(test_id=rec.test_id, kind=rec.kind, entry=rec.entry, fs=rec.fs, t0=rec.t0,
                         signals={"w6": Channel("w6", rec.t0, rec.fs, sim.omega[::m, 5], "rad/s", "model")},
                         provenance={})
    simulated = step_metrics(sim_rec)
    ms, ss = measured["signals"]["w6"], simulated["signals"]["w6"]
    for k in STEP_COMPARED:
        v.steps.append({"test_id": rec.test_id, "kind": rec.kind, "response": "w6 step", "metric": k,
                        "measured": ms[k], "simulated": ss[k],
                        "difference": None if ms[k] is None or ss[k] is None else ms[k] - ss[k]})
    if "disturbance" in measured:
        md, sd = measured["disturbance"], simulated["disturbance"]
        for k in DIST_COMPARED:
            v.steps.append({"test_id": rec.test_id, "kind": rec.kind, "response": "T1 step", "metric": k,
                            "measured": md[k], "simulated": sd[k],
                            "difference": None if md[k] is None or sd[k] is None else md[k] - sd[k]})
    w_meas = rec.signals["w6"].values
    w_sim = sim.omega[::m, 5]
    ref = find_excitation(rec.entry, "w_ref", "step")
    height = abs(float(ref["height"])) if ref else float(np.ptp(w_sim)) or 1.0
    e = rms(w_meas - w_sim)
    v.step_errors.append({"test_id": rec.test_id, "kind": rec.kind, "rms_error_rad_s": e,
                          "rms_error_pct_of_step": 100.0 * e / height})
    key = f"steps/{rec.test_id}"
    v.arrays.update({f"{key}/t": rec.time(), f"{key}/measured_w6": w_meas, f"{key}/simulated_w6": w_sim,
                     f"{key}/w_ref": sim.omega_ref[::m] if sim.omega_ref is not None else w_sim * np.nan})


def validate_campaign(processed: Path, *, params_file: Path | None = None,
                      requirements_file: Path | None = None) -> tuple[Validation, Path]:
    """Validate a processed campaign and write ``validation.h5``.

    The model uses ``params_file``, else the campaign's ``model/identified.toml`` (from ``fit``), else its
    ``bench.toml``, else Table 1.  One test's failure is recorded and the others go on.
    """
    processed = Path(processed)
    files = sorted((processed / "tests").glob("*.h5"))
    if not files:
        msg = f"{processed}: no ingested tests (run 'benchcal ingest' first)"
        raise ConfigError(msg)
    if params_file is None:
        for cand in (processed / "model" / "identified.toml", processed / "bench.toml"):
            if cand.is_file():
                params_file = cand
                break
    params = load_params(params_file)
    req = load_requirements(requirements_file)
    chain_of = MeasurementChain.of_campaign(processed)
    hold = chain_of.hold_hz
    source = "Table 1"
    if params_file is not None:
        pf = Path(params_file).resolve()
        # inside the campaign: relative to it, so that the result does not depend on where the store is
        source = pf.relative_to(processed.resolve()).as_posix() if pf.is_relative_to(processed.resolve()) else str(params_file)
    v = Validation(params_source=source)
    groups: dict[tuple, dict[str, Any]] = {}
    for path in files:
        try:
            rec = read_test_record(path)
            if rec.kind not in KIND_FRFS and rec.kind not in STEP_KINDS:
                continue
            if rec.kind in KIND_FRFS and not (processed / "frf" / f"{rec.test_id}.h5").is_file():
                msg = f"test {rec.test_id!r}: no FRF file (run 'benchcal frf' first)"
                raise ConfigError(msg)
            sim, m = simulate_record(rec, params, hold)
            if rec.kind in KIND_FRFS:
                _frf_part(v, processed, rec, params, chain_of, groups, (sim, m))
            else:
                _step_part(v, rec, sim, m)
            v.findings.extend(linearity_findings(rec, sim, m))
        except BenchcalError as err:
            v.failed[path.stem] = str(err)
    _requirements_part(v, params, req, groups)
    out = write_arrays_h5(processed / "validation.h5", v.arrays,
                          {"benchcal_file": "validation", "tool_version": __version__,
                           "summary_json": to_json(v.summary())})     # NaN and infinities as null
    return v, out


def read_validation(processed: Path) -> dict[str, Any]:
    """The summary tables of ``processed/NAME/validation.h5``."""
    return json.loads(read_h5_attrs(Path(processed) / "validation.h5", kind="validation")["summary_json"])
