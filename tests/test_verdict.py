"""The verdict, derived once (pipeline/validate/verdict.py), stored by its stage, read by the CLI, report and index."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pipeline.cli.closing import verdict_lines
from pipeline.io.campaign import CampaignStore
from pipeline.model.params import TABLE1
from pipeline.report.document import Section
from pipeline.report.sections import CampaignResults, _summary
from pipeline.stages import verdict as stage
from pipeline.stages.index import summarise
from pipeline.validate.verdict import campaign_verdict, relative_margin


def _row(metric: str, gears: str, kind: str, limit: float, measured: float | None, model: float) -> dict:
    value = measured if measured is not None else model
    ok = value <= limit if kind == "max" else value >= limit
    return {"metric": metric, "gears": gears, "kind": kind, "limit": limit, "measured": measured, "model": model,
            "source": "measured" if measured is not None else "model", "passed": ok,
            "gains": {"kp": 1.0, "ki": 1.0, "kd": 0.0, "tf": 0.01}}


VALIDATION = {"passed": False, "params_source": "model/identified.toml", "failed": {}, "findings": [], "requirements": [
    _row("G6_RST_peak", "5:5", "max", 1.3, 1.43, 1.40),            # measured 10 % over: margin -0.1
    _row("G6_RST_peak", "3:4", "max", 1.3, None, 1.17),            # the model's value, 10 % under: +0.1
    _row("G6_RST_bandwidth_hz", "5:5", "min", 2.0, 3.0, 2.9),      # +0.5
]}
TUNING = {"feasible": False, "pairs": ["5:5", "3:4"], "worst_margin": {"5:5": 0.02, "3:4": -0.05}}


def test_the_verdict_by_hand() -> None:
    v = campaign_verdict(VALIDATION, TUNING)
    assert v["passed"] is False
    assert v["feasible"] is False
    assert [(f["metric"], f["gears"], f["value"], f["source"]) for f in v["failed"]] == [
        ("G6_RST_peak", "5:5", 1.43, "measured")]
    assert v["failed"][0]["margin_rel"] == pytest.approx(-0.1)
    assert v["margins"] == pytest.approx({"G6_RST_peak": -0.1, "G6_RST_bandwidth_hz": 0.5})
    assert v["failing_pairs"] == ["3:4"]
    assert v["unmet"] == ["requirements with the drive's gains: G6_RST_peak", "no calibrated gain set passes 3:4"]
    assert v["met"] is False
    assert relative_margin(_row("x", "1:1", "min", 4.0, None, 3.0)) == pytest.approx(-0.25)
    nothing = campaign_verdict(None, None)
    assert (nothing["validated"], nothing["passed"], nothing["calibrated"], nothing["feasible"]) == (
        False, None, False, None)
    assert nothing["met"] is True
    assert nothing["unmet"] == []
    met = campaign_verdict({**VALIDATION, "passed": True, "requirements": VALIDATION["requirements"][1:]},
                           {**TUNING, "feasible": True})
    assert met["met"] is True


def _store(tmp_path: Path) -> CampaignStore:
    store = CampaignStore.at(tmp_path / "raw" / "c", tmp_path / "processed", tmp_path / "reports")
    store.processed.mkdir(parents=True)
    store.logger_path.write_text(json.dumps({"campaign": {"name": "c", "date": "2026-12-01"}, "channels": {}}))
    return store


def test_the_stage_stores_the_verdict_and_every_reader_takes_the_stored_one(tmp_path: Path) -> None:
    store = _store(tmp_path)
    store.save_validation({}, VALIDATION)
    out = stage.run(store)
    assert store.load_verdict() == json.loads(json.dumps(campaign_verdict(VALIDATION, None)))
    assert out.note == "not met: requirements with the drive's gains: G6_RST_peak"
    # a verdict that says otherwise than the validation: the readers say what the verdict says
    other = {**campaign_verdict(None, TUNING), "margins": {"G4_RST_peak": 0.3}}
    store.save_verdict(other)
    assert store.verdict()["unmet"] == ["no calibrated gain set passes 3:4"]
    summary = summarise(store)
    assert (summary.passed, summary.failed, summary.margins) == (None, [], {"G4_RST_peak": 0.3})
    results = CampaignResults(label="c", entries=[], logger={}, prior=TABLE1, validation=VALIDATION,
                              verdict=store.verdict())
    text = " ".join(p.text for p in _summary(results, Section("summary", "Summary")).blocks if hasattr(p, "text"))
    assert "REQUIREMENTS FAILED" not in text                 # the stored verdict has no failed requirement
    results = CampaignResults(label="c", entries=[], logger={}, prior=TABLE1, validation=VALIDATION,
                              verdict=campaign_verdict(VALIDATION, None))
    text = " ".join(p.text for p in _summary(results, Section("summary", "Summary")).blocks if hasattr(p, "text"))
    assert "REQUIREMENTS FAILED: G6_RST_peak on 5:5 = 1.43 (measured), limit 1.3." in text


def test_without_a_stored_verdict_the_same_derivation_runs_on_what_is_stored(tmp_path: Path) -> None:
    store = _store(tmp_path)
    store.save_validation({}, VALIDATION)
    assert store.load_verdict() is None
    assert store.verdict() == json.loads(json.dumps(campaign_verdict(VALIDATION, None)))
    assert store.verdict()["unmet"] == ["requirements with the drive's gains: G6_RST_peak"]
    assert summarise(store).failed == ["G6_RST_peak"]


def test_the_closing_lines_say_the_verdict_pair_by_pair_and_survive_a_missing_value(tmp_path: Path) -> None:
    store = _store(tmp_path)
    store.save_validation({}, VALIDATION)
    assert verdict_lines(store.recommendation()) == [
        "5:5 with the drive's gains: G6_RST_peak 1.43 > limit 1.3 (measured)",
        "3:4 with the drive's gains: every requirement met"]
    odd = json.loads(json.dumps(VALIDATION))
    odd["requirements"][0].update(measured=None, model=None)   # a validation written by hand, or by another tool
    store.save_validation({}, odd)
    assert verdict_lines(store.recommendation())[0] == (
        "5:5 with the drive's gains: G6_RST_peak – > limit 1.3 (measured)")  # noqa: RUF001
