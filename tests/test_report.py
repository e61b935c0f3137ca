"""The report: the HTML parsed back (sections, figures, escaped strings, numbers equal to the processed
files) and the PDF read back with pypdf."""

from __future__ import annotations

import json
import re
import shutil
from html.parser import HTMLParser
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest
from pypdf import PdfReader

from pipeline.cli import main
from pipeline.identify.fit import precise
from pipeline.io.results import read_arrays_h5
from pipeline.model.params import TABLE1
from pipeline.report.document import Table
from pipeline.report.sections import SECTION_KEYS
from pipeline.report.typeset import typeset_symbols
from tests.stagecalls import read_validation, report_campaign

#: Campaign-level: `make test-fast` leaves these out.
pytestmark = pytest.mark.slow


class _Report(HTMLParser):
    """Sections, figures and tables (caption, headings, rows of (text, data-value)) of a report."""

    def __init__(self) -> None:
        super().__init__()
        self.sections: list[str] = []
        self.figures = 0
        #: figures per section id
        self.section_figures: dict[str, int] = {}
        self.svgs = 0
        self.tags: set[str] = set()
        self.attrs: list[tuple[str, str | None]] = []
        self.tables: list[dict] = []
        self._in: list[str] = []
        self._cell: list | None = None

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.tags.add(tag)
        a = dict(attrs)
        if tag in ("table", "section", "figure", "caption", "th", "td", "tr", "svg"):
            self._in.append(tag)
        if tag == "section":
            self.sections.append(a["id"] or "")
        elif tag == "figure":
            self.figures += 1
            if self.sections:
                self.section_figures[self.sections[-1]] = self.section_figures.get(self.sections[-1], 0) + 1
        elif tag == "svg" and "figure" in self._in:
            self.svgs += 1
        elif tag == "table":
            self.tables.append({"caption": "", "heads": [], "rows": []})
        elif tag == "tr" and self.tables:
            self.tables[-1]["rows"].append([])
        elif tag in ("td", "th"):
            self._cell = ["", a.get("data-value")]
        if "svg" not in self._in:
            self.attrs.extend(attrs)

    def handle_endtag(self, tag: str) -> None:
        if tag in ("td", "th") and self._cell is not None and self.tables:
            t = self.tables[-1]
            if tag == "th":
                t["heads"].append(self._cell[0])
            else:
                t["rows"][-1].append(tuple(self._cell))
            self._cell = None
        if self._in and self._in[-1] == tag:
            self._in.pop()

    def handle_data(self, data: str) -> None:
        if self._cell is not None:
            self._cell[0] += data
        elif self._in and self._in[-1] == "caption":
            self.tables[-1]["caption"] += data

    def table(self, caption: str) -> list[dict[str, tuple[str, str | None]]]:
        t = next(t for t in self.tables if t["caption"].startswith(caption))
        return [dict(zip(t["heads"], r, strict=True)) for r in t["rows"] if r]


@pytest.fixture(scope="module")
def reported(analysed: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """The analysed campaign with every stage run, a hostile description and note, and its report."""
    root = tmp_path_factory.mktemp("report")
    work = root / "c"
    shutil.copytree(analysed, work)
    ident = str(work / "model" / "identified.toml")
    assert main(["modal", "--params", ident, "--gears", "3:4,5:5", "--out", str(work / "modal")]) == 0
    assert main(["sensitivity", "--params", ident, "--out", str(work / "sensitivity")]) == 0
    # the tune stage as `run` calls it: the campaign's closed-loop pair, its fit's uncertainty, its current gains
    from pipeline.io.campaign import CampaignStore
    from pipeline.stages import tune

    out = tune.run(CampaignStore.of_processed(work, root / "unused"))
    assert out.written["tuning.json"].parent == work / "tuning"
    assert main(["validate", str(work)]) in (0, 1)
    assert main(["hil", "compare", str(work)]) == 0
    lg = json.loads((work / "logger.json").read_text())
    lg["campaign"]["description"] = '<script>alert("description")</script>'
    (work / "logger.json").write_text(json.dumps(lg))
    with h5py.File(work / "tests" / "rst_step.h5", "r+") as f:
        entry = json.loads(f.attrs["entry_json"])
        entry["notes"] = "$x_{1 $ <img src=x onerror=alert(1)> & more"
        f.attrs["entry_json"] = json.dumps(entry)
    out = root / "reports" / "c"
    assert main(["report", str(work), "--out", str(out)]) == 0
    return work, out


def _parse(out: Path) -> tuple[str, _Report]:
    text = (out / "index.html").read_text()
    p = _Report()
    p.feed(text)
    return text, p


def test_html_sections_figures_and_no_outside_resources(reported: tuple[Path, Path]) -> None:
    work, out = reported
    text, p = _parse(out)
    assert p.sections == list(SECTION_KEYS)
    n_frf = sum(len([k for k in h5py.File(f) if isinstance(h5py.File(f)[k], h5py.Group)])
                for f in (work / "frf").glob("*.h5"))
    # what each section draws of this campaign: the current-against-recommended FRFs (1 closed-loop pair), an
    # FRF figure each, the fit, mode shapes of 2 pairs x 2 loops, 7 sensitivity families (6 of the paper's and
    # the drive's torque lag), the map, 2 steps, the HiL comparison, and the time histories and auto-spectra of
    # the 3 chirp tests; and the bench's driveline beside the tests
    assert n_frf == 5
    expected = {"summary": 1, "tests": 1, "frf": n_frf, "identification": 1, "modal": 4, "sensitivity": 7, "tuning": 1,
                "steps": 2, "hil": 1, "appendix": 3 + 3}
    assert p.section_figures == expected
    assert p.figures == p.svgs == sum(expected.values())
    assert "script" not in p.tags
    assert "link" not in p.tags
    assert "img" not in p.tags
    assert "iframe" not in p.tags
    assert not [a for a in p.attrs if a[0] in ("src", "href") and a[1] and not a[1].startswith("#")]
    assert "Not available" not in text
    [bands] = [tb for tb in p.tables if tb["caption"].startswith("Validity bands: each edge and what sets it")]
    reasons = [cell[0] for row in bands["rows"][1:] for cell in row[4:5] + row[6:7]]
    assert reasons
    assert all(r.startswith(("the excitation's band", "the coherence, below", "the frequency resolution",
                             "the lowest bin", "the highest bin")) for r in reasons), reasons


def test_strings_from_logs_and_manifests_are_escaped(reported: tuple[Path, Path]) -> None:
    _, out = reported
    text, p = _parse(out)
    assert "<script" not in text
    assert "<img" not in text
    assert '&lt;script&gt;alert(&quot;description&quot;)&lt;/script&gt;' in text
    notes = {r["id"][0]: r["notes"][0] for r in p.table("Tests of the campaign")}
    assert notes["rst_step"] == "$x_{1 $ <img src=x onerror=alert(1)> & more"


def test_table_numbers_equal_the_processed_files(reported: tuple[Path, Path]) -> None:
    work, out = reported
    _, p = _parse(out)
    arrays, attrs = read_arrays_h5(work / "model" / "fit.h5")
    free = [x.strip() for x in str(attrs["free"]).split(",")]
    rows = p.table("Identified parameters")
    assert [r["parameter"][0] for r in rows] == free
    toml = (work / "model" / "identified.toml").read_text()
    prior = TABLE1
    flagged = 0
    near = precise(arrays["values"], arrays["ci_low"], arrays["ci_high"], arrays["identifiable"])
    assert near.any()
    for i, r in enumerate(rows):
        assert r["identified"][0] == ("to 10 %" if near[i] else "yes" if arrays["identifiable"][i] else "no")
        if arrays["identifiable"][i]:
            assert float(r["value"][1]) == float(arrays["values"][i])
            assert float(r["ci95_low"][1]) == float(arrays["ci_low"][i])
            continue
        # a parameter the data cannot see: no number, no interval, and the parameter file keeps the prior
        flagged += 1
        assert r["value"] == ("not identified", None)
        assert r["ci95_low"][1] is None
        assert r["ci95_high"][1] is None
        assert f"# {free[i]}: not identified by this campaign's data" in toml
        assert f"\n{free[i]} = {float(getattr(prior, free[i]))!r}\n" in toml
    assert flagged >= 1
    val = read_validation(work)
    rows = p.table("FRF error inside the validity band")
    assert len(rows) == len(val["frf"])
    for r, v in zip(rows, val["frf"], strict=True):
        assert (r["test_id"][0], r["name"][0]) == (v["test_id"], v["name"])
        for k in ("mag_db_worst", "mag_db_rms", "phase_deg_worst", "phase_deg_rms"):
            assert float(r[k][1]) == v[k]
    rows = p.table("Table 2 on the measured FRFs")
    assert [float(r["model"][1]) for r in rows] == [v["model"] for v in val["requirements"]]
    assert [r["passed"][0] for r in rows] == ["yes" if v["passed"] else "no" for v in val["requirements"]]
    tuning = json.loads((work / "tuning" / "tuning.json").read_text())
    rows = p.table("Gain sets")
    assert float(rows[0]["Kp [N m/(rad/s)]"][1]) == tuning["gains"]["5:5"]["kp"]
    rows = p.table("Per gear pair")
    assert [r["pair"][0] for r in rows] == tuning["pairs"]
    assert float(rows[0]["worst margin"][1]) == tuning["worst_margin"]["5:5"]
    assert float(rows[0]["P(pass)"][1]) == tuning["uncertainty"]["pairs"]["5:5"]["p_pass"]
    rows = p.table("Current against recommended gains")
    assert [r["gains"][0] for r in rows] == ["current", "recommended"]
    assert float(rows[0]["worst margin"][1]) == tuning["current"]["5:5"]["worst_margin"]
    assert float(rows[1]["worst margin"][1]) == tuning["worst_margin"]["5:5"]
    # the verdict with the drive's gains: the validation's value (measured where it could), unit, relative margin
    rows = p.table("Requirements with the gains the drive ran with")
    assert [float(r["value"][1]) for r in rows] == [v["measured"] if v["source"] == "measured" else v["model"]
                                                    for v in val["requirements"]]
    assert [r["value from"][0] for r in rows] == [v["source"] for v in val["requirements"]]
    assert [r["unit"][0] for r in rows] == ["-", "-", "Hz", "Hz", "(rad/s)/(N m)"]
    for r, v in zip(rows, val["requirements"], strict=True):
        value = v["measured"] if v["source"] == "measured" else v["model"]
        rel = (v["limit"] - value if v["kind"] == "max" else value - v["limit"]) / v["limit"]
        assert float(r["margin"][1]) == pytest.approx(rel, rel=1e-12)
        assert r["met"][0] == ("yes" if v["passed"] else "no")
    rows = p.table("The gains to set on the drive")
    assert [float(rows[0][h][1]) for h in ("Kp [N m/(rad/s)]", "Ki [N m/rad]", "Kd [N m/(rad/s^2)]", "tF [s]")] \
        == [tuning["gains"]["5:5"][k] for k in ("kp", "ki", "kd", "tf")]
    rows = p.table("Inputs")
    prov = {r["test_id"][0]: r["source_sha256"][0] for r in rows}
    with h5py.File(work / "tests" / "ol_chirp.h5") as f:
        assert prov["ol_chirp"] == f["provenance"].attrs["source_sha256"]


def _plain(text: str) -> str:
    """Text as compared across the HTML and the PDF: a math italic letter or a subscript digit as its plain
    one (NFKC), the dot of a speed (a combining accent, set over the letter in the PDF) left out."""
    import unicodedata

    return unicodedata.normalize("NFKC", text).replace("\u0307", "")


def test_pdf_prints_a4_with_no_lone_heading_and_every_table_whole(reported: tuple[Path, Path]) -> None:
    """Read back with pypdf: one page size (A4 portrait), no page that holds only a heading, every figure
    placed, and the text of every table cell of the HTML present (wrapped, never cut)."""
    _, out = reported
    reader = PdfReader(out / "report.pdf")
    _, p = _parse(out)
    sizes = [(round(float(pg.mediabox.width)), round(float(pg.mediabox.height))) for pg in reader.pages]
    assert set(sizes) <= {(595, 842), (842, 595)}           # A4, a wide table on a landscape page
    assert sizes[0] == (595, 842)
    texts = [pg.extract_text() for pg in reader.pages]
    assert texts[0].rstrip().endswith(f"page 1 of {len(reader.pages)}")
    assert "benchcal report" in texts[0]
    assert "Summary and findings" in texts[0]
    assert any("Provenance" in t for t in texts)
    # the appendices last: the time histories, then the figures the sections refer to; the body before them
    # (the document a reader goes through) twelve pages and the contents for the demo-sized campaign
    body = [i for i, t in enumerate(texts) if not t.lstrip().startswith("Contents")]
    first = next(i for i in body if "Appendix: the chirp tests" in texts[i])
    figures_at = next(i for i in body if "Appendix: figures and tables of the sections above" in texts[i])
    assert any("Provenance" in t for t in texts[:first])
    assert first < figures_at
    assert first <= 13
    titles = {"Contents", "Summary and findings", "Tests", "Frequency responses", "Identified parameters",
              "Modal analysis", "PID calibration", "Validation", "Step responses", "HiL manoeuvres", "Provenance",
              "Appendix: the chirp tests' time histories"}
    for i, t in enumerate(texts):
        body = [re.sub(r"^\d+\.\s*", "", ln) for ln in t.splitlines() if ln.strip()
                and not ln.startswith("benchcal report:") and not ln.startswith("page ")]
        assert not (body and set(body) <= titles), f"page {i + 1} holds only {body}"
    # every figure placed as vector graphics (its SVG, text as text): no raster image, one caption each
    assert sum(len(pg.images) for pg in reader.pages) == 0
    numbers = {int(m) for t in texts for m in re.findall(r"Figure\s(\d+):", t)}
    assert numbers == set(range(1, p.figures + 1))
    # every word of every table cell is in the PDF's text (cells wrap, so compare words, not lines; a word
    # longer than its column, such as a SHA-256, is split over lines into pieces that are each there)
    words = set(_plain(" ".join(texts)).split())

    def present(w: str) -> bool:
        if w in words or w.rstrip(".,;") in words:
            return True
        return any(w.startswith(t) and len(t) >= 4 and present(w[len(t):]) for t in words if len(t) < len(w))

    missing = [(t["caption"], w) for t in p.tables for row in t["rows"] for cell in row    # symbols as typeset
               for w in _plain(typeset_symbols(cell[0])).split() if len(w) > 2 and not present(w)]
    assert not missing[:5], f"{len(missing)} cell words missing from the PDF, e.g. {missing[:5]}"


def test_report_of_an_ingested_only_campaign_names_what_is_missing(analysed: Path, tmp_path: Path) -> None:
    work = tmp_path / "c"
    shutil.copytree(analysed / "tests", work / "tests")
    r = report_campaign(work, tmp_path / "out")
    text = r.html.read_text()
    assert text.count("Not available") >= 6
    assert "benchcal frf processed/NAME" in text
    assert len(PdfReader(r.pdf).pages) == r.pages


def test_report_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["report", str(tmp_path / "nothing")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert "not a processed campaign" in err


class _Shading(HTMLParser):
    """Per inline SVG: the x extents of the shaded runs of valid bins and the x of the measured (valid) vertices.

    Both in the SVG's own coordinates, so the check needs no axis transform; the figures give the magnitude
    axes' spans (one collection, a path per run) the id ``valid-runs`` and its valid line the id
    ``measured-valid``.
    """

    def __init__(self) -> None:
        super().__init__()
        self.figures: list[dict[str, list]] = []
        self._groups: list[str | None] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = dict(attrs)
        if tag == "svg":
            self.figures.append({"runs": [], "valid": []})
        elif tag == "g":
            self._groups.append(a.get("id"))
        elif tag == "path" and self.figures and {"valid-runs", "measured-valid"} & set(self._groups):
            xs = [float(x) for x in re.findall(r"[ML]\s*(-?[\d.]+(?:e[-+]?\d+)?)\s", (a.get("d") or "") + " ")]
            key = "runs" if "valid-runs" in self._groups else "valid"
            if key == "runs":
                self.figures[-1]["runs"].append((min(xs), max(xs)))
            else:
                self.figures[-1]["valid"].extend(xs)

    def handle_endtag(self, tag: str) -> None:
        if tag == "g" and self._groups:
            self._groups.pop()


def test_no_measured_valid_point_lies_outside_a_shaded_valid_bin(reported: tuple[Path, Path]) -> None:
    """Parsed from the page's SVG: every vertex of each FRF's "measured (valid)" line lies in a shaded run."""
    _, out = reported
    p = _Shading()
    p.feed((out / "index.html").read_text())
    bode = [f for f in p.figures if f["valid"]]
    assert len(bode) == 5                                  # the campaign's five measured FRFs
    for f in bode:
        assert f["runs"]
        x = np.asarray(f["valid"])
        inside = np.zeros(x.size, dtype=bool)
        for lo, hi in f["runs"]:
            inside |= (x >= lo - 1e-3) & (x <= hi + 1e-3)
        assert inside.all(), f"{np.count_nonzero(~inside)} measured (valid) vertices outside the shaded runs"


def test_bode_figures_draw_the_limits_and_shade_only_valid_bins() -> None:
    """Unit level: the limit lines on |G6_RST| and the shading from the runs of valid bins, not the band's hull."""
    from pipeline.report.figures import bode_figure, valid_runs

    f = np.geomspace(0.1, 100.0, 400)
    H = 1.0 / (1.0 + 1j * f / 2.0)
    valid = (f > 0.5) & (f < 40.0) & ~((f > 5.0) & (f < 8.0))           # a hole of low coherence inside the band
    runs = valid_runs(f, valid)
    assert len(runs) == 2
    assert runs[0][1] < 5.0 < 8.0 < runs[1][0]
    fig = bode_figure(f, H, H, np.where(valid, 0.99, 0.1), valid, (0.5, 40.0), 0.9, "G6_RST", "-",
                      limits=[(1.3, "peak limit"), (1 / np.sqrt(2), "-3 dB (bandwidth)")])
    mag = fig.axes[0]
    labels = [ln.get_label() for ln in mag.get_lines()]
    assert "peak limit (1.3)" in labels
    assert "-3 dB (bandwidth) (0.707)" in labels
    level = next(ln for ln in mag.get_lines() if ln.get_label() == "peak limit (1.3)").get_ydata()[0]
    assert level == pytest.approx(20 * np.log10(1.3))
    # the shaded spans are the valid runs: nothing shaded over the hole
    (spans,) = [c for c in mag.collections if c.get_gid() == "valid-runs"]
    edges = [(float(p.vertices[:, 0].min()), float(p.vertices[:, 0].max())) for p in spans.get_paths()]
    np.testing.assert_allclose(edges, runs)
    # the measured line is drawn over the model's
    z = {ln.get_label(): ln.get_zorder() for ln in mag.get_lines()}
    assert z["measured (valid)"] > z["model"]
    # the error panel: measured against model in dB and degrees, on the valid bins only
    H_meas = H * 1.1 * np.exp(0.05j)                     # +0.83 dB, +2.9 degrees
    fig = bode_figure(f, H_meas, H, np.where(valid, 0.99, 0.1), valid, (0.5, 40.0), 0.9, "G6_RST", "-")
    err_ax = fig.axes[2]
    (db_line,) = [ln for ln in err_ax.get_lines() if ln.get_label() == "magnitude [dB]"]
    y = np.asarray(db_line.get_ydata(), dtype=float)
    x = np.asarray(db_line.get_xdata(), dtype=float)
    np.testing.assert_allclose(y[np.isfinite(y)], 20 * np.log10(1.1), rtol=1e-9)
    assert np.all(np.isnan(y[(x > 5.5) & (x < 7.5)]))     # nothing drawn over the hole
    phase = next(ln for a in fig.axes for ln in a.get_lines() if ln.get_label() == "phase [deg]")
    ph = np.asarray(phase.get_ydata(), dtype=float)
    np.testing.assert_allclose(ph[np.isfinite(ph)], np.degrees(0.05), rtol=1e-9)


def test_the_summary_holds_current_against_recommended(reported: tuple[Path, Path]) -> None:
    """The first section answers the question: the drive's gains and the recommended ones, with margins."""
    work, out = reported
    _, p = _parse(out)
    assert p.sections[0] == "summary"
    # the answer first: the verdict with the drive's gains, the gains to set, what they change, both on the model
    summary_tables = [t["caption"] for t in p.tables[:3]]
    assert [c.split(":")[0].split(" (")[0] for c in summary_tables] == [
        "Requirements with the gains the drive ran with", "The gains to set on the drive, per gear pair",
        "What the recommended gains change against the drive's"]
    assert any(t["caption"].startswith("Current against recommended gains on the campaign's model")
               for t in p.tables)                              # the like-for-like detail, in the calibration
    rows = p.table("What the recommended gains change")
    assert [r["quantity"][0] for r in rows][:3] == ["Fig. 24 step overshoot", "Fig. 24 rise time",
                                                    "Fig. 24 settling time"]
    hil = json.loads((work / "hil" / "hil_compare.json").read_text())
    cur, rec = (next(r for r in hil["rows"] if r["maneuver"] == "tip-in" and r["gains"] == g)
                for g in ("current", "recommended"))
    [tip] = [r for r in rows if r["quantity"][0] == "HiL tip-in: M2 speed-error RMS"]
    assert (float(tip["drive's gains"][1]), float(tip["recommended"][1])) == (cur["speed_error_rms"],
                                                                                rec["speed_error_rms"])
    assert tip["change"][0] == f"{(rec['speed_error_rms'] / cur['speed_error_rms'] - 1) * 100:+.1f} %"
    tuning = json.loads((work / "tuning" / "tuning.json").read_text())
    rows = p.table("Current against recommended gains")
    assert [r["gains"][0] for r in rows] == ["current", "recommended"]
    assert float(rows[0]["Kp [N m/(rad/s)]"][1]) == tuning["current"]["5:5"]["gains"]["kp"]
    assert float(rows[1]["G6_RST_peak ≤ 1.3"][1]) == tuning["margins_rel"]["5:5"]["G6_RST_peak_max"]
    assert "G6_RST_bandwidth_hz ≥ 2 Hz" in rows[0]
    # with the closed-loop FRFs of both gain sets drawn against the limits, and the word on the paper's gains
    text, _ = _parse(out)
    summary = text[text.index('<section id="summary">'):text.index('<section id="tests">')]
    assert "Gears 5:5: the closed-loop FRFs on the campaign&#x27;s model with the gains the drive ran" in summary
    assert "The drive ran the paper&#x27;s Table 3 gains" in summary
    assert rows[0]["passed"][0] == ("yes" if tuning["current"]["5:5"]["passed"] else "no")


def test_the_hil_comparison_is_in_the_report_per_pair(reported: tuple[Path, Path]) -> None:
    """The current and recommended gains in the HiL manoeuvres: a table of the metrics and a figure per pair."""
    work, out = reported
    text, p = _parse(out)
    doc = json.loads((work / "hil" / "hil_compare.json").read_text())
    assert doc["pairs"] == ["5:5"]
    rows = p.table("HiL comparison, gears 5:5")
    assert [(r["maneuver"][0], r["gains"][0]) for r in rows] == [
        ("tip-in", "current"), ("tip-in", "recommended"), ("tip-out", "current"), ("tip-out", "recommended")]
    for shown, row in zip(rows, doc["rows"], strict=True):
        assert float(shown["speed_error_rms [rad/s]"][1]) == row["speed_error_rms"]
        assert float(shown["shuffle_ptp [N m]"][1]) == row["shuffle_ptp"]
    hil = text[text.index('<section id="hil">'):text.index('<section id="provenance">')]
    assert hil.count("<figure") == 1
    assert "Gears 5:5, recommended against current gains: tip-in: M2&#x27;s RMS speed error" in hil or \
        "Gears 5:5, recommended against current gains: tip-in: M2's RMS speed error" in hil


def _font_sizes(page: Any) -> list[tuple[float, str]]:
    """(effective size [pt], text) of every piece of text on a PDF page (the text and current matrices applied)."""
    out: list[tuple[float, str]] = []

    def visit(text: str, cm: list[float], tm: list[float], font: Any, size: float) -> None:
        if text.strip():
            a, b = tm[0] * cm[0] + tm[1] * cm[2], tm[0] * cm[1] + tm[1] * cm[3]
            out.append((size * (a * a + b * b) ** 0.5, text))

    page.extract_text(visitor_text=visit)
    return out


def test_the_pdf_is_a_document_to_hand_on(reported: tuple[Path, Path]) -> None:
    """Page 1: the title, the identification block and the answer (every gain and requirement value whole);
    fonts embedded; the table of contents with page numbers; no local path; no text smaller than 7.5 pt."""
    work, out = reported
    reader = PdfReader(out / "report.pdf")
    first = reader.pages[0].extract_text()
    for field in ("campaign", "customer", "bench", "device under test", "test date", "operator", "report revision"):
        assert field in first
    tuning = json.loads((work / "tuning" / "tuning.json").read_text())
    for k in ("kp", "ki", "kd", "tf"):
        assert re.search(rf"(?<![\d.]){re.escape(format(tuning['gains']['5:5'][k], '.4g'))}(?![\d])", first), k
    val = read_validation(work)
    for v in val["requirements"]:
        value = v["measured"] if v["source"] == "measured" else v["model"]
        assert format(value, ".4g") in first, v["metric"]
    assert "G₆,RST peak ≤ 1.3" in first                      # symbols typeset, not G6_RST_peak
    assert str(work) not in " ".join(p.extract_text() for p in reader.pages)
    # every font embedded (a subset), none of the standard 14 that a viewer substitutes, and only the families
    # the document names (the machine's own fonts are not looked at: the PDF is the same on every machine)
    for page in reader.pages[:6]:
        for font in page["/Resources"]["/Font"].values():
            font = font.get_object()
            assert re.fullmatch(r"/[A-Z]{6}\+(DejaVuSans(-Bold)?|NewCMMath-Book)(-Identity-H)?",
                                str(font["/BaseFont"])), font["/BaseFont"]
            desc = (font["/DescendantFonts"][0].get_object() if "/DescendantFonts" in font else font)
            assert any(k.startswith("/FontFile") for k in desc["/FontDescriptor"].get_object()), font["/BaseFont"]
    contents = next(p.extract_text() for p in reader.pages if p.extract_text().lstrip().startswith("Contents"))
    assert re.search(r"Summary and findings[ .]*1\b", contents)
    # no text smaller than 7.5 pt on any page, the figures' own labels included (they are drawn at print size)
    assert min(size for pg in reader.pages for size, _ in _font_sizes(pg)) >= 7.45


def test_the_identification_block_is_the_manifests_and_no_string_can_inject(tmp_path: Path) -> None:
    """Page 1 names what the manifest gives and says "not given" for the rest; any string of a manifest is
    set as it is (Typst markup, math and code in it stay text)."""
    import io

    from pipeline.errors import BenchcalError
    from pipeline.io.schema import check_manifest
    from pipeline.report.document import Document, Paragraph, Section
    from pipeline.report.sections import identification
    from pipeline.report.typeset import pdf_bytes

    evil = 'ACME "#import" $x^2$ ] [ #pagebreak() \\ <lbl>'
    logger = {"campaign": {"name": "c", "customer": evil, "operator": "J. Doe"},
              "log_start_utc": "2026-11-30T08:00:00Z"}
    rows = dict(identification(logger, 3))
    assert rows["customer"] == evil
    assert rows["bench"] == rows["device under test"] == rows["report revision"] == "not given"
    assert rows["test date"] == "2026-11-30 (the logs' start)"
    doc = Document("benchcal report: c", "3 tests", [Section("summary", "Summary", [Paragraph(evil)])],
                   identification=list(rows.items()))
    reader = PdfReader(io.BytesIO(pdf_bytes(doc)))
    assert len(reader.pages) == 1
    text = reader.pages[0].extract_text()
    assert text.count(evil) == 2
    assert "J. Doe" in text
    doc_ok = {"format": "benchcal-campaign", "version": 1, "campaign": {"name": "x", "customer": "ACME"}}
    check_manifest(doc_ok, tmp_path / "campaign.toml")
    doc_ok["campaign"]["operator"] = 7
    with pytest.raises(BenchcalError, match=r"campaign\.operator"):
        check_manifest(doc_ok, tmp_path / "campaign.toml")


def test_the_sensitivity_tables_mark_the_values_that_miss_their_limit(reported: tuple[Path, Path]) -> None:
    """Each value that misses its Table 2 limit is marked, cell by cell (a row of six values with one miss is not
    all pink); the PDF marks the same cells."""
    _, out = reported
    text = (out / "index.html").read_text()
    start = text.index("Table 2 metrics against DCT gear g1")
    table = text[start:text.index("</table>", start)]
    limits = {"G6_RST_peak": ("max", 1.3), "G4_RST_peak": ("max", 1.5), "G6_RST_bandwidth_hz": ("min", 2.0),
              "G6_DR_band_width_hz": ("max", 4.0), "G6_DR_peak": ("max", 0.25)}
    heads = re.findall(r"<th>([^<]*)</th>", table)
    assert "tr class=\"fail\"" not in table
    checked, missed = 0, 0
    for row in re.findall(r"<tr>(.*?)</tr>", table)[1:]:
        cells = re.findall(r'<td( class="[^"]*")?(?: data-value="([^"]*)")?>([^<]*)</td>', row)
        for head, (cls, value, _) in zip(heads, cells, strict=True):
            metric = next((m for m in limits if head.startswith(m + " ")), None)
            if metric is None or not value:
                continue
            kind, lim = limits[metric]
            misses = float(value) > lim if kind == "max" else float(value) < lim
            assert ("fail" in cls) == misses, (head, value)
            checked, missed = checked + 1, missed + misses
    assert checked == 30                     # six gears, five requirements
    assert 0 < missed < checked


def test_the_column_sizes_come_from_the_fonts_and_no_column_is_narrower_than_its_longest_word() -> None:
    """The advances the tables are sized from are DejaVu Sans's and DejaVu Sans Bold's (read from the font
    files here); a table too wide for its page gets explicit widths, each column at least its longest word
    or number (Typst left alone shrank every column alike, and "recommended" ran into the next heading)."""
    from matplotlib import font_manager
    from matplotlib.ft2font import FT2Font, LoadFlags

    from pipeline.report import typeset

    for bold in (False, True):
        font = FT2Font(font_manager.findfont(font_manager.FontProperties(family="DejaVu Sans",
                                                                         weight="bold" if bold else "normal")))
        em = font.units_per_EM
        read = [font.load_glyph(font.get_char_index(c), LoadFlags.NO_SCALE).horiAdvance / em for c in range(32, 127)]
        assert np.allclose(typeset._ADVANCE_EM[bold], read, atol=6e-4)
    heads = ["campaign", "recommended", "identified", "margin G6_RST bandwidth_hz", "Kp [N m/(rad/s)]"]
    row = {h: v for h, v in zip(heads, ["default", "5:5: Kp 0.9729, Ki 57.97, Kd 1.167, tF 3.162", "7 of 11",
                                        -0.01755123, 1.5], strict=True)}
    t = Table(heads, [row] * 3, digits=4)
    assert typeset._column_widths(t, heads, heads, 1000.0) == str(len(heads))      # room: Typst sizes them
    widths = [float(w.removesuffix("pt")) for w in
              typeset._column_widths(t, heads, heads, 200.0).strip("(),").split(", ")]
    longest = [typeset._width_em("recommended", bold=True), typeset._width_em("identified", bold=True),
               typeset._width_em("-0.01755")]
    for w, need in zip([widths[1], widths[2], widths[3]], longest, strict=True):
        assert w >= need * typeset.TABLE_PT + 6.0
