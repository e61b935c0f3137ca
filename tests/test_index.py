"""The cross-campaign index: the drift statistics against independent computations, and four synthetic
campaigns (one with a coupling's damping doubled, one changed within its interval) through `benchcal run`
and `benchcal index`, the page parsed back."""

from __future__ import annotations

import csv
import json
import math
import re
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import chi2

from pipeline.cli import main
from pipeline.identify.drift import Z95, IdentifiedSet, coefficient_drift, joint_drift, modal_shift
from pipeline.records import CampaignSummary
from pipeline.stages.index import choose_reference, ordered


def _set(values: list[float], se: list[float], corr: np.ndarray | None = None) -> IdentifiedSet:
    names = tuple(f"c{i}" for i in range(len(values)))
    return IdentifiedSet(names, np.array(values, float), np.array(se, float),
                         np.eye(len(values)) if corr is None else corr)


def test_from_fit_reads_the_log_intervals_and_leaves_flagged_coefficients_out() -> None:
    v = np.array([2.0, 0.5, 1e-6])
    se = np.array([0.01, 0.2, np.nan])
    arrays = {"values": v, "ci_low": v * np.exp(-Z95 * se), "ci_high": v * np.exp(Z95 * se),
              "identifiable": np.array([True, True, False]), "correlation": np.eye(3)}
    s = IdentifiedSet.from_fit(arrays, {"free": "a, b, c"})
    assert s.names == ("a", "b", "c")
    np.testing.assert_allclose(s.log_se[:2], se[:2])
    assert math.isnan(s.log_se[2])
    assert s.identified() == {"a": 2.0, "b": 0.5}


def test_coefficient_and_joint_drift_against_their_definitions() -> None:
    rho = 0.6
    corr = np.array([[1.0, rho], [rho, 1.0]])
    ref = _set([2.0, 0.5], [0.01, 0.02], corr)
    cur = _set([2.0 * math.exp(0.05), 0.5 * math.exp(-0.01)], [0.02, 0.02], corr)
    rows = coefficient_drift(ref, cur, threshold=2.0)
    assert rows[0]["z"] == pytest.approx(0.05 / math.hypot(0.01, 0.02))      # 2.24
    assert rows[0]["flagged"]
    assert not rows[1]["flagged"]
    assert not coefficient_drift(ref, cur, threshold=3.0)[0]["flagged"]
    assert rows[0]["change_pct"] == pytest.approx(100 * (math.exp(0.05) - 1))
    # the joint test with the correlations: S = S_ref + S_cur, d2 = D^T S^-1 D
    S = corr * np.outer([0.01, 0.02], [0.01, 0.02]) + corr * np.outer([0.02, 0.02], [0.02, 0.02])
    D = np.array([0.05, -0.01])
    j = joint_drift(ref, cur)
    assert j["d2"] == pytest.approx(D @ np.linalg.solve(S, D))
    assert j["p_value"] == pytest.approx(chi2.sf(j["d2"], 2))
    # a coefficient one side did not identify is not judged
    half = _set([2.0, 0.5], [0.01, np.nan])
    assert coefficient_drift(ref, half)[1]["z"] is None
    assert "not identified in this campaign" in coefficient_drift(ref, half)[1]["note"]


def test_drift_false_alarms_match_the_threshold_for_honest_intervals() -> None:
    """Monte Carlo: estimates drawn with their stated errors flag |z| > 3 at the normal rate (0.27 %)."""
    rng = np.random.default_rng(0)
    se = np.array([0.01, 0.05, 0.002])
    truth = np.array([1.0, 4.0, 7.5])
    flags = 0
    d2 = []
    for _ in range(200):
        a = truth * np.exp(rng.normal(0, se))
        b = truth * np.exp(rng.normal(0, se))
        rows = coefficient_drift(_set(list(a), list(se)), _set(list(b), list(se)))
        flags += sum(r["flagged"] for r in rows)
        d2.append(joint_drift(_set(list(a), list(se)), _set(list(b), list(se)))["d2"])
    assert flags <= 6                                   # expected 1.6 of 600
    assert np.mean(np.array(d2) > chi2.ppf(0.95, 3)) == pytest.approx(0.05, abs=0.04)


def test_modal_shift_pairs_modes_of_the_same_pair_loop_and_index() -> None:
    ref = [{"g1": "5", "g2": "5", "loop": "open", "mode": "2", "kind": "oscillating", "f_natural_hz": 10.0},
           {"g1": "5", "g2": "5", "loop": "open", "mode": "1", "kind": "rigid", "f_natural_hz": 0.0}]
    cur = [{"g1": "5", "g2": "5", "loop": "open", "mode": "2", "kind": "oscillating", "f_natural_hz": 10.5},
           {"g1": "3", "g2": "4", "loop": "open", "mode": "2", "kind": "oscillating", "f_natural_hz": 9.0}]
    (row,) = modal_shift(ref, cur)
    assert row["shift_hz"] == pytest.approx(0.5)
    assert row["shift_pct"] == pytest.approx(5.0)
    # with shapes, modes pair by MAC, not by index: a renumbered mode still meets its reference
    def shape(mags: list[float]) -> dict[str, float]:
        return {**{f"psi{k + 1}_abs": m for k, m in enumerate(mags)}, **{f"psi{k + 1}_deg": 0.0 for k in range(6)}}
    a, b = [1, 0.5, 0.1, 0, 0, 0], [0, 0, 0.2, 1, 0.8, 0.3]
    ref = [{"g1": "5", "g2": "5", "loop": "open", "mode": "2", "kind": "oscillating", "f_natural_hz": 10.0, **shape(a)},
           {"g1": "5", "g2": "5", "loop": "open", "mode": "3", "kind": "oscillating", "f_natural_hz": 50.0, **shape(b)}]
    cur = [{"g1": "5", "g2": "5", "loop": "open", "mode": "2", "kind": "oscillating", "f_natural_hz": 49.0, **shape(b)},
           {"g1": "5", "g2": "5", "loop": "open", "mode": "3", "kind": "oscillating", "f_natural_hz": 60.0,
            **shape([0, 1, 0, 0, 0, 1])}]
    (row,) = modal_shift(ref, cur)            # the second has no shape like any reference mode: unpaired
    assert (row["mode"], row["reference_mode"], row["mac"]) == (2, 3, pytest.approx(1.0))
    assert row["shift_pct"] == pytest.approx(-2.0)


class _Page(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.tables: list[dict] = []
        self.links: list[str] = []
        self.scripts = 0
        self._cell: list | None = None
        self._caption = False

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = dict(attrs)
        if tag == "table":
            self.tables.append({"caption": "", "heads": [], "rows": [], "classes": a.get("class") or ""})
        elif tag == "caption":
            self._caption = True
        elif tag == "tr" and self.tables:
            self.tables[-1]["rows"].append([])
        elif tag in ("td", "th"):
            self._cell = ["", a.get("data-value"), a.get("class")]
        elif tag == "a" and a.get("href"):
            self.links.append(a["href"] or "")
        elif tag == "script":
            self.scripts += 1

    def handle_endtag(self, tag: str) -> None:
        if tag == "caption":
            self._caption = False
        if tag in ("td", "th") and self._cell is not None:
            t = self.tables[-1]
            (t["heads"] if tag == "th" else t["rows"][-1]).append(self._cell[0] if tag == "th" else self._cell)
            self._cell = None

    def handle_data(self, data: str) -> None:
        if self._cell is not None:
            self._cell[0] += data
        elif self._caption:
            self.tables[-1]["caption"] += data

    def table(self, caption: str) -> tuple[dict, list[dict[str, list]]]:
        t = next(t for t in self.tables if t["caption"].startswith(caption))
        return t, [dict(zip(t["heads"], r, strict=True)) for r in t["rows"] if r]


@pytest.fixture(scope="module")
def campaigns(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Four synthetic campaigns run to validation: a (the oldest), b (another seed), c (c_DMF +0.03 %, within
    its interval), d (c_DMF doubled)."""
    root = tmp_path_factory.mktemp("index")
    (root / "within.toml").write_text("c_DMF = 7.502\n")
    (root / "doubled.toml").write_text("c_DMF = 15.0\n")
    for name, seed, date, params in (("a", 1, "2026-01-10", None), ("b", 2, "2026-03-02", None),
                                     ("c", 3, "2026-06-20", "within.toml"), ("d", 4, "2026-09-15", "doubled.toml")):
        args = ["synth", str(root / "raw" / name), "--seed", str(seed), "--duration", "10", "--date", date]
        assert main(args + (["--params", str(root / params)] if params else [])) == 0
    rc = main(["run", *[str(root / "raw" / n) for n in "abcd"], "--processed", str(root / "processed"),
               "--reports", str(root / "reports"), "--only", "ingest,frf,fit,modal,validate", "--fit-starts", "3",
               "--jobs", "2"])
    assert rc == 1                                       # Table 3's gains miss Table 2 on this model
    return root


@pytest.mark.slow
def test_run_over_four_campaigns_flags_exactly_the_doubled_coefficient(campaigns: Path) -> None:
    page = _Page()
    page.feed((campaigns / "reports" / "index.html").read_text())
    _, rows = page.table("One row per campaign")
    assert [r["campaign"][0] for r in rows] == ["a", "b", "c", "d"]
    assert [r["date"][0] for r in rows] == ["2026-01-10", "2026-03-02", "2026-06-20", "2026-09-15"]
    assert [r["drift flags"][0] for r in rows][:3] == ["–", "–", "–"]  # noqa: RUF001 - the en dash of no value
    flag = re.fullmatch(r"c_DMF \+(\d+\.\d) % \(z \+[\d.]+\)", rows[3]["drift flags"][0])
    assert flag is not None, rows[3]["drift flags"][0]
    assert float(flag.group(1)) == pytest.approx(100.0, abs=1.0)     # doubled, up to the campaigns' noise
    drift = list(csv.DictReader((campaigns / "reports" / "drift.csv").read_text().splitlines()))
    flagged = [(r["campaign"], r["coefficient"]) for r in drift if r["flagged"] == "True"]
    assert flagged == [("d", "c_DMF")]
    by = {(r["campaign"], r["coefficient"]): r for r in drift}
    assert float(by[("d", "c_DMF")]["change_pct"]) == pytest.approx(100.0, abs=2.0)
    assert abs(float(by[("c", "c_DMF")]["z"])) < 3.0         # the change within the interval is not flagged
    t, shown = page.table("Each coefficient against the reference")
    assert shown[0]["coefficient"][0] == "c_DMF"          # flagged first, highlighted
    assert shown[0]["campaign"][0] == "d"
    assert "sortable" in t["classes"]
    assert page.scripts == 1
    doc = json.loads((campaigns / "reports" / "index.json").read_text())
    assert doc["reference"] == "a"
    assert [c["campaign"] for c in doc["campaigns"]] == ["a", "b", "c", "d"]


@pytest.mark.slow
def test_index_command_links_reports_and_exits_4_on_drift(campaigns: Path, tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    (campaigns / "reports" / "a").mkdir(parents=True, exist_ok=True)
    (campaigns / "reports" / "a" / "index.html").write_text("<html></html>")
    out = tmp_path / "idx"
    args = ["index", str(campaigns / "processed"), "--reports", str(campaigns / "reports"), "--out", str(out)]
    assert main(args) == 4
    assert "drift: d: c_DMF changed by z = +" in capsys.readouterr().err
    page = _Page()
    page.feed((out / "index.html").read_text())
    assert any(href.endswith("a/index.html") for href in page.links)
    # against b as the reference, a's and d's c_DMF differ by the same doubling
    assert main([*args, "--reference", "b"]) == 4
    drift = list(csv.DictReader((out / "drift.csv").read_text().splitlines()))
    assert {(r["campaign"], r["coefficient"]) for r in drift if r["flagged"] == "True"} == {("d", "c_DMF")}
    # nothing beyond a lax threshold: exit 0
    assert main([*args, "--drift-threshold", "1000"]) == 0
    for bad, says in ((["--reference", "zz"], "--reference: expected one of the campaigns a, b, c, d"),
                      (["--drift-threshold", "0"], "--drift-threshold"), ):
        capsys.readouterr()
        assert main([*args, *bad]) == 2
        err = capsys.readouterr().err
        assert says in err
        assert "Traceback" not in err
    assert main(["index", str(tmp_path / "nothere")]) == 2
    assert "no such folder" in capsys.readouterr().err
    # the index says which reference and why, and that it replaces an index of other campaigns
    assert main(["index", str(campaigns / "processed" / "b"), str(campaigns / "processed" / "c"),
                 "--reports", str(campaigns / "reports"), "--out", str(out)]) == 0
    text = capsys.readouterr()
    assert "reference b: the oldest dated campaign (2026-03-02)" in text.out
    assert "index: replaced the index of a, d in " in text.err


def test_the_manifest_date_must_be_an_iso_string(tmp_path: Path) -> None:
    import datetime as dt

    from pipeline.errors import BenchcalError
    from pipeline.io.schema import check_manifest

    doc = {"format": "benchcal-campaign", "version": 1, "campaign": {"name": "x", "date": "2026-12-16"}}
    check_manifest(doc, tmp_path / "campaign.toml")
    for bad, says in ((dt.date(2026, 12, 16), "as a string"), ("16/12/2026", "ISO 8601")):
        doc["campaign"]["date"] = bad
        with pytest.raises(BenchcalError, match=rf"campaign\.toml.*campaign\.date.*{says}"):
            check_manifest(doc, tmp_path / "campaign.toml")
    from pipeline.stages.synth import synth_campaign

    with pytest.raises(BenchcalError, match="--date: expected an ISO 8601 date"):
        synth_campaign(tmp_path / "raw" / "x", date="yesterday")


def _summary(name: str, date: str | None) -> CampaignSummary:
    return CampaignSummary(name=name, date=date, folder=Path(name), report=None, tests=1, pairs=[], gains=None,
                           recommended={}, passed=None, failed=[], margins={}, identified=None)


def test_the_reference_is_the_oldest_dated_campaign_not_one_dated_after_today() -> None:
    s = [_summary("b", "2026-03-02"), _summary("z", None), _summary("a", "2027-01-10"), _summary("c", "2026-06-20")]
    ref, why = choose_reference(s, None, "2026-12-21")
    assert ref.name == "b"
    assert why == "the oldest dated campaign (2026-03-02); a dated after today (2026-12-21), not taken"
    ref, why = choose_reference(s, "c", "2026-12-21")
    assert (ref.name, why) == ("c", "named by --reference")
    ref, why = choose_reference([_summary("y", None), _summary("x", None)], None, "2026-12-21")
    assert (ref.name, why) == ("x", "no campaign dated by today: the first by name")
    ref, why = choose_reference([_summary("g", "2030-01-01"), _summary("f", None)], None, "2026-12-21")
    assert (ref.name, why) == ("f", "no campaign dated by today: the first by name; g dated after today "
                                    "(2026-12-21), not taken")
    assert [x.name for x in ordered(s)] == ["b", "c", "a", "z"]


def test_a_log_start_time_is_the_files_own_and_only_a_wall_clock_counts(thirdparty: Path, tmp_path: Path) -> None:
    """MCAP: the statistics' first log time (rosbag2 records wall-clock time); MDF4: the header's start; a clock
    that counts from power-up (synth's default) or a format that records none gives no date."""
    import datetime as dt

    from pipeline.io.logs import log_start_time
    from pipeline.stages.synth import synth_campaign

    def utc(path: Path) -> str | None:
        t = log_start_time(path)
        return None if t is None else dt.datetime.fromtimestamp(t, dt.UTC).isoformat(timespec="milliseconds")

    # the rosbag2 talker's first /rosout message, and the INCA-style MDF4's HD block (checked with mcap/asammdf)
    assert utc(thirdparty / "mcap" / "talker.mcap") == "2020-04-02T22:23:55.112+00:00"
    from asammdf import MDF

    with MDF(str(thirdparty / "mdf" / "ASAP2_Demo_V171.mf4")) as m:
        header = m.header.start_time.astimezone(dt.UTC).isoformat(timespec="milliseconds")
    assert utc(thirdparty / "mdf" / "ASAP2_Demo_V171.mf4") == header
    synth_campaign(tmp_path / "raw" / "p", duration=4.0, fmt="mcap")
    assert utc(tmp_path / "raw" / "p" / "ol_chirp.mcap") is None                  # log times from 0
    synth_campaign(tmp_path / "raw" / "c", duration=4.0, fmt="csv")
    assert utc(tmp_path / "raw" / "c" / "ol_chirp.csv") is None                   # CSV records no start
    (tmp_path / "junk.mcap").write_bytes(b"\x89MCAP0\r\n" + b"\0" * 40)
    assert log_start_time(tmp_path / "junk.mcap") is None                          # its test fails on its own


@pytest.mark.slow
def test_an_undated_campaign_is_dated_by_its_logs_and_the_index_says_so(tmp_path: Path,
                                                                         capsys: pytest.CaptureFixture[str]) -> None:
    from pipeline.cli import main
    from pipeline.io.campaign import CampaignStore
    from pipeline.stages.index import summarise

    raw, processed = tmp_path / "raw", tmp_path / "processed"
    assert main(["synth", str(raw / "late"), "--duration", "4", "--date", "2026-12-05"]) == 0
    assert main(["synth", str(raw / "early"), "--duration", "4", "--start-time", "2026-11-30T08:00:00Z"]) == 0
    assert main(["synth", str(raw / "both"), "--duration", "4", "--date", "2026-12-10",
                 "--start-time", "2026-11-01T08:00:00"]) == 0
    assert main(["synth", str(raw / "bad"), "--start-time", "soon"]) == 2
    assert "--start-time: expected an ISO 8601 time" in capsys.readouterr().err
    for name in ("late", "early", "both"):
        assert main(["ingest", str(raw / name), "--processed", str(processed)]) == 0
    store = CampaignStore.of_processed(processed / "early", tmp_path / "reports")
    assert store.logger_info()["log_start_utc"] == "2026-11-30T08:00:00Z"
    s = {n: summarise(CampaignStore.of_processed(processed / n, tmp_path / "reports"))
         for n in ("late", "early", "both")}
    assert (s["early"].date, s["early"].date_source) == ("2026-11-30", "logs")
    assert (s["both"].date, s["both"].date_source) == ("2026-12-10", "manifest")    # the manifest's date wins
    ref, why = choose_reference(list(s.values()), None, "2026-12-21")
    assert (ref.name, why) == ("early", "the oldest dated campaign (2026-11-30 from its logs' start time)")
    capsys.readouterr()
    assert main(["index", str(processed), "--out", str(tmp_path / "idx")]) == 0
    rows = {r["campaign"]: r for r in json.loads((tmp_path / "idx" / "index.json").read_text())["campaigns"]}
    assert (rows["early"]["date"], rows["early"]["dated_by"]) == ("2026-11-30", "logs' start")
    assert rows["both"]["dated_by"] == "manifest"


def test_a_start_time_past_any_date_is_not_a_date(tmp_path: Path) -> None:
    """An MDF4 header whose start is 2^64 - 1 ns (year 2554) or 0 gives no date, and nothing raises; 2017 does."""
    import struct

    from pipeline.io.logs import log_start_time

    for start in (2**64 - 1, 0, 1_500_000_000 * 10**9):
        block = b"##HD" + b"\0" * 4 + struct.pack("<QQ", 104, 6) + b"\0" * 48 + struct.pack("<Q", start)
        f = tmp_path / f"h{start}.mf4"
        f.write_bytes(b"MDF     4.10    " + b"\0" * 48 + block + b"\0" * 64)
        got = log_start_time(f)
        assert got == (1_500_000_000.0 if start == 1_500_000_000 * 10**9 else None), start
