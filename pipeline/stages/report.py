"""Stage ``report``: ``processed/NAME`` -> ``reports/NAME/index.html`` and ``reports/NAME/report.pdf``.

Reads what the other stages wrote (never recomputes a result) and lays it out as one document: summary
and findings first, provenance last.  A part that has not been run is named, with the command that makes it.
"""

from __future__ import annotations

import datetime as dt
import json
import platform
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np

from pipeline import __version__
from pipeline.errors import BenchcalError, ConfigError
from pipeline.io.atomic import atomic_path, write_text_atomic
from pipeline.io.config import load_params
from pipeline.io.results import read_arrays_h5, read_csv_rows, read_h5_attrs
from pipeline.io.store import read_test_entry, read_test_provenance, read_test_record
from pipeline.model.params import TABLE1
from pipeline.model.requirements import METRICS
from pipeline.report import figures
from pipeline.report.document import Document, FigureBlock, Findings, Paragraph, Section, Table
from pipeline.report.html import render_html
from pipeline.report.pdf import render_pdf
from pipeline.stages.frf import logger_info, read_frf
from pipeline.stages.validate import read_validation
from pipeline.tune.analysis import Family

#: The libraries whose versions the provenance lists.
LIBRARIES = ("numpy", "scipy", "pandas", "h5py", "matplotlib", "mcap", "asammdf", "typer", "dask")
#: The sections, in order (HTML ids).
SECTION_KEYS = ("summary", "tests", "frf", "identification", "modal", "sensitivity", "tuning", "validation",
                "steps", "hil", "provenance")


@dataclass(frozen=True)
class ReportResult:
    """The files written and what they hold."""

    html: Path
    pdf: Path
    pages: int
    sections: tuple[str, ...]
    figures: int


def _missing(what: str, command: str) -> Paragraph:
    return Paragraph(f"Not available: {what} has not been run for this campaign ({command}).")


def _entries(processed: Path) -> list[dict[str, Any]]:
    out = []
    for p in sorted((processed / "tests").glob("*.h5")):
        try:
            out.append(read_test_entry(p))
        except BenchcalError:
            continue
    return out


def _summary(processed: Path, val: dict[str, Any] | None, tuning: dict[str, Any] | None,
             run: dict[str, Any] | None, entries: list[dict[str, Any]]) -> Section:
    s = Section("summary", "Summary and findings")
    n_frf = len(list((processed / "frf").glob("*.h5")))
    s.add(Paragraph(f"{len(entries)} tests ingested, {n_frf} with FRFs. "
                    + (f"Model: {val['params_source']}." if val else "")))
    failed = dict(run.get("failed", {})) if run else {}
    if val:
        failed.update({f"validate {k}": v for k, v in val["failed"].items()})
        bad = [r for r in val["requirements"] if not r["passed"]]
        if not val["requirements"]:
            s.add(Paragraph("No closed-loop chirp test: no requirement was evaluated."))
        elif bad:
            s.add(Paragraph("REQUIREMENTS FAILED: " + "; ".join(
                f"{r['metric']} on {r['gears']} = {r['measured'] if r['source'] == 'measured' else r['model']:.4g} "
                f"({r['source']}), limit {r['limit']:g}" for r in bad) + "."))
        else:
            s.add(Paragraph(f"Every requirement passed ({len(val['requirements'])} checked)."))
        s.add(Table(["gears", "metric", "kind", "limit", "measured", "model", "source", "passed"],
                    val["requirements"], caption="Requirements with the gains the drive ran with"))
    else:
        s.add(_missing("validation", "benchcal validate processed/NAME"))
    if tuning:
        verdict = "feasible on every pair" if tuning["feasible"] else f"NOT feasible: {'; '.join(tuning['notes'])}"
        gains = "; ".join(f"{k}: Kp {g['kp']:.4g}, Ki {g['ki']:.4g}, Kd {g['kd']:.4g}, tF {g['tf']:.4g}"
                          for k, g in tuning["gains"].items())
        s.add(Paragraph(f"Calibration ({tuning['mode']}): {verdict}. Gains {gains}."))
    if failed:
        s.add(Findings([("failed", k, v) for k, v in sorted(failed.items())]))
    if val and val["findings"]:
        order = {"warning": 0, "info": 1}
        items = sorted(val["findings"], key=lambda f: (order.get(f["severity"], 2), f["test_id"]))
        s.add(Paragraph("What to look at (warnings first):"))
        s.add(Findings([(f["severity"], f["test_id"], f["message"]) for f in items]))
    return s


def _tests(processed: Path, entries: list[dict[str, Any]]) -> Section:
    s = Section("tests", "Tests")
    rows = []
    for e in entries:
        g = e.get("gains")
        rows.append({"id": e["id"], "kind": e["kind"], "gears": f"{e['g1']}:{e['g2']}",
                     "duration_s": e.get("duration_s"), "file": e.get("file"),
                     "gains": ", ".join(f"{k} {g[k]:g}" for k in ("kp", "ki", "kd", "tf") if k in g) if g else "",
                     "notes": e.get("notes", "")})
    s.add(Table(["id", "kind", "gears", "duration_s", "file", "gains", "notes"], rows,
                ["id", "kind", "gears", "duration [s]", "log file", "gains", "notes"], caption="Tests of the campaign"))
    lg = logger_info(processed)
    if lg.get("campaign", {}).get("description"):
        s.add(Paragraph(f"Campaign: {lg['campaign']['description']}"))
    return s


def _frf(processed: Path) -> Section:
    s = Section("frf", "Frequency responses")
    files = sorted((processed / "frf").glob("*.h5"))
    if not files:
        return s.add(_missing("the FRF stage", "benchcal frf processed/NAME"))
    s.add(Paragraph("Welch estimates with the model FRF (campaign parameters, seen through the measurement chain) "
                    "overlaid; the validity band from the coherence threshold is shaded."))
    rows = []
    for path in files:
        settings = json.loads(read_h5_attrs(path).get("settings_json", "{}"))
        thr = float(settings.get("coherence_threshold", 0.9))
        for name, x in read_frf(path).items():
            rows.append({"test_id": path.stem, "name": name, "estimator": settings.get("estimator"),
                         "band_low_hz": x["band"][0], "band_high_hz": x["band"][1],
                         "valid_bins": int(np.count_nonzero(x["valid"])),
                         "segment": settings["welch"]["nperseg"] if "welch" in settings else
                         f"LPM, {2 * settings['lpm']['half_width'] + 1} bins"})
            s.add(FigureBlock(figures.bode_figure(x["freq"], x["H"], x["model"], x["coherence"], x["valid"],
                                                  x["band"], thr, f"{path.stem}: {name}",
                                                  figures.frf_unit(x["input"], x["output"]),
                                                  coherence_label="equivalent coherence [-]"
                                                  if settings.get("estimator") == "lpm" else "coherence [-]"),
                              f"{path.stem}: {name} = {x['output']}/{x['input']}, measured against the model; "
                              f"coherence below (threshold {thr:g})."))
    s.blocks.insert(1, Table(["test_id", "name", "estimator", "band_low_hz", "band_high_hz", "valid_bins", "segment"],
                             rows, caption="Validity bands"))
    return s


def _identification(processed: Path) -> Section:
    s = Section("identification", "Identified parameters")
    path = processed / "model" / "fit.h5"
    if not path.is_file():
        return s.add(_missing("the damping fit", "benchcal fit processed/NAME"))
    arrays, attrs = read_arrays_h5(path)
    free = [x.strip() for x in str(attrs["free"]).split(",")]
    base = load_params(processed / "bench.toml") if (processed / "bench.toml").is_file() else TABLE1
    rows = [{"parameter": n, "value": float(arrays["values"][i]), "ci95_low": float(arrays["ci_low"][i]),
             "ci95_high": float(arrays["ci_high"][i]), "identifiable": bool(arrays["identifiable"][i]),
             "sensitivity": float(arrays["sensitivity"][i]),
             "cost_rise_down10_pct": 100 * float(arrays["profile"][i, 0]) if "profile" in arrays else None,
             "cost_rise_up10_pct": 100 * float(arrays["profile"][i, 1]) if "profile" in arrays else None,
             "campaign_value": float(getattr(base, n)),
             "table1_value": float(getattr(TABLE1, n))} for i, n in enumerate(free)]
    s.add(Paragraph(f"Least-squares fit of {len(free)} parameters over {attrs['n_residuals']} residuals "
                    f"({attrs['n_evaluations']} model evaluations, cost {float(attrs['cost']):.6g}). Intervals are "
                    "95 % from the Jacobian, allowing for residuals correlated along frequency. A parameter the "
                    "data cannot see is flagged, not given a number to trust: no "
                    "sensitivity, an interval wider than a factor 3, pinned at a bound, or a decade's change that "
                    "raises the cost by less than 5 % once the others are refitted."))
    s.add(Table(["parameter", "value", "ci95_low", "ci95_high", "identifiable", "sensitivity", "cost_rise_down10_pct",
                 "cost_rise_up10_pct", "campaign_value", "table1_value"], rows,
                caption="Identified parameters (N m s/rad for dampings); cost rise [%] with the parameter a decade "
                        "down or up and the others refitted"))
    per = json.loads(attrs.get("per_frf_json", "[]"))
    s.add(Table(["test_id", "name", "bins", "rms_log_mag", "rms_phase_deg", "normalised_residual",
                 "worst_peak_shift_pct"], per, caption="Fit quality per FRF"))
    curves = []
    for key in sorted(k for k in arrays if k.startswith("frf/") and k.endswith("/freq")):
        stem = key[: -len("/freq")]
        _, test, name = stem.split("/")
        unit = "-" if name.startswith("G6_RST") else "(rad/s)/(N m)"
        curves.append((f"{test}: {name}", arrays[key], arrays[f"{stem}/measured"], arrays[f"{stem}/fitted"], unit))
    if curves:
        s.add(FigureBlock(figures.fit_figure(curves), "Measured FRFs on the fitted bins against the fitted model."))
    return s


def _modal(processed: Path) -> Section:
    s = Section("modal", "Modal analysis")
    path = processed / "modal" / "modal.csv"
    if not path.is_file():
        return s.add(_missing("the modal analysis", "benchcal modal --out processed/NAME/modal"))
    rows: list[dict[str, Any]] = list(read_csv_rows(path))
    num = ("f_damped_hz", "f_natural_hz", "damping_ratio", "mac")
    for r in rows:
        for k in num:
            r[k] = float(r[k]) if r.get(k) not in (None, "") else None
    s.add(Table(["g1", "g2", "loop", "mode", "kind", "f_damped_hz", "f_natural_hz", "damping_ratio",
                 "paired_open_mode", "mac"], rows, caption="Modes (closed loop with the campaign's gains)"))
    for key in sorted({(r["g1"], r["g2"], r["loop"]) for r in rows}):
        sel = [r for r in rows if (r["g1"], r["g2"], r["loop"]) == key]
        if any(r["kind"] == "oscillating" for r in sel):
            s.add(FigureBlock(figures.mode_shape_figure(sel, f"mode shapes, {key[0]}:{key[1]}, {key[2]} loop"),
                              f"Mode shapes of the oscillating modes, gears {key[0]}:{key[1]}, {key[2]} loop."))
    return s


def _sensitivity(processed: Path) -> Section:
    s = Section("sensitivity", "Sensitivity of the closed-loop FRFs")
    path = processed / "sensitivity" / "sensitivity.h5"
    if not path.is_file():
        return s.add(_missing("the sensitivity analysis", "benchcal sensitivity --out processed/NAME/sensitivity"))
    arrays, _ = read_arrays_h5(path, kind="sensitivity")
    doc = _optional_json(processed / "sensitivity" / "sensitivity.json") or {}
    for parameter in dict.fromkeys(k.split("/")[0] for k in arrays):
        values = [str(v) for v in arrays[f"{parameter}/values"]]
        curves = {n: arrays[f"{parameter}/{n}"] for n in ("G6_RST", "G4_RST", "G6_DR", "G4_DR")}
        fam = Family(parameter, values, arrays[f"{parameter}/freq"], curves, {})
        s.add(FigureBlock(figures.family_figure(fam, f"closed-loop FRFs against {figures.LABELS[parameter]}"),
                          f"G4/G6 RST and DR against {figures.LABELS[parameter]} (others at 5th/5th and Table 3)."))
        d = doc.get(parameter, {})
        rows = [{"value": v, **{k: d[k][i] for k in METRICS if k in d}} for i, v in enumerate(d.get("values", []))]
        s.add(Table(["value", *METRICS], rows, caption=f"Table 2 metrics against {figures.LABELS[parameter]}"))
    return s


def _tuning(processed: Path, tuning: dict[str, Any] | None) -> Section:
    s = Section("tuning", "PID calibration")
    if tuning is None:
        return s.add(_missing("the calibration", "benchcal tune --out processed/NAME/tuning"))
    s.add(Paragraph(f"Mode {tuning['mode']} over {', '.join(tuning['pairs'])}; {tuning['evaluations']} gain sets "
                    f"evaluated; {'feasible' if tuning['feasible'] else 'not feasible'}; binding requirement "
                    f"{tuning['binding']}." + (" " + " ".join(tuning["notes"]) if tuning["notes"] else "")))
    s.add(Table(["label", "kp", "ki", "kd", "tf"], [{"label": k, **g} for k, g in tuning["gains"].items()],
                ["gains for", "Kp [N m/(rad/s)]", "Ki [N m/rad]", "Kd [N m/(rad/s^2)]", "tF [s]"], caption="Gains"))
    margins = [{"gears": p, "worst_margin": tuning["worst_margin"][p], **tuning["margins_rel"][p]}
               for p in tuning["pairs"]]
    if margins:
        s.add(Table(list(margins[0]), margins, caption="Relative margins per gear pair (positive: met)"))
    checks = [{"label": k, "gears": c["gears"], "overshoot_pct": c["w6"]["overshoot_pct"],
               "rise_time_s": c["w6"]["rise_time"], "settling_time_s": c["w6"]["settling_time"],
               "T1_step_peak_pct": c["w6_disturbance"]["peak_deviation_pct"],
               "T1_step_recovery_s": c["w6_disturbance"]["recovery_time"]}
              for k, c in tuning["time_domain_check"].items()]
    s.add(Table(list(checks[0]) if checks else ["label"], checks, caption="Time-domain check (reference step, "
                                                                           "then a T1 step, Fig. 24)"))
    grid = processed / "tuning" / "tuning_grid.h5"
    if grid.is_file():
        arrays, _ = read_arrays_h5(grid)
        first = np.array(list(next(iter(tuning["gains"].values())).values()))
        s.add(FigureBlock(figures.tuning_map_figure(arrays["gains"], arrays["worst_margin"], first,
                                                    f"{tuning['mode']}: worst margin over {len(tuning['pairs'])} pair(s)"),
                          "Feasible region: worst relative margin over the Kp-Ki plane (best over Kd and tF); "
                          "the black line is the feasibility boundary, the star the chosen gains."))
    return s


def _validation(val: dict[str, Any] | None) -> Section:
    s = Section("validation", "Validation: measured against the model")
    if val is None:
        return s.add(_missing("validation", "benchcal validate processed/NAME"))
    s.add(Table(["test_id", "name", "band_low_hz", "band_high_hz", "bins", "mag_db_worst", "f_mag_worst_hz",
                 "mag_db_rms", "phase_deg_worst", "f_phase_worst_hz", "phase_deg_rms"], val["frf"],
                caption="FRF error inside the validity band (measured/model)"))
    s.add(Table(["test_id", "name", "mag_db_worst_est", "f_mag_worst_hz_est", "mag_db_rms_est", "phase_deg_worst_est",
                 "f_phase_worst_hz_est", "phase_deg_rms_est"], val["frf"],
                caption="FRF error against the model seen through the same Welch estimator (what the model, "
                        "not the estimator, leaves)"))
    s.add(Table(["gears", "metric", "kind", "limit", "measured", "model_as_estimated", "model", "source", "note",
                 "passed"], val["requirements"], caption="Table 2 on the measured FRFs, beside the model (as the "
                                                         "estimator sees it, and exact)"))
    s.add(Table(["test_id", "response", "metric", "measured", "simulated", "difference"], val["steps"],
                caption="Step tests: measured against simulated (times in s, from the step)"))
    s.add(Table(["test_id", "rms_error_rad_s", "rms_error_pct_of_step"], val["step_errors"],
                caption="RMS error of theta6' over each step test"))
    return s


def _steps(processed: Path, val: dict[str, Any] | None) -> Section:
    s = Section("steps", "Step responses")
    path = processed / "validation.h5"
    if val is None or not path.is_file():
        return s.add(_missing("validation", "benchcal validate processed/NAME"))
    arrays, _ = read_arrays_h5(path, kind="validation")
    tests = sorted({k.split("/")[1] for k in arrays if k.startswith("steps/")})
    if not tests:
        return s.add(Paragraph("No step test in this campaign."))
    for tid in tests:
        a = {k: arrays[f"steps/{tid}/{k}"] for k in ("t", "measured_w6", "simulated_w6", "w_ref")}
        s.add(FigureBlock(figures.step_compare_figure(a["t"], a["measured_w6"], a["simulated_w6"], a["w_ref"],
                                                      f"{tid}: theta6', measured and simulated"),
                          f"{tid}: measured theta6' against the model's simulation with the same input."))
    return s


def _hil(processed: Path, entries: list[dict[str, Any]]) -> Section:
    s = Section("hil", "HiL manoeuvres")
    ids = [e["id"] for e in entries if e.get("kind") == "hil_maneuver"]
    if not ids:
        return s.add(Paragraph("No HiL manoeuvre test in this campaign (benchcal hil simulate adds them)."))
    for tid in ids:
        rec = read_test_record(processed / "tests" / f"{tid}.h5")
        sig = {}
        for name in ("pedal", "T_engine", "w1", "w6", "v_vehicle", "T_wheel"):
            if name in rec.signals:
                ch = rec.signals[name]
                scale, unit = {"rad/s": (60 / (2 * np.pi), "rpm"), "m/s": (3.6, "km/h")}.get(ch.unit, (1.0, ch.unit))
                sig[name] = (ch.values * scale, unit)
        s.add(Paragraph(f"{tid}: {rec.entry.get('notes', '')}"))
        s.add(FigureBlock(figures.signals_figure(rec.time(), sig, f"{tid} (gears {rec.entry['g1']}:{rec.entry['g2']})"),
                          f"{tid}: the engine and vehicle models in the loop with the bench (measured signals)."))
    return s


def _provenance(processed: Path, entries: list[dict[str, Any]], val: dict[str, Any] | None,
                tuning: dict[str, Any] | None) -> Section:
    s = Section("provenance", "Provenance")
    libs = []
    for name in LIBRARIES:
        try:
            libs.append({"package": name, "version": metadata.version(name)})
        except metadata.PackageNotFoundError:
            libs.append({"package": name, "version": "not installed"})
    s.add(Paragraph(f"benchcal {__version__}, Python {platform.python_version()} on {platform.system()} "
                    f"{platform.machine()}; report written {dt.datetime.now(dt.UTC).strftime('%Y-%m-%d %H:%M UTC')}."))
    s.add(Table(["package", "version"], libs, caption="Libraries"))
    rows = []
    for e in entries:
        try:
            rows.append(_test_provenance(processed, e["id"]))
        except BenchcalError:
            continue
    s.add(Table(["test_id", "source_file", "source_sha256", "tool_version", "settings"], rows,
                caption="Inputs (raw logs and their SHA-256) and ingest settings"))
    settings = []
    for path in sorted((processed / "frf").glob("*.h5")):
        settings.append({"stage": "frf", "test_id": path.stem,
                         "settings": read_h5_attrs(path).get("settings_json", "")})
    fit = processed / "model" / "fit.h5"
    if fit.is_file():
        a = read_h5_attrs(fit)
        settings.append({"stage": "fit", "test_id": "all", "settings": f"free: {a['free']}; starts: "
                                                                     f"{len(json.loads(a.get('starts_json', '[]')))}"})
    if val:
        settings.append({"stage": "validate", "test_id": "all", "settings": f"model: {val['params_source']}"})
    if tuning:
        settings.append({"stage": "tune", "test_id": "all", "settings": json.dumps(
            {"mode": tuning["mode"], "grid": tuning["grid"], "requirements": tuning["requirements"]})})
    s.add(Table(["stage", "test_id", "settings"], settings, caption="Stage settings"))
    return s


def _test_provenance(processed: Path, test_id: str) -> dict[str, Any]:
    p = read_test_provenance(processed / "tests" / f"{test_id}.h5")
    return {"test_id": test_id, "source_file": p.get("source_file"), "source_sha256": p.get("source_sha256"),
            "tool_version": p.get("tool_version"), "settings": p.get("settings")}


def _optional_json(path: Path) -> dict[str, Any] | None:
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        msg = f"{path}: cannot read: {err}"
        raise ConfigError(msg) from None


def build_document(processed: Path) -> Document:
    """The report of a processed campaign as a :class:`~pipeline.report.document.Document`."""
    processed = Path(processed)
    if not (processed / "tests").is_dir():
        msg = f"{processed}: not a processed campaign (no tests/; run 'benchcal ingest' first)"
        raise ConfigError(msg)
    entries = _entries(processed)
    val = read_validation(processed) if (processed / "validation.h5").is_file() else None
    tuning = _optional_json(processed / "tuning" / "tuning.json")
    run = _optional_json(processed / "run.json")
    lg = logger_info(processed)
    name = lg.get("campaign", {}).get("name") or processed.name
    doc = Document(title=f"benchcal report: {name}",
                   subtitle=f"{processed} - {len(entries)} tests - benchcal {__version__}")
    doc.sections = [_summary(processed, val, tuning, run, entries), _tests(processed, entries), _frf(processed),
                    _identification(processed), _modal(processed), _sensitivity(processed),
                    _tuning(processed, tuning), _validation(val), _steps(processed, val), _hil(processed, entries),
                    _provenance(processed, entries, val, tuning)]
    return doc


def report_campaign(processed: Path, out: Path) -> ReportResult:
    """Write ``out/index.html`` and ``out/report.pdf`` (each atomically) for a processed campaign."""
    doc = build_document(processed)
    try:
        text = render_html(doc)
        html_path = write_text_atomic(Path(out) / "index.html", text)
        pdf_path = Path(out) / "report.pdf"
        with atomic_path(pdf_path) as tmp:
            pages = render_pdf(doc, tmp)
    finally:
        for b in doc.figures():
            plt.close(b.figure)
    return ReportResult(html=html_path, pdf=pdf_path, pages=pages, sections=tuple(s.key for s in doc.sections),
                        figures=len(doc.figures()))
