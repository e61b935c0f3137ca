"""The report's content: the sections of one campaign's report from its loaded results.

:class:`CampaignResults` holds what the stages wrote (never recomputed); :func:`build_document` lays it out
as one :class:`~pipeline.report.document.Document`: summary and findings first, provenance last.  A part that
has not been run is named, with the command that makes it.
"""

from __future__ import annotations

import datetime as dt
import math
import platform
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from importlib import metadata
from typing import Any

import numpy as np

from pipeline import __version__
from pipeline.formatting import format_value
from pipeline.identify.fit import misfit_band, misfit_text, precise
from pipeline.model.bench import Bench
from pipeline.model.params import TABLE1, TABLE3, BenchParameters
from pipeline.model.requirements import METRICS, TABLE2, limit_lines, margin, split_requirement
from pipeline.records import TestRecord
from pipeline.report.document import Document, Drawing, FigureBlock, Findings, Paragraph, Section, Table
from pipeline.report.plotdata import LABELS, frf_unit, valid_runs
from pipeline.signals.frfest import band_edge_reasons
from pipeline.signals.spectral import band_bins
from pipeline.tune.analysis import Family
from pipeline.validate.recommend import GAIN_PARAMETERS, comparison_rows

#: The libraries whose versions the provenance lists.
LIBRARIES = ("numpy", "scipy", "pandas", "h5py", "matplotlib", "mcap", "asammdf", "typer", "dask")


@dataclass(frozen=True, eq=False)
class CampaignResults:
    """What the stages wrote for one campaign, loaded (by the report stage through the campaign store).

    ``frfs`` maps a test id to its FRF settings and its FRFs by name; ``fit``, ``sensitivity`` and
    ``tuning_grid`` are (arrays, attributes) or arrays as their files hold them; None where a stage has
    not run.
    """

    label: str
    entries: list[dict[str, Any]]
    logger: dict[str, Any]
    #: the campaign's parameters of the paper's bench (None on a described bench: :attr:`bench` has them)
    prior: BenchParameters | None
    frfs: dict[str, tuple[dict[str, Any], dict[str, dict[str, Any]]]] = field(default_factory=dict)
    fit: tuple[dict[str, Any], dict[str, Any]] | None = None
    modal: list[dict[str, Any]] | None = None
    sensitivity: tuple[dict[str, Any], dict[str, Any]] | None = None
    tuning: dict[str, Any] | None = None
    tuning_grid: dict[str, Any] | None = None
    tuning_curves: dict[str, Any] | None = None
    validation: dict[str, Any] | None = None
    validation_arrays: dict[str, Any] = field(default_factory=dict)
    run: dict[str, Any] | None = None
    hil: dict[str, TestRecord] = field(default_factory=dict)
    hil_compare: tuple[dict[str, Any], dict[str, Any]] | None = None
    steps: dict[str, Any] | None = None
    provenance: dict[str, dict[str, Any]] = field(default_factory=dict)
    #: the campaign's verdict (:func:`pipeline.validate.verdict.campaign_verdict`), as ``verdict.json`` holds it
    verdict: dict[str, Any] = field(default_factory=dict)
    #: the recommendation (:func:`pipeline.validate.recommend.recommendation`), as ``recommendation.json`` holds it
    recommendation: dict[str, Any] = field(default_factory=dict)
    #: the chirp tests' records (the appendix plots their raw time histories)
    records: dict[str, TestRecord] = field(default_factory=dict)
    #: the bench description the stages model (``docs/bench-format.md``), for the driveline's picture
    bench: Bench | None = None


def _missing(what: str, command: str) -> Paragraph:
    return Paragraph(f"Not available: {what} has not been run for this campaign ({command}).")


def _summary(r: CampaignResults, s: Section) -> Section:
    val, run, entries = r.validation, r.run, r.entries
    n_frf = len(r.frfs)
    s.add(Paragraph(f"{len(entries)} tests ingested, {n_frf} with FRFs. "
                    + (f"Model: {val['params_source']}." if val else "")))
    failed = dict(run.get("failed", {})) if run else {}
    if val:
        failed.update({f"validate {k}": v for k, v in val["failed"].items()})
        bad = r.verdict.get("failed", [])
        if not val["requirements"]:
            s.add(Paragraph("No closed-loop chirp test: no requirement was evaluated."))
        elif bad:
            s.add(Paragraph("REQUIREMENTS FAILED: " + "; ".join(
                f"{b['metric']} on {b['gears']} = {b['value']:.4g} ({b['source']}), limit {b['limit']:g}"
                for b in bad) + "."))
            paper = _paper_gains_note([row for row in val["requirements"] if not row["passed"]])
            if paper:
                s.add(Paragraph(paper))
        else:
            s.add(Paragraph(f"Every requirement passed ({len(val['requirements'])} checked)."))
    else:
        s.add(_missing("validation", "benchcal validate processed/NAME"))
    _answer(r, s)
    if failed:
        s.add(Findings([("failed", k, v) for k, v in sorted(failed.items())]))
    findings = (val or {}).get("findings", [])
    notes = sum(f["severity"] == "info" for f in findings)
    warnings = [f for f in findings if f["severity"] != "info"]
    if r.fit is not None:
        warnings += [{"severity": "warning", "test_id": p["test_id"], "message": misfit_text(p["name"], p["misfit"])}
                     for p in r.fit[1]["per_frf"] if p.get("misfit")]
    if warnings:
        s.add(Paragraph("What to look at:"))
        s.add(Findings([(f["severity"], f["test_id"], f["message"]) for f in sorted(warnings,
                                                                                     key=lambda f: f["test_id"])]))
    if notes:
        s.add(Paragraph(f"{notes} note(s) on what sets each validity band and on the tests are in the validation "
                        "section."))
    return s


def _answer(r: CampaignResults, s: Section) -> None:
    """The recommendation (``recommendation.json``), rendered: the verdict with the drive's gains, the gains to set.

    Then what they change, each a table of the stored document's values.
    """
    rec = r.recommendation
    current = _current_verdict_table(rec)
    if current is not None:
        s.add(current)
    if not rec.get("calibrated"):
        s.add(_missing("the calibration", "benchcal run, or benchcal tune --out processed/NAME/tuning"))
        return
    calibrated = [p for p in rec["pairs"] if p.get("recommended")]
    failing = [p["pair"] for p in calibrated if not p["recommended"]["gains"]]
    s.add(Paragraph(f"Calibration ({rec['mode']}): " + (
        f"every one of the {len(calibrated)} calibrated gear pair(s) passes with the gains below" if not failing else
        f"NOT every pair: no gain set meets {', '.join(failing)}") + "."))
    digits = rec.get("gain_digits")
    rounding = (f"They are rounded to {digits} significant digits (the drive's parameter resolution), and the "
                "requirements were checked at the rounded values." if digits else
                "They are as the calibration found them (it predates rounding to the drive's resolution).")
    s.add(Paragraph(f"The gains to set were {rec['differs']}. {rounding}"))
    s.add(_gains_to_set_table(rec))
    costs = _cost_table(rec)
    if costs is not None:
        s.add(costs)
    tuning = r.tuning or {}
    for pair in sorted({k.split("/")[0] for k in (r.tuning_curves or {})}):
        band = tuning.get("current", {}).get(pair, {}).get("metrics", {})
        dr = (band.get("G6_DR_band_low_hz"), band.get("G6_DR_band_high_hz"))
        s.add(FigureBlock(Drawing.of("gains_compare_figure", r.tuning_curves or {}, pair, tuning["requirements"],
                                  dr if None not in dr else None),
                          f"Gears {pair}: the closed-loop FRFs on the campaign's model with the gains the drive "
                          "ran and with the recommended ones, and the Table 2 limits that apply (the shaded band "
                          "on G6_DR is its half-power band with the drive's gains); below, theta6' in the Fig. 24 "
                          "scenario with both."))


def _requirement_label(q: dict[str, Any]) -> str:
    """A recommendation's requirement row as :func:`_limit_heading` writes it: ``G6_RST_bandwidth_hz ≥ 2 Hz``."""
    return _limit_heading(q["name"], q["limit"], {q["metric"]: q.get("unit") or "-"})


def _current_verdict_table(rec: dict[str, Any]) -> Table | None:
    """Each requirement with the drive's gains: value and unit, measured or the model's, relative margin."""
    rows = [{"gears": p["pair"], "requirement": _requirement_label(q), "value": q["value"], "unit": q["unit"],
             "model": q["model"], "source": q["source"], "margin": q["margin_rel"], "met": q["passed"]}
            for p in rec.get("pairs", []) if p.get("current") for q in p["current"]["requirements"]]
    if not rows:
        return None
    return Table(list(rows[0]), rows, ["gears", "requirement", "value", "unit", "model's value", "value from",
                                       "margin", "met"],
                 caption="Requirements with the gains the drive ran with: the value is measured where the validity "
                         "band of the FRF holds it, else the model's; the margin is relative, (limit - value)/limit "
                         "for a maximum, positive when met")


def _gains_to_set_table(rec: dict[str, Any]) -> Table:
    """Per calibrated pair: the set and the gains to set with units, the worst margin with them, P(pass)."""
    rows = []
    for p in rec["pairs"]:
        r = p.get("recommended")
        if r is None:
            continue
        g = r["gains"] or {}
        binding = next((_requirement_label(q) for q in r["requirements"] if q["name"] == r["binding"]), r["binding"])
        note = (f"closest to its limit: {binding}" if r["gains"] else
                f"{r['why']}: {binding} binds, best margin {format_value(r.get('best_alone'), 3)}; nothing to set")
        rows.append({"pair": p["pair"], "set": r["set"], **{k: g.get(k) for k, _, _ in GAIN_PARAMETERS},
                     "worst_margin": r["worst_margin"] if r["gains"] else None, "p_pass": r.get("p_pass"),
                     "note": note})
    heads = ["pair", "set", *_GAIN_HEADS[2:], "worst margin", "P(pass)", "note"]
    return Table(list(rows[0]) if rows else ["pair"], rows, heads, digits=max(4, int(rec.get("gain_digits") or 4)),
                 caption="The gains to set on the drive, per gear pair (also in gains.csv), with the worst relative "
                         "margin they leave and the probability of passing given the damping's uncertainty")


def _cost_table(rec: dict[str, Any]) -> Table | None:
    """What the recommended gains change against the drive's: the Fig. 24 step metrics and the HiL tracking."""
    rows = []
    for p in rec["pairs"]:
        r, c = p.get("recommended"), p.get("costs")
        if r is None or c is None or not r["gains"] or not c["compared"]:
            continue
        for st in c["step"].values():
            rows.append({"pair": p["pair"], "quantity": f"Fig. 24 {st['what']}", "unit": st["unit"],
                         "current": st["current"], "recommended": st["recommended"],
                         "change": _change(st["current"], st["recommended"])})
        for m, h in c["hil_speed_error_rms"].items():
            rows.append({"pair": p["pair"], "quantity": f"HiL {m}: M2 speed-error RMS", "unit": "rad/s",
                         "current": h["current"], "recommended": h["recommended"],
                         "change": None if h["change_rel"] is None else f"{h['change_rel'] * 100:+.1f} %"})
    if not rows:
        return None
    return Table(list(rows[0]), rows, ["pair", "quantity", "unit", "drive's gains", "recommended", "change"],
                 caption="What the recommended gains change against the drive's (the model; a time that is never "
                         "reached shows as a dash)")


def _comparison_table(rec: dict[str, Any]) -> Table | None:
    """Per gear pair the drive ran: its gains and the recommended ones on the model, every relative margin."""
    rows = comparison_rows(rec)
    if not rows:
        return None
    first = next(p for p in rec["pairs"] if p["pair"] == rows[0]["pair"])
    reqs = first["recommended"]["requirements"]
    heads = [*_GAIN_HEADS, *[_requirement_label(q) for q in reqs], "worst margin", "passed"]
    return Table([*_GAIN_KEYS, *[f"margin_{q['name']}" for q in reqs], "worst_margin", "passed"], rows, heads,
                 caption="Current against recommended gains on the campaign's model (both rows the model's, like "
                         "for like): each requirement's relative margin (limit - value)/limit, positive when met")


def _change(a: float | None, b: float | None) -> str | None:
    """The relative change from ``a`` to ``b`` as ``+12.3 %``, or None where either is missing or ``a`` is 0."""
    return None if a is None or b is None or a == 0 else f"{(b / a - 1.0) * 100:+.1f} %"


def _value(r: dict[str, Any]) -> float:
    """A validated requirement's value: the measured one where it was measured, else the model's."""
    return float(r["measured"] if r["source"] == "measured" else r["model"])


def _paper_gains_note(bad: list[dict[str, Any]]) -> str | None:
    """A word on failures with the paper's own Table 3 gains, which the paper reports as meeting Table 2."""
    table3 = {"kp": TABLE3.kp, "ki": TABLE3.ki, "kd": TABLE3.kd, "tf": TABLE3.tf}
    mine = [r for r in bad if all(abs(float(r["gains"].get(k, math.nan)) - v) <= 1e-9 * max(1.0, v)
                                  for k, v in table3.items())]
    if not mine:
        return None
    misses = "; ".join(f"{r['metric']} by {abs(_value(r) - r['limit']):.3g} ({_value(r):.4g} against {r['limit']:g}, "
                       f"{r['source']})" for r in mine)
    return ("The drive ran the paper's Table 3 gains, which the paper reports as meeting Table 2. On this "
            f"model (Eq. 1 with the campaign's identified damping) they miss {misses}. The model is not bent to "
            "the paper's numbers: the model's documentation (docs/model.md) explains the difference, and "
            "benchcal reproduce (reports/paper/index.html) sets every number of the paper beside the model's.")


def _tests(r: CampaignResults, s: Section) -> Section:
    entries = r.entries
    rows = []
    for e in entries:
        g = e.get("gains")
        rows.append({"id": e["id"], "kind": e["kind"], "gears": f"{e['g1']}:{e['g2']}",
                     "duration_s": e.get("duration_s"), "file": e.get("file"),
                     "gains": ", ".join(f"{k} {g[k]:g}" for k in ("kp", "ki", "kd", "tf") if k in g) if g else "",
                     "notes": e.get("notes", "")})
    s.add(Table(["id", "kind", "gears", "duration_s", "file", "gains", "notes"], rows,
                ["id", "kind", "gears", "duration [s]", "log file", "gains", "notes"], caption="Tests of the campaign"))
    lg = r.logger
    if lg.get("campaign", {}).get("description"):
        s.add(Paragraph(f"Campaign: {lg['campaign']['description']}"))
    labels = {st.name: st.labels for st in r.bench.stages} if r.bench is not None else {}
    pairs = list(dict.fromkeys(f"{e['g1']}:{e['g2']}" for e in entries))
    drawable = [p for p in pairs if p.split(":")[0] in labels.get("g1", ()) and p.split(":")[1] in labels.get("g2", ())]
    if r.bench is not None and r.prior is not None and drawable:
        g1, g2 = drawable[0].split(":")
        values = {f.name: getattr(r.prior, f.name) for f in fields(r.prior)}
        s.add(FigureBlock(Drawing.of("bench_figure", r.bench, {"g1": g1, "g2": g2}, values),
                          f"The bench as the model has it ({r.bench.name}, docs/bench-format.md), with the campaign's "
                          f"parameters, in {drawable[0]}" + (f" (the tests ran in {', '.join(pairs)})" if len(pairs) > 1
                                                             else "") + ": bodies as tall as the logarithm of their "
                          "inertia, the couplings' stiffness [N m/rad] under them, the gears' overall ratios, the "
                          "motors and what their drives control, the sensors."))
    return s


def _frf(r: CampaignResults, s: Section) -> Section:
    if not r.frfs:
        return s.add(_missing("the FRF stage", "benchcal frf processed/NAME"))
    s.add(Paragraph("Welch estimates with the model FRF (campaign parameters, seen through the measurement chain) "
                    "overlaid; the valid bins inside the validity band, those the fit uses, are shaded. The table "
                    "says what sets each edge of the band."))
    rows, acquisition = [], []
    entries = {e["id"]: e for e in r.entries}
    for test_id, (settings, frfs) in r.frfs.items():
        thr = float(settings.get("coherence_threshold", 0.9))
        rec = r.records.get(test_id)
        acq = _acquisition(test_id, settings, None if rec is None else rec.fs)
        acquisition.append(acq)
        for name, x in frfs.items():
            low, high = band_edge_reasons(entries.get(test_id, {}), x, settings)
            inside = band_bins(x["freq"], x["valid"], x["band"])
            rows.append({"test_id": test_id, "name": name, "estimator": settings.get("estimator"),
                         "band_low_hz": x["band"][0], "low_edge": low, "band_high_hz": x["band"][1],
                         "high_edge": high, "valid_bins": int(np.count_nonzero(inside)),
                         "segment": settings["welch"]["nperseg"] if "welch" in settings else
                         f"LPM, {2 * settings['lpm']['half_width'] + 1} bins"})
            limits = _limits(name, r.validation)
            s.add(FigureBlock(Drawing.of("bode_figure", x["freq"], x["H"], x["model"], x["coherence"], x["valid"],
                                                  x["band"], thr, f"{test_id}: {name}",
                                                  frf_unit(x["input"], x["output"]),
                                                  coherence_label="equivalent coherence [-]"
                                                  if settings.get("estimator") == "lpm" else "coherence [-]",
                                                  limits=limits),
                              f"{test_id}: {name} = {x['output']}/{x['input']}, measured against the model; "
                              f"coherence below (threshold {thr:g}); the valid bins shaded. Acquisition: "
                              f"{_acquisition_text(acq)}; valid band {x['band'][0]:.3g}-{x['band'][1]:.4g} Hz "
                              f"(from: {low}; to: {high})"
                              + ("; " + ", ".join(f"{lab} |{name}| = {v:.3g} ({20 * np.log10(v):+.2f} dB)"
                                                  for v, lab in limits) if limits else "") + ".", appendix=True))
    s.blocks.insert(1, Table(list(acquisition[0]), acquisition,
                             ["test", "estimator", "sample rate [Hz]", "segment [samples]", "Δf [Hz]", "averages",
                              "window", "overlap [%]", "detrend"],
                             caption="Acquisition of each chirp test's FRFs: the Welch estimate's resolution and "
                                     "averaging (for the local polynomial method, its half-width in bins)"))
    s.blocks.insert(2, Table(["test_id", "name", "estimator", "band_low_hz", "low_edge", "band_high_hz", "high_edge",
                              "valid_bins", "segment"], rows,
                             ["test", "FRF", "estimator", "from [Hz]", "set by", "to [Hz]", "set by", "valid bins",
                              "segment [samples]"], caption="Validity bands: each edge and what sets it"))
    return s


def _acquisition(test_id: str, settings: dict[str, Any], fs: float | None) -> dict[str, Any]:
    """What an FRF estimate is made of: sample rate, segment, resolution, averages, window, overlap, estimator."""
    welch, seg = settings.get("welch"), settings.get("segments", {})
    nper = seg.get("nperseg") or (welch or {}).get("nperseg")
    row: dict[str, Any] = {"test_id": test_id, "estimator": settings.get("estimator"), "fs_hz": fs,
                           "nperseg": nper, "df_hz": fs / nper if fs and nper else None,
                           "averages": seg.get("n_segments")}
    if welch:
        row.update(window=welch.get("window"), overlap_pct=100.0 * welch["noverlap"] / welch["nperseg"]
                   if welch.get("nperseg") else None, detrend=welch.get("detrend"))
    else:
        lpm = settings.get("lpm", {})
        row.update(window=f"LPM, {2 * lpm.get('half_width', 0) + 1} bins", overlap_pct=None, detrend=None)
    return row


def _acquisition_text(a: dict[str, Any]) -> str:
    """``Δf 1.22 Hz, 7 averages of 8192 samples, hann window, 75 % overlap, H1``."""
    parts = [f"Δf {format_value(a['df_hz'], 3)} Hz"]
    if a.get("averages"):
        parts.append(f"{a['averages']} averages of {a['nperseg']} samples")
    parts.append(f"{a['window']} window" if a.get("overlap_pct") is not None else str(a["window"]))
    if a.get("overlap_pct") is not None:
        parts.append(f"{a['overlap_pct']:.0f} % overlap")
    return ", ".join([*parts, str(a["estimator"])])


def _limit_heading(name: str, limit: float, units: dict[str, str]) -> str:
    """A requirement as a column heading: ``G6_RST_peak <= 1.3``, ``G6_RST_bandwidth_hz >= 2 Hz``."""
    metric, kind = split_requirement(name)
    unit = units.get(metric, "")
    return f"{metric} {'≤' if kind == 'max' else '≥'} {limit:g}" + (f" {unit}" if unit not in ("", "-") else "")


#: The leading columns of a current-against-recommended table and their headings.
_GAIN_KEYS = ("pair", "gains", *(key for key, _, _ in GAIN_PARAMETERS))
_GAIN_HEADS = ("pair", "gains", *(f"{symbol} [{unit}]" for _, symbol, unit in GAIN_PARAMETERS))


def _limits(name: str, val: dict[str, Any] | None) -> list[tuple[float, str]]:
    """The Table 2 limits on the magnitude of FRF ``name``, as (|G| value, label).

    The limits are those the validation used, else Table 2's.
    """
    used = {f"{row['metric']}_{row['kind']}": float(row["limit"]) for row in (val or {}).get("requirements", [])}
    return [(value, label) for value, label, _ in limit_lines(name, used)]


def _prior_value(name: str, base: Any, attrs: dict[str, Any]) -> float:
    """A fitted parameter's value before the fit: in ``base``, or a drive time constant in the campaign's drive.

    The campaign's drive is ``fit.h5``'s ``drive_prior`` (the keys that differ from the paper's ideal drive,
    whose time constants are 0 s).
    """
    if hasattr(base, name):
        return float(getattr(base, name))
    return float(dict(attrs.get("drive_prior") or {}).get(name, 0.0))


def _identification(r: CampaignResults, s: Section) -> Section:
    if r.fit is None:
        return s.add(_missing("the damping fit", "benchcal fit processed/NAME"))
    arrays, attrs = r.fit
    free = [x.strip() for x in str(attrs["free"]).split(",")]
    base = r.prior
    seen = [bool(x) for x in arrays["identifiable"]]
    near = precise(arrays["values"], arrays["ci_low"], arrays["ci_high"], arrays["identifiable"])
    rows = [{"parameter": n, "value": float(arrays["values"][i]) if seen[i] else "not identified",
             "ci95_low": float(arrays["ci_low"][i]) if seen[i] else None,
             "ci95_high": float(arrays["ci_high"][i]) if seen[i] else None, "identifiable": seen[i],
             "within_10pct": bool(near[i]),
             "sensitivity": float(arrays["sensitivity"][i]),
             "cost_rise_down10_pct": 100 * float(arrays["profile"][i, 0]) if "profile" in arrays else None,
             "cost_rise_up10_pct": 100 * float(arrays["profile"][i, 1]) if "profile" in arrays else None,
             "campaign_value": _prior_value(n, base, attrs), "table1_value": _prior_value(n, TABLE1, {})}
            for i, n in enumerate(free)]
    s.add(Paragraph(f"Least-squares fit of {len(free)} parameters over {attrs['n_residuals']} residuals "
                    f"({attrs['n_evaluations']} model evaluations, cost {float(attrs['cost']):.6g}). Intervals are "
                    "95 % from the Jacobian, allowing for residuals correlated along frequency. A parameter the "
                    "data cannot see is flagged, not given a number to trust: no "
                    "sensitivity, an interval wider than a factor 3, pinned at a bound, or a decade's change that "
                    "raises the cost by less than 5 % once the others are refitted. Such a parameter is shown as not "
                    "identified, with no interval, and the parameter file that every later stage uses keeps its "
                    "prior value (campaign_value). Identified to 10 %: both ends of the interval lie within 10 "
                    "% of the value; a wider interval is honest, and its value is often more than 10 % off. A "
                    "coefficient the fit drove to zero against a non-zero prior widens the intervals of those it "
                    "trades with."))
    s.add(Table(["parameter", "value", "ci95_low", "ci95_high", "identified", "sensitivity", "cost_rise_down10_pct",
                 "cost_rise_up10_pct", "campaign_value", "table1_value"],
                [r | {"identified": "to 10 %" if r["within_10pct"] else "yes" if r["identifiable"] else "no"}
                 for r in rows],
                caption="Identified parameters (N m s/rad for dampings, s for the drive's time constants; "
                        "identified: to 10 %, both ends of the interval within 10 % of the value); cost rise [%] "
                        "with the parameter a decade down or up and the others refitted"))
    per = [p | {"systematic_misfit": misfit_band(p.get("misfit"))} for p in attrs["per_frf"]]
    s.add(Table(["test_id", "name", "bins", "rms_log_mag", "rms_phase_deg", "normalised_residual",
                 "worst_peak_shift_pct", "systematic_misfit"], per,
                caption="Fit quality per FRF; systematic misfit: the band where the residuals are larger and "
                        "smoother than the FRF's noise explains (0.5 dB or 3 deg and 4 standard deviations of the "
                        "noise, over 21 bins or more)"))
    figure = fit_figure_block(arrays, lambda name: "-" if name.startswith("G6_RST") else "(rad/s)/(N m)")
    if figure is not None:
        s.add(figure)
    return s


def fit_figure_block(arrays: dict[str, Any], unit: Callable[[str], str]) -> FigureBlock | None:
    """The fit's figure: each fitted FRF of ``fit.h5`` measured against the fitted model; None without one.

    ``unit(name)``: the FRF's unit, by its name.
    """
    curves, dense = [], []
    for key in sorted(k for k in arrays if k.startswith("frf/") and k.endswith("/freq") and "/dense_" not in k):
        stem = key[: -len("/freq")]
        _, test, name = stem.split("/")
        curves.append((f"{test}: {name}", arrays[key], arrays[f"{stem}/measured"], arrays[f"{stem}/fitted"],
                       unit(name)))
        dense.append((arrays[f"{stem}/dense_freq"], arrays[f"{stem}/dense_model"])
                     if f"{stem}/dense_freq" in arrays else None)
    if not curves:
        return None
    return FigureBlock(Drawing.of("fit_figure", curves, dense),
                       "Measured FRFs on the fitted bins against the fitted model, magnitude and phase; the model is "
                       "drawn continuously over the fitted range, through the measurement chain but not through the "
                       "estimator (whose bias exists only on the estimate's bins).")


def _modal(r: CampaignResults, s: Section) -> Section:
    if r.modal is None:
        return s.add(_missing("the modal analysis", "benchcal modal --out processed/NAME/modal"))
    rows = r.modal
    s.add(Table(["g1", "g2", "loop", "mode", "kind", "f_damped_hz", "f_natural_hz", "damping_ratio",
                 "paired_open_mode", "mac"], rows, caption="Modes (closed loop with the campaign's gains)",
                appendix=True))
    for key in sorted({(row["g1"], row["g2"], row["loop"]) for row in rows}):
        sel = [row for row in rows if (row["g1"], row["g2"], row["loop"]) == key]
        if any(row["kind"] == "oscillating" for row in sel):
            s.add(FigureBlock(Drawing.of("mode_shape_figure", sel, f"mode shapes, {key[0]}:{key[1]}, {key[2]} loop"),
                              f"Mode shapes of the oscillating modes, gears {key[0]}:{key[1]}, {key[2]} loop.",
                              appendix=True))
    return s


def _sensitivity(r: CampaignResults, s: Section) -> Section:
    if r.sensitivity is None:
        return s.add(_missing("the sensitivity analysis", "benchcal sensitivity --out processed/NAME/sensitivity"))
    arrays, doc = r.sensitivity
    for parameter in dict.fromkeys(k.split("/")[0] for k in arrays):
        values = [str(v) for v in arrays[f"{parameter}/values"]]
        curves = {n: arrays[f"{parameter}/{n}"] for n in ("G6_RST", "G4_RST", "G6_DR", "G4_DR")}
        fam = Family(parameter, values, arrays[f"{parameter}/freq"], curves, {})
        s.add(FigureBlock(Drawing.of("family_figure", fam, f"closed-loop FRFs against {LABELS[parameter]}"),
                          f"G4/G6 RST and DR against {LABELS[parameter]} (others at 5th/5th and Table 3).",
                          appendix=True))
        d = doc.get(parameter, {})
        rows = [{"value": v, **{k: d[k][i] for k in METRICS if k in d}} for i, v in enumerate(d.get("values", []))]
        failing = [frozenset(m for m, kind, lim in TABLE2.limits() if not _meets(row.get(m), kind, lim))
                   for row in rows]
        for row, bad in zip(rows, failing, strict=True):
            row["passed"] = not bad
        s.add(Table(["value", *METRICS, "passed"], rows, ["value", *_metric_heads(), "meets Table 2"],
                    caption=f"Table 2 metrics against {LABELS[parameter]} (each value that misses its "
                            "limit marked)", failing=[b | ({"passed"} if b else frozenset()) for b in failing],
                    appendix=True))
    return s


def _meets(v: Any, kind: str, limit: float) -> bool:
    if v is None or v != v:
        return False
    return bool(margin(v, limit, kind) >= 0.0)


def _metric_heads() -> list[str]:
    """Each metric's heading: with its Table 2 limit and unit where it has one, else its unit."""
    from pipeline.model.requirements import METRIC_UNITS

    limits = {m: (kind, lim) for m, kind, lim in TABLE2.limits()}
    out = []
    for m in METRICS:
        if m in limits:
            out.append(_limit_heading(f"{m}_{limits[m][0]}", limits[m][1], METRIC_UNITS))
        else:
            unit = METRIC_UNITS.get(m, "")
            out.append(m + (f" [{unit}]" if unit not in ("", "-") else ""))
    return out


def _tuning(r: CampaignResults, s: Section) -> Section:
    tuning = r.tuning
    if tuning is None:
        return s.add(_missing("the calibration", "benchcal tune --out processed/NAME/tuning"))
    s.add(Paragraph(
        f"Mode {tuning['mode']} over {', '.join(tuning['pairs'])}: {len(tuning['sets'])} gain set(s) for a drive "
        f"holding {tuning['max_sets']}; {len(tuning['feasible_pairs'])} of {len(tuning['pairs'])} pair(s) can pass, "
        f"and passing all of them needs {tuning['cover']['size']} set(s) ({tuning['cover']['method']}); "
        f"{tuning['evaluations']} gain sets evaluated; binding requirement {tuning['binding']}."
        + "".join(" " + n for n in [*tuning["notes"], *tuning.get("edges", [])])))
    units = ["set", "Kp [N m/(rad/s)]", "Ki [N m/rad]", "Kd [N m/(rad/s^2)]", "tF [s]", "gear pairs"]
    s.add(Table(["set", "kp", "ki", "kd", "tf", "pairs"],
                [{**g, "pairs": ", ".join(g["pairs"])} for g in tuning["sets"]], units, caption="Gain sets"))
    unc = tuning.get("uncertainty", {}).get("pairs", {})
    best = {b["pair"]: b for b in tuning["per_pair"]}
    rows = [{"pair": p, "set": tuning["assignment"][p], "worst_margin": tuning["worst_margin"][p],
             "best_alone": best[p]["best_worst_margin"], "feasible": best[p]["feasible"],
             "cannot_meet": ", ".join(f"{k} {v:+.3g}" for k, v in best[p]["unreachable"].items()) or "-",
             "p_pass": unc.get(p, {}).get("p_pass"), "sigma": unc.get(p, {}).get("worst_margin_sigma")}
            for p in tuning["pairs"]]
    s.add(Table(list(rows[0]), rows, ["pair", "set", "worst margin", "best alone", "feasible", "cannot meet",
                                      "P(pass)", "sigma of worst margin"],
                caption="Per gear pair: the set it uses, its worst relative margin there, the best it reaches "
                        "alone, and the probability of passing given the damping's uncertainty"))
    comparison = _comparison_table(r.recommendation)
    if comparison is not None:
        s.add(comparison)
    margins = [{"gears": p, "worst_margin": tuning["worst_margin"][p], **tuning["margins_rel"][p]}
               for p in tuning["pairs"]]
    if margins:
        s.add(Table(list(margins[0]), margins, caption="Relative margins per gear pair (positive: met)"))
    if unc:
        spread = [{"pair": p, "requirement": n, "margin": tuning["margins_rel"][p][n], "sigma_linearised": sig,
                   "sigma_monte_carlo": u["margin_sigma_mc"][n]}
                  for p, u in unc.items() for n, sig in u["margin_sigma"].items()]
        s.add(Table(list(spread[0]), spread, caption="Each margin's spread from the identified damping's uncertainty "
                    f"({tuning['uncertainty']['method']}; {tuning['uncertainty']['draws']} draws)"))
    lag = _lag_table(r.recommendation)
    if lag is not None:
        s.add(lag)
    checks = [{"label": k, "gears": c["gears"], "overshoot_pct": c["w6"]["overshoot_pct"],
               "rise_time_s": c["w6"]["rise_time"], "settling_time_s": c["w6"]["settling_time"],
               "T1_step_peak_pct": c["w6_disturbance"]["peak_deviation_pct"],
               "T1_step_recovery_s": c["w6_disturbance"]["recovery_time"]}
              for k, c in tuning["time_domain_check"].items()]
    s.add(Table(list(checks[0]) if checks else ["label"], checks, caption="Time-domain check (reference step, "
                                                                           "then a T1 step, Fig. 24)"))
    if r.tuning_grid is not None:
        arrays = r.tuning_grid
        first = np.array([tuning["sets"][0][k] for k in ("kp", "ki", "kd", "tf")])
        s.add(FigureBlock(Drawing.of("tuning_map_figure", arrays["gains"], arrays["worst_margin"], first,
                                                    f"{tuning['mode']}: worst margin over "
                                                    f"{len(tuning['pairs'])} pair(s)"),
                          "Feasible region: worst relative margin over the Kp-Ki plane (best over Kd and tF); "
                          "the black line is the feasibility boundary, the star the chosen gains."))
    return s


def _lag_table(rec: dict[str, Any]) -> Table | None:
    """The worst margin of each pair's gains against the drive's torque lag, each failing value marked."""
    rows, failing = [], []
    lags: list[float] = []
    for p in rec.get("pairs", []):
        lag = p.get("drive_lag")
        if not lag:
            continue
        lags = lag["lags_s"]
        for which in ("current", "recommended"):
            if which in lag:
                v = lag[which]
                rows.append({"pair": p["pair"], "gains": which,
                             **{f"lag_{i}": w for i, w in enumerate(v["worst_margin"])},
                             "flips_at_ms": ", ".join(f"{1000 * x:g}" for x in v["flips_at_s"]) or "none"})
                failing.append(frozenset(f"lag_{i}" for i, w in enumerate(v["worst_margin"]) if w < 0))
    if not rows:
        return None
    cols = ["pair", "gains", *(f"lag_{i}" for i in range(len(lags))), "flips_at_ms"]
    heads = ["pair", "gains", *(f"{1000 * x:g} ms" for x in lags), "verdict flips at [ms]"]
    return Table(cols, rows, heads, caption="Worst relative margin (Table 2) against the drive's torque lag: a "
                 "verdict within a few percent of a limit is not robust to the drive's current loop; the lags "
                 "where it differs from the configured drive's are listed (each failing value marked)",
                 failing=failing)


def _validation(r: CampaignResults, s: Section) -> Section:
    val = r.validation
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
    notes = [f for f in val.get("findings", []) if f["severity"] == "info"]
    if notes:
        s.add(Paragraph("Notes (the warnings are in the summary):"))
        s.add(Findings([(f["severity"], f["test_id"], f["message"])
                        for f in sorted(notes, key=lambda f: f["test_id"])]))
    return s


def _steps(r: CampaignResults, s: Section) -> Section:
    if r.validation is None:
        return s.add(_missing("validation", "benchcal validate processed/NAME"))
    arrays = r.validation_arrays
    tests = sorted({k.split("/")[1] for k in arrays if k.startswith("steps/")})
    if not tests:
        return s.add(Paragraph("No step test in this campaign."))
    for tid in tests:
        a = {k: arrays[f"steps/{tid}/{k}"] for k in ("t", "measured_w6", "simulated_w6", "w_ref")}
        test = (r.steps or {}).get("tests", {}).get(tid, {})
        metrics = dict(test.get("signals", {}).get("w6", {}), t_step_s=test.get("t_step_s")) if test else None
        s.add(FigureBlock(Drawing.of("step_compare_figure", a["t"], a["measured_w6"], a["simulated_w6"], a["w_ref"],
                                                      f"{tid}: theta6', measured and simulated", metrics),
                          f"{tid}: measured theta6' against the model's simulation with the same input"
                          + ("; the measured response's peak, rise and settling times are marked, with its "
                             "settling band" if metrics else "") + "."))
    return s


#: The HiL comparison's columns in the report, and their headings.
_HIL_COLUMNS = ("maneuver", "gains", "kp", "ki", "speed_error_rms", "speed_error_max", "shuffle_ptp", "shuffle_freq",
                "shuffle_damping", "peak_SA1", "peak_MT")


def _hil_verdict(pair: str, rows: list[dict[str, Any]]) -> str:
    """One sentence per manoeuvre: the recommended gains' speed error and shuffle against the current ones."""
    by = {(r["maneuver"], r["gains"]): r for r in rows}
    parts = []
    for man in dict.fromkeys(r["maneuver"] for r in rows):
        cur, rec = by.get((man, "current")), by.get((man, "recommended"))
        if cur is None or rec is None:
            continue
        words = []
        for key, what in (("speed_error_rms", "M2's RMS speed error"), ("shuffle_ptp", "the shuffle")):
            a, b = cur[key], rec[key]
            if a and a == a and b == b:
                change = (b - a) / a
                side = "larger" if change > 0 else "smaller"
                trend = "the same" if abs(change) < 0.02 else f"{abs(change):.0%} {side}"
                words.append(f"{what} {trend} ({b:.3g} against {a:.3g})")
        parts.append(f"{man}: " + ", ".join(words))
    return f"Gears {pair}, recommended against current gains: " + "; ".join(parts) + "."


def _hil_compare(s: Section, hc: tuple[dict[str, Any], dict[str, Any]] | None) -> None:
    if hc is None:
        s.add(Paragraph("The HiL comparison of the current and recommended gains has not run (benchcal run, or "
                        "benchcal hil compare processed/NAME)."))
        return
    doc, arrays = hc
    units = doc["units"]
    heads = [f"{c} [{units[c]}]" if c in units else c for c in _HIL_COLUMNS]
    s.add(Paragraph(
        f"The gains the drive ran with against the recommended ones, in HiL manoeuvres ({', '.join(doc['maneuvers'])}; "
        f"{doc['engine']} engine) on the campaign's model: M2's speed error against the vehicle model, the shuffle "
        "(the oscillation of the M2 torque T6 after the manoeuvre's last phase change: its largest peak-to-peak "
        "swing, frequency and damping ratio) and the torque peaks at the half shaft SA1 and the MT output."))
    for pair in doc["pairs"]:
        rows = [row for row in doc["rows"] if row["pair"] == pair]
        s.add(Paragraph(_hil_verdict(pair, rows)))
        s.add(Table(list(_HIL_COLUMNS), rows, heads, caption=f"HiL comparison, gears {pair}"))
        s.add(FigureBlock(Drawing.of("hil_compare_figure", arrays, pair, doc["maneuvers"], doc["events"]),
                          f"Gears {pair}: M2 torque T6 and M2's speed error in each manoeuvre, current against "
                          "recommended gains; the dashed line is the last phase change."))


def _hil(r: CampaignResults, s: Section) -> Section:
    _hil_compare(s, r.hil_compare)
    if not r.hil:
        return s.add(Paragraph("No HiL manoeuvre test in this campaign (benchcal hil simulate adds them)."))
    for tid, rec in r.hil.items():
        sig: dict[str, tuple[np.ndarray, str]] = {}
        for name in ("pedal", "T_engine", "w1", "w6", "v_vehicle", "T_wheel"):
            if name in rec.signals:
                ch = rec.signals[name]
                scale, unit = {"rad/s": (60 / (2 * np.pi), "rpm"), "m/s": (3.6, "km/h")}.get(ch.unit, (1.0, ch.unit))
                sig[name] = (ch.values * scale, unit)
        s.add(Paragraph(f"{tid}: {rec.entry.get('notes', '')}"))
        phases = [(float(p["t_s"]), str(p["label"])) for p in rec.entry.get("phases", [])]
        title = f"{tid} (gears {rec.entry['g1']}:{rec.entry['g2']})"
        s.add(FigureBlock(Drawing.of("signals_figure", rec.time(), sig, title, phases),
                          f"{tid}: the engine and vehicle models in the loop with the bench (measured signals; "
                          "the dashed lines start the manoeuvre's phases)."))
    return s


def _provenance(r: CampaignResults, s: Section) -> Section:
    val, tuning = r.validation, r.tuning
    libs = []
    for name in LIBRARIES:
        try:
            libs.append({"package": name, "version": metadata.version(name)})
        except metadata.PackageNotFoundError:
            libs.append({"package": name, "version": "not installed"})
    s.add(Paragraph(f"benchcal {__version__}, Python {platform.python_version()} on {platform.system()} "
                    f"{platform.machine()}; report written {dt.datetime.now(dt.UTC).strftime('%Y-%m-%d %H:%M UTC')}."))
    s.add(Table(["package", "version"], libs, caption="Libraries"))
    rows = [{"test_id": tid, "source_file": p.get("source_file"), "source_sha256": p.get("source_sha256"),
             "tool_version": p.get("tool_version")} for tid, p in r.provenance.items()]
    s.add(Table(["test_id", "source_file", "source_sha256", "tool_version"], rows,
                caption="Inputs: the raw logs and their SHA-256"))
    settings = [{"stage": "ingest", "test_id": tid, "setting": k, "value": v}
                for tid, p in r.provenance.items() for k, v in _flat(_settings_of(p.get("settings")))]
    for test_id, (frf_settings, _) in r.frfs.items():
        settings += [{"stage": "frf", "test_id": test_id, "setting": k, "value": v}
                     for k, v in _flat(frf_settings or {})]
    if r.fit is not None:
        a = r.fit[1]
        settings += [{"stage": "fit", "test_id": "all", "setting": "free parameters", "value": str(a["free"])},
                     {"stage": "fit", "test_id": "all", "setting": "starts", "value": len(a["starts"])}]
    if val:
        settings.append({"stage": "validate", "test_id": "all", "setting": "model", "value": val["params_source"]})
    if tuning:
        settings += [{"stage": "tune", "test_id": "all", "setting": k, "value": v} for k, v in _flat(
            {"mode": tuning["mode"], "grid": tuning["grid"], "requirements": tuning["requirements"]})]
    s.add(Table(["stage", "test_id", "setting", "value"], settings, caption="Stage settings, one per row",
                appendix=True))
    return s


def _settings_of(value: Any) -> dict[str, Any]:
    """A provenance's settings as a mapping (the store decodes them; a text it could not is shown as it is)."""
    if isinstance(value, dict):
        return value
    return {} if value is None else {"settings": str(value)}


def _flat(d: dict[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    """``(dotted key, value)`` of a nested mapping, a list as its items joined (a table's rows, not JSON)."""
    out: list[tuple[str, Any]] = []
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out += _flat(v, key + ".")
        elif isinstance(v, list | tuple):
            out.append((key, ", ".join(map(str, v))))
        else:
            out.append((key, v))
    return out


def _appendix(r: CampaignResults, s: Section) -> Section:
    if not r.records:
        return s.add(Paragraph("No chirp test record to show."))
    s.add(Paragraph("Each channel that a chirp test's FRFs use, as ingested (SI units), drawn as its "
                    "minimum-maximum envelope over short blocks: clipping shows as a flat edge, a dropout as a gap "
                    "or a spike, a drift as a slope of the mean line."))
    unit = {"T": "N m", "w": "rad/s"}
    for tid, rec in r.records.items():
        frfs = r.frfs.get(tid, ({}, {}))[1]
        used = {n for x in frfs.values() for n in (x["input"], x["output"])} or set(rec.signals)
        chans = {name: (ch.t0, ch.fs, ch.values, ch.unit) for name, ch in rec.signals.items() if name in used}
        s.add(FigureBlock(Drawing.of("envelope_figure", chans, f"{tid} ({rec.kind}, gears {rec.entry['g1']}:"
                                                         f"{rec.entry['g2']})"),
                          f"{tid}: the envelope against time of each channel its FRFs use."))
        spectra: dict[str, tuple[np.ndarray, str]] = {}
        runs: list[tuple[float, float]] = []
        for x in frfs.values():
            if x.get("Puu") is not None:
                spectra.setdefault(x["input"], (x["Puu"], unit.get(x["input"][0], "?")))
            if x.get("Pyy") is not None:
                spectra[x["output"]] = (x["Pyy"], unit.get(x["output"][0], "?"))
            runs += valid_runs(x["freq"], x["valid"])
        if spectra:
            freq = next(iter(frfs.values()))["freq"]
            s.add(FigureBlock(Drawing.of("spectra_figure", freq, spectra, runs, f"{tid}: auto-spectra"),
                              f"{tid}: the auto-spectra of the input and the outputs (Welch, as the FRFs used them); "
                              "a flat floor is the noise, a band with no input power is no excitation."))
    return s


@dataclass(frozen=True)
class ReportSection:
    """One section of the campaign report.

    Attributes
    ----------
    key : str
        Its HTML id.
    title : str
        Its heading.
    needs : tuple of str
        The artifacts (:mod:`pipeline.io.catalogue`) it shows; without them it says what to run.
    render : callable
        ``render(results, section) -> section``: fills the empty section with its blocks.
    """

    key: str
    title: str
    needs: tuple[str, ...]
    render: Callable[[CampaignResults, Section], Section]


#: The report's sections, in order: the one place a section is added.
SECTIONS: tuple[ReportSection, ...] = (
    ReportSection("summary", "Summary and findings", ("tests", "frf", "validation", "tuning", "verdict", "run"),
                  _summary),
    ReportSection("tests", "Tests", ("tests", "logger"), _tests),
    ReportSection("frf", "Frequency responses", ("frf", "validation"), _frf),
    ReportSection("identification", "Identified parameters", ("model",), _identification),
    ReportSection("modal", "Modal analysis", ("modal",), _modal),
    ReportSection("sensitivity", "Sensitivity of the closed-loop FRFs", ("sensitivity",), _sensitivity),
    ReportSection("tuning", "PID calibration", ("tuning",), _tuning),
    ReportSection("validation", "Validation: measured against the model", ("validation",), _validation),
    ReportSection("steps", "Step responses", ("steps", "validation"), _steps),
    ReportSection("hil", "HiL manoeuvres", ("tests", "hil"), _hil),
    ReportSection("provenance", "Provenance", ("tests", "frf", "model", "tuning", "validation"), _provenance),
    ReportSection("appendix", "Appendix: the chirp tests' time histories", ("tests", "frf"), _appendix),
)
#: The sections' HTML ids, in order.
SECTION_KEYS: tuple[str, ...] = tuple(s.key for s in SECTIONS)


#: The identification block's optional manifest fields (``[campaign]``, docs/raw-format.md) and their labels.
IDENTIFICATION = (("customer", "customer"), ("bench", "bench"), ("device_under_test", "device under test"),
                  ("operator", "operator"), ("revision", "report revision"))


def identification(logger: dict[str, Any], tests: int) -> list[tuple[str, str]]:
    """The first page's identification block: campaign, customer, bench, device, test date, operator, revision.

    The test date is the manifest's, else the day the earliest log started recording (said so); a field the
    manifest leaves out reads "not given", so that a missing one is seen, not silently dropped.
    """
    camp = logger.get("campaign", {})
    date = camp.get("date")
    if date is None and logger.get("log_start_utc"):
        date = f"{str(logger['log_start_utc'])[:10]} (the logs' start)"
    rows = [("campaign", str(camp.get("name") or "not given"))]
    rows += [(label, str(camp.get(key) or "not given")) for key, label in IDENTIFICATION[:3]]
    rows += [("test date", str(date or "not given")), *[(label, str(camp.get(key) or "not given"))
                                                       for key, label in IDENTIFICATION[3:]]]
    return [*rows, ("tests", str(tests)), ("written by", f"benchcal {__version__}")]


def build_document(r: CampaignResults) -> Document:
    """The report of a processed campaign as a :class:`~pipeline.report.document.Document`."""
    name = r.logger.get("campaign", {}).get("name") or r.label.rsplit("/", 1)[-1]
    doc = Document(title=f"benchcal report: {name}", subtitle=f"{len(r.entries)} tests - benchcal {__version__}",
                   identification=identification(r.logger, len(r.entries)))
    doc.sections = [spec.render(r, Section(spec.key, spec.title)) for spec in SECTIONS]
    return doc
