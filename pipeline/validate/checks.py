"""The validation checks of one campaign: the experiment against the model, as pure functions.

- Frequency domain (:func:`check_frf_test`): every measured FRF against the model (identified parameters,
  the gains the drive ran with) inside its validity band, exact and as the estimator sees it.
- Requirements (:func:`requirement_rows`): Table 2 on the measured closed-loop FRFs where the band holds
  them, beside the model's values; the pass rule is :func:`pipeline.model.requirements.assess`.
- Time domain (:func:`check_step_test`): every step test against its simulation with the same input.
- Linearity (:func:`linearity_findings`): torque sign inversions in the measured T6 and T1 and in the
  model's MT torque (preload too small for the excitation), and where the coherence drops in the band.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pipeline.errors import ConfigError
from pipeline.model.drive import IDEAL, Drive
from pipeline.model.frf import make_plant
from pipeline.model.params import BenchParameters, Gains, GearPair, entry_gains
from pipeline.model.requirements import Requirements, assess, requirement_metrics
from pipeline.records import Channel, TestRecord
from pipeline.signals.benchtest import TestSimulation
from pipeline.signals.chain import MeasurementChain
from pipeline.signals.excitation import LogChirp, excitation_from_entry, find_excitation
from pipeline.signals.frfest import band_edge_reasons, record_model
from pipeline.signals.spectral import band_bins
from pipeline.signals.stepinfo import record_step_metrics
from pipeline.validate.core import (
    IMPACT_RATIO,
    MeasuredMetric,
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


@dataclass(frozen=True)
class MeasuredRequirement:
    """A Table 2 metric measured on one closed-loop FRF, beside the model's value as the estimator sees it."""

    gears: str
    gains: Gains
    metric: str
    measured: MeasuredMetric
    test_id: str
    model_as_estimated: float | None


@dataclass(frozen=True, eq=False)
class TestCheck:
    """What the checks found on one test: table rows, findings, arrays and the measured metrics."""

    frf: tuple[dict[str, Any], ...] = ()
    steps: tuple[dict[str, Any], ...] = ()
    step_errors: tuple[dict[str, Any], ...] = ()
    findings: tuple[dict[str, Any], ...] = ()
    measured: tuple[MeasuredRequirement, ...] = ()
    arrays: Mapping[str, np.ndarray] = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class Validation:
    """What the validation found: every table of ``validation.h5``'s summary, and the arrays."""

    params_source: str
    frf: tuple[dict[str, Any], ...]
    requirements: tuple[dict[str, Any], ...]
    steps: tuple[dict[str, Any], ...]
    step_errors: tuple[dict[str, Any], ...]
    findings: tuple[dict[str, Any], ...]
    failed: Mapping[str, str]
    arrays: Mapping[str, np.ndarray]
    #: the drive the model's loop closes through (its keys that differ from Eq. 6; empty: the ideal drive)
    drive: Mapping[str, Any] = field(default_factory=dict)

    @property
    def passed(self) -> bool:
        """Every requirement evaluated passed."""
        return all(r["passed"] for r in self.requirements)

    def summary(self) -> dict[str, Any]:
        """Everything but the arrays, as plain data."""
        return {"params_source": self.params_source, "passed": self.passed, "frf": list(self.frf),
                "requirements": list(self.requirements), "steps": list(self.steps),
                "step_errors": list(self.step_errors), "findings": list(self.findings), "failed": dict(self.failed),
                "drive": dict(self.drive)}


def finding(test_id: str, check: str, severity: str, message: str, **where: float | None) -> dict[str, Any]:
    """One finding: the test, the check, its severity (``warning``/``info``), a message and where."""
    return {"test_id": test_id, "check": check, "severity": severity, "message": message,
            "time_s": where.get("time_s"), "frequency_hz": where.get("frequency_hz")}


def _chirp_frequency(rec: TestRecord, t: float) -> float | None:
    for e in rec.entry.get("excitation", []):
        if e.get("type") == "log_chirp":
            ch = excitation_from_entry(e)
            if isinstance(ch, LogChirp) and ch.t_start <= t <= ch.t_start + ch.t1:
                return float(ch.frequency(np.array([t]))[0])
    return None


def linearity_findings(rec: TestRecord, sim: TestSimulation, m: int) -> list[dict[str, Any]]:
    """Torque sign inversions and the impact peaks they leave (the preload check).

    Torque sign inversions in the measured T6 and T1, and in the model's MT torque T_GB2 (the preload check) with the
    impact peaks they leave in the measured T6 against the simulation.
    """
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
                out.append(finding(rec.test_id, "torque_sign_inversion", "info",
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
        out.append(finding(rec.test_id, "preload", "warning", text, time_s=float(inv.times[0]), frequency_hz=f))
    return out


def _band_findings(rec: TestRecord, name: str, x: Mapping[str, Any], settings: Mapping[str, Any] | None,
                   ex: dict[str, Any] | None) -> list[dict[str, Any]]:
    """A finding for each edge of the validity band inside the chirp's sweep, naming what sets it."""
    if ex is None:
        return []
    lo, hi = (float(v) for v in x["band"])
    f0, f1 = sorted((float(ex["f0_hz"]), float(ex["f1_hz"])))
    low, high = ("the coherence", "the coherence") if settings is None else band_edge_reasons(rec.entry, x, settings)
    out = []
    if hi < 0.9 * f1:
        out.append(finding(rec.test_id, "band_edge", "info", f"{name}: the validity band ends at {hi:.4g} Hz, "
                           f"set by {high}; the chirp reaches {f1:.4g} Hz", frequency_hz=hi))
    if lo > 1.1 * f0:
        out.append(finding(rec.test_id, "band_edge", "info", f"{name}: the validity band starts at {lo:.4g} Hz, "
                           f"set by {low}; the chirp starts at {f0:.4g} Hz", frequency_hz=lo))
    return out


def check_frf_test(rec: TestRecord, frfs: Mapping[str, Mapping[str, Any]],
                   bias: Mapping[str, tuple[np.ndarray, np.ndarray]], params: BenchParameters,
                   chain_of: MeasurementChain, settings: Mapping[str, Any] | None = None,
                   drive: Drive = IDEAL) -> TestCheck:
    """One chirp test's FRFs against the model, exact and seen through the estimator.

    One chirp test's FRFs (``frfs``, by name, as the FRF file holds them) against the model, exact and seen through
    the estimator (``bias``: :func:`~pipeline.signals.frfest.estimator_bias`).
    """
    ex = next((e for e in rec.entry.get("excitation", []) if e.get("type") == "log_chirp"), None)
    gains = entry_gains(rec.entry)
    gears = GearPair(rec.entry["g1"], rec.entry["g2"])
    rows, findings, measured, arrays = [], [], [], {}
    for name, x in frfs.items():
        lo, hi = x["band"]
        sel = band_bins(x["freq"], x["valid"], x["band"])
        f = x["freq"][sel]
        if f.size == 0:
            findings.append(finding(rec.test_id, "coherence", "warning",
                                    f"{name}: no bin reaches the coherence threshold; nothing to compare"))
            continue
        chain = chain_of.response(f, x["input"], x["output"])
        model = record_model(params, rec, x["input"], (x["output"],), f, drive)[0] * chain
        err = frf_error(f, x["H"][sel], model)
        # the model as the estimator sees it: what is left is the model's error, not the estimator's
        model_est = model * bias[name][1][sel] if name in bias else model
        err_est = frf_error(f, x["H"][sel], model_est)
        rows.append({"test_id": rec.test_id, "name": name, "kind": rec.kind, "gears": str(gears),
                     "band_low_hz": lo, "band_high_hz": hi, **err.summary(),
                     **{f"{k}_est": val for k, val in err_est.summary().items() if k != "bins"}})
        key = f"frf/{rec.test_id}/{name}"
        arrays.update({f"{key}/freq": f, f"{key}/measured": x["H"][sel], f"{key}/model": model,
                       f"{key}/model_estimated": model_est,
                       f"{key}/mag_error_db": err.mag_db, f"{key}/phase_error_deg": err.phase_deg})
        if abs(err.mag_db_worst) > MISMATCH_DB or abs(err.phase_deg_worst) > MISMATCH_DEG:
            findings.append(finding(rec.test_id, "model_mismatch", "warning",
                                    f"{name}: measured differs from the model by {err.mag_db_worst:+.2f} dB at "
                                    f"{err.f_mag_worst_hz:.4g} Hz and {err.phase_deg_worst:+.1f} deg at "
                                    f"{err.f_phase_worst_hz:.4g} Hz (RMS {err.mag_db_rms:.2f} dB, "
                                    f"{err.phase_deg_rms:.1f} deg)", frequency_hz=err.f_mag_worst_hz))
        findings.extend(_band_findings(rec, name, x, settings, ex))
        if name in ("G6_RST", "G6_DR") and gains is not None:
            dense = np.geomspace(0.05, 300.0, 6000)            # where the model's curve has its peak
            peak_hz = float(dense[np.argmax(np.abs(record_model(params, rec, x["input"], (x["output"],), dense,
                                                                drive)[0]))])
            as_estimated = measured_metrics(name, f, model_est / chain, peak_hz)
            for metric, mm in measured_metrics(name, f, x["H"][sel] / chain, peak_hz).items():
                measured.append(MeasuredRequirement(str(gears), gains, metric, mm, rec.test_id,
                                                    as_estimated[metric].value))
    return TestCheck(frf=tuple(rows), findings=tuple(findings), measured=tuple(measured), arrays=arrays)


def requirement_rows(params: BenchParameters, req: Requirements, measured: list[MeasuredRequirement],
                     drive: Drive = IDEAL) -> list[dict[str, Any]]:
    """Each requirement per (gear pair, gains) that a closed-loop test ran.

    Each requirement per (gear pair, gains) that a closed-loop test ran: measured where a test measured it (the last
    such test), else the model's value; passed by :func:`~pipeline.model.requirements.assess`.
    """
    groups: dict[tuple[str, Gains], dict[str, MeasuredRequirement]] = {}
    for one in measured:
        groups.setdefault((one.gears, one.gains), {})[one.metric] = one
    rows = []
    for (gears, gains), got in groups.items():
        model = requirement_metrics(make_plant(params, GearPair.parse(gears), drive),
                                    np.array([[gains.kp, gains.ki, gains.kd, gains.tf]]))
        used: dict[str, np.ndarray] = {}
        part = []
        for metric, kind, limit in req.limits():
            mv = float(model[metric][0])
            m: MeasuredRequirement | None = got.get(metric)
            value = m.measured.value if m is not None and m.measured.value is not None else None
            note = m.measured.note if m is not None else ("theta4' is not measured" if metric.startswith("G4")
                                                          else "no test measures it")
            used[metric] = np.array(value if value is not None else mv)
            part.append({"gears": gears, "gains": {"kp": gains.kp, "ki": gains.ki, "kd": gains.kd, "tf": gains.tf},
                         "metric": metric, "kind": kind, "limit": limit, "model": mv,
                         "model_as_estimated": m.model_as_estimated if m else None, "measured": value,
                         "test_id": m.test_id if m else None, "note": note,
                         "source": "measured" if value is not None else "model"})
        for row, a in zip(part, assess(used, req), strict=True):
            row["passed"] = bool(a.passed)
        rows.extend(part)
    return rows


#: The time-domain requirements a measured reference step can be held to (they do not depend on the step's
#: height in a linear loop), and the step metric each reads.  The T1-step limits are defined on the Fig. 24
#: scenario's 20 N m at 30 rad/s, so only the tuning evaluates them (on the model).
STEP_REQUIREMENTS: dict[str, str] = {"step_overshoot_pct": "overshoot_pct", "step_rise_time_s": "rise_time",
                                     "step_settling_time_s": "settling_time"}


def step_requirement_rows(req: Requirements, steps: list[dict[str, Any]], entries: Mapping[str, Mapping[str, Any]]
                          ) -> list[dict[str, Any]]:
    """The time-domain limits of ``req`` on every measured reference step (rows as :func:`requirement_rows`)."""
    rows = []
    for metric, kind, limit in req.time_limits():
        key = STEP_REQUIREMENTS.get(metric)
        for r in (x for x in steps if key and x["response"] == "w6 step" and x["metric"] == key):
            g = entry_gains(entries[r["test_id"]]) or Gains()
            value = r["measured"]
            rows.append({"gears": r["gears"], "gains": {"kp": g.kp, "ki": g.ki, "kd": g.kd, "tf": g.tf},
                         "metric": metric, "kind": kind, "limit": limit, "model": r["simulated"],
                         "model_as_estimated": None, "measured": value, "test_id": r["test_id"],
                         "note": "the step test's theta6', filtered as for its step metrics",
                         "source": "measured" if value is not None else "model",
                         "passed": bool(value is not None and value <= limit)})
    return rows


def check_step_test(rec: TestRecord, sim: TestSimulation, m: int) -> TestCheck:
    """One step test's metrics against its simulation's, and the RMS error of theta6' over the test."""
    if "w6" not in rec.signals:
        msg = f"test {rec.test_id!r}: a step test needs the signal 'w6'"
        raise ConfigError(msg)
    measured = record_step_metrics(rec)
    sim_rec = TestRecord(test_id=rec.test_id, kind=rec.kind, entry=rec.entry, fs=rec.fs, t0=rec.t0,
                         signals={"w6": Channel("w6", rec.t0, rec.fs, sim.omega[::m, 5], "rad/s", "model")},
                         provenance={})
    simulated = record_step_metrics(sim_rec)
    rows = []
    for response, part, keys in (("w6 step", "signals", STEP_COMPARED), ("T1 step", "disturbance", DIST_COMPARED)):
        if part not in measured:
            continue
        ms = measured[part]["w6"] if part == "signals" else measured[part]
        ss = simulated[part]["w6"] if part == "signals" else simulated[part]
        rows += [{"test_id": rec.test_id, "kind": rec.kind, "gears": str(GearPair(rec.entry["g1"], rec.entry["g2"])),
                  "response": response, "metric": k, "measured": ms[k], "simulated": ss[k],
                  "difference": None if ms[k] is None or ss[k] is None else ms[k] - ss[k]}
                 for k in keys]
    w_meas, w_sim = rec.signals["w6"].values, sim.omega[::m, 5]
    ref = find_excitation(rec.entry, "w_ref", "step")
    height = abs(float(ref["height"])) if ref else float(np.ptp(w_sim)) or 1.0
    e = rms(w_meas - w_sim)
    errors = ({"test_id": rec.test_id, "kind": rec.kind, "rms_error_rad_s": e,
               "rms_error_pct_of_step": 100.0 * e / height},)
    key = f"steps/{rec.test_id}"
    arrays = {f"{key}/t": rec.time(), f"{key}/measured_w6": w_meas, f"{key}/simulated_w6": w_sim,
              f"{key}/w_ref": sim.omega_ref[::m] if sim.omega_ref is not None else w_sim * np.nan}
    return TestCheck(steps=tuple(rows), step_errors=errors, arrays=arrays)


def combine(params_source: str, params: BenchParameters, req: Requirements, checks: list[TestCheck],
            failed: Mapping[str, str], entries: Mapping[str, Mapping[str, Any]] | None = None,
            drive: Drive = IDEAL) -> Validation:
    """The campaign's validation from its tests' checks, in test order (``entries``: the tests' manifest entries).

    The model's requirement values are those of the loop through ``drive``.
    """
    arrays: dict[str, np.ndarray] = {}
    for c in checks:
        arrays.update(c.arrays)
    steps = [r for c in checks for r in c.steps]
    return Validation(params_source=params_source, frf=tuple(r for c in checks for r in c.frf),
                      requirements=tuple(requirement_rows(params, req, [m for c in checks for m in c.measured],
                                                          drive)
                                         + step_requirement_rows(req, steps, entries or {})),
                      steps=tuple(steps),
                      step_errors=tuple(r for c in checks for r in c.step_errors),
                      findings=tuple(f for c in checks for f in c.findings), failed=dict(failed), arrays=arrays,
                      drive=drive.to_mapping())
