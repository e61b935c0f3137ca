"""The report of a campaign on a described bench (``docs/bench-format.md``): what its stages give so far.

The answer first (the gains to set per selection of gears, and the tests' own gains judged), then the tests
with the bench's picture, the FRFs measured against the description's model (the paper's report's section),
the identified damping with the fit's figure, and the calibration.  The stages that model the paper's bench
only (modal, sensitivity, validation, steps, HiL) are named, not shown.
"""

from __future__ import annotations

import numpy as np

from pipeline import __version__
from pipeline.identify.fit import precise
from pipeline.model.bench import Bench
from pipeline.report.document import Document, Drawing, FigureBlock, Paragraph, Section, Table
from pipeline.report.sections import CampaignResults, _frf, _missing, fit_figure_block, identification
from pipeline.validate.recommend import GAIN_PARAMETERS, gains_text

#: The stages a described bench's campaign does not run yet (they model the paper's bench).
PAPER_ONLY = ("steps", "modal", "sensitivity", "validate", "verdict", "hil_compare", "recommend")


def _where(gears: str) -> str:
    return "its fixed gears" if gears == "default" else f"gears {gears}"


def _summary(r: CampaignResults, bench: Bench, s: Section) -> Section:
    fit = "" if r.fit is None else (f"; the fit identified {int(np.sum(r.fit[0]['identifiable']))} of "
                                    f"{len(r.fit[0]['values'])} damping coefficients")
    s.add(Paragraph(f"Bench {bench.name!r} ({bench.description}): {len(r.entries)} tests, {len(r.frfs)} with "
                    f"FRFs{fit}. The stages {', '.join(PAPER_ONLY)} model the paper's bench only so far and did not "
                    "run; the requirements below are judged on the fitted model, not measured."))
    if r.tuning is None:
        return s.add(_missing("the calibration", "benchcal run raw/NAME"))
    rows = []
    for sel in r.tuning["selections"]:
        cur = sel["current"]
        rows.append({"where": _where(sel["gears"]),
                     "tests_gains": "every requirement met" if cur["passes"] else
                     f"not met: {', '.join(cur['failing'])}",
                     "set": gains_text(sel["gains"]) if sel["passes"] else
                     f"nothing to set: no grid set passes ({sel['binding']} binds)",
                     "worst_margin": sel["worst_margin"]})
    s.add(Table(["where", "tests_gains", "set", "worst_margin"], rows,
                ["gears", "with the tests' gains", "gains to set on the drive", "worst margin"],
                caption=f"The answer: the gains to set, on {r.tuning['plant']}: {r.tuning['summary']}"))
    return s


def _tests(r: CampaignResults, bench: Bench, s: Section) -> Section:
    rows = []
    for e in r.entries:
        g = e.get("gains")
        rows.append({"id": e["id"], "kind": e["kind"],
                     "gears": " ".join(f"{k}={v}" for k, v in dict(e.get("gears", {})).items()) or "fixed",
                     "duration_s": e.get("duration_s"), "file": e.get("file"),
                     "gains": ", ".join(f"{k} {g[k]:g}" for k in ("kp", "ki", "kd", "tf") if k in g) if g else "",
                     "notes": e.get("notes", "")})
    s.add(Table(["id", "kind", "gears", "duration_s", "file", "gains", "notes"], rows,
                ["id", "kind", "gears", "duration [s]", "log file", "gains", "notes"], caption="Tests of the campaign"))
    first = dict(r.entries[0].get("gears", {})) if r.entries else {}
    s.add(FigureBlock(Drawing.of("bench_figure", bench, {str(k): str(v) for k, v in first.items()}, {}),
                      f"The bench as its description has it ({bench.name}): bodies as tall as the logarithm of their "
                      "inertia, the couplings' stiffness [N m/rad] under them, the gears' ratios, the motors and what "
                      "their drives control, the sensors."))
    return s


def _identification(r: CampaignResults, bench: Bench, s: Section) -> Section:
    if r.fit is None:
        return s.add(_missing("the damping fit", "benchcal fit processed/NAME"))
    from pipeline.model.benchfrf import BenchModel

    arrays, attrs = r.fit
    free = [x.strip() for x in str(attrs["free"]).split(",")]
    prior = BenchModel(bench)
    seen = [bool(x) for x in arrays["identifiable"]]
    near = precise(arrays["values"], arrays["ci_low"], arrays["ci_high"], arrays["identifiable"])
    rows = [{"parameter": n, "value": float(arrays["values"][i]) if seen[i] else "not identified",
             "ci95_low": float(arrays["ci_low"][i]) if seen[i] else None,
             "ci95_high": float(arrays["ci_high"][i]) if seen[i] else None,
             "identified": "to 10 %" if near[i] else "yes" if seen[i] else "no",
             "description": float(prior.value(n))} for i, n in enumerate(free)]
    s.add(Paragraph(f"Least-squares fit of {len(free)} damping coefficients of the description over "
                    f"{attrs['n_residuals']} residuals (cost {float(attrs['cost']):.6g}), from the description's "
                    "values, each model seen through the logging and the estimator's bias. A coefficient the data do "
                    "not see is not identified; model/identified.toml keeps the description's value for it."
                    + (f" Held at the description's values before the fit, because these tests do not see them "
                       f"there (sensitivity below 1e-3 of the largest): {attrs['held']}."
                       if attrs.get("held") else "")))
    s.add(Table(["parameter", "value", "ci95_low", "ci95_high", "identified", "description"], rows,
                ["parameter", "value", "95 % low", "95 % high", "identified", "description's"],
                caption="Identified damping [N m s/rad] (identified: to 10 %, both ends of the interval within 10 %)"))
    figure = fit_figure_block(arrays, lambda name: "(rad/s)/(rad/s)" if name.endswith("_w_ref") else "(rad/s)/(N m)")
    if figure is not None:
        s.add(figure)
    return s


def _tuning(r: CampaignResults, s: Section) -> Section:
    t = r.tuning
    if t is None:
        return s.add(_missing("the calibration", "benchcal run raw/NAME"))
    s.add(Paragraph(f"Brute-force search over a gain grid ({t['n_evaluated']} sets evaluated, {t['mode']}), Table 2's "
                    "frequency-domain requirements on the fitted bench: G6 the speed-controlled motor's body, G4 the "
                    "description's bounded body, DR the disturbance motor's torque. The paper's grid is scaled by the "
                    "bench's rigid inertia over the paper's (Kp, Ki and Kd; tF as it is)."))
    for note in t.get("notes", []):
        s.add(Paragraph(f"Note: {note}."))
    grid = [{"gain": k, **v} for k, v in t.get("grid", {}).items()]
    if grid:
        s.add(Table(["gain", "lo", "hi", "n", "scale"], grid, ["gain", "from", "to", "points", "spacing"],
                    caption="The gain grid"))
    rows = [{"set": i + 1, **g} for i, g in enumerate(t["sets"])]
    s.add(Table(["set", *(k for k, _, _ in GAIN_PARAMETERS)], rows,
                ["set", *(f"{sym} [{unit}]" for _, sym, unit in GAIN_PARAMETERS)], caption="The gain sets chosen"))
    names = t["requirements"]
    per = [{"gears": _where(x["gears"]), "set": x["set"], **{n: x["margins"][n] for n in names},
            "binding": x["binding"]} for x in t["selections"]]
    s.add(Table(["gears", "set", *names, "binding"], per, ["gears", "set", *names, "binding"],
                caption="Relative margin of each requirement at the set chosen (positive: met)"))
    cur = [{"gears": _where(x["gears"]), **{n: x["current"]["margins"][n] for n in names}} for x in t["selections"]]
    s.add(Table(["gears", *names], cur, ["gears", *names],
                caption="Relative margin of each requirement with the gains the tests ran with"))
    return s


def build_bench_document(r: CampaignResults, bench: Bench) -> Document:
    """The report of a processed campaign on a described bench.

    Parameters
    ----------
    r : CampaignResults
        What its stages wrote (``tuning`` is :func:`pipeline.tune.benchtune.calibrate_bench`'s document).
    bench : Bench
        The bench.

    Returns
    -------
    Document
    """
    name = r.logger.get("campaign", {}).get("name") or r.label.rsplit("/", 1)[-1]
    doc = Document(title=f"benchcal report: {name}",
                   subtitle=f"{len(r.entries)} tests on bench {bench.name} - benchcal {__version__}",
                   identification=identification(r.logger, len(r.entries)))
    frf = Section("frf", "Frequency responses")
    doc.sections = [_summary(r, bench, Section("summary", "Summary: the gains to set")),
                    _tests(r, bench, Section("tests", "Tests")),
                    _frf(r, frf) if r.frfs else frf.add(_missing("the FRF stage", "benchcal frf processed/NAME")),
                    _identification(r, bench, Section("identification", "Identified damping")),
                    _tuning(r, Section("tuning", "PID calibration"))]
    return doc

