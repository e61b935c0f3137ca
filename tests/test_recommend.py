"""The recommendation (pipeline/validate/recommend.py) by hand: one stored answer per campaign, from which the
closing lines, the report, gains.csv and the index render."""

from __future__ import annotations

import pytest

from pipeline.cli.closing import gains_lines, verdict_lines
from pipeline.validate.recommend import comparison_rows, cost_text, gain_rows, plant_of, recommendation

NAMES = ["G6_RST_peak_max", "G6_RST_bandwidth_hz_min"]
LIMITS = {"G6_RST_peak_max": 1.3, "G6_RST_bandwidth_hz_min": 2.0}


def _metrics(peak: float, bw: float, overshoot: float) -> dict[str, float]:
    return {"G6_RST_peak": peak, "G6_RST_bandwidth_hz": bw, "step_overshoot_pct": overshoot,
            "step_rise_time_s": 0.2, "step_settling_time_s": float("inf")}


TUNING = {
    "mode": "robust", "max_sets": 1, "pairs": ["5:5", "1:3"], "plant": "model/identified.toml", "gain_digits": 4,
    "requirements": LIMITS, "requirement_names": NAMES,
    "sets": [{"set": 1, "kp": 0.9729, "ki": 57.97, "kd": 1.167, "tf": 3.162, "pairs": ["5:5", "1:3"]}],
    "assignment": {"5:5": 1, "1:3": 1},
    "gains": {p: {"kp": 0.9729, "ki": 57.97, "kd": 1.167, "tf": 3.162} for p in ("5:5", "1:3")},
    "metrics": {"5:5": _metrics(1.17, 2.2, 21.0), "1:3": _metrics(1.2, 1.2, 3.0)},
    "worst_margin": {"5:5": 0.1, "1:3": -0.4},
    "margins_rel": {"5:5": {"G6_RST_peak_max": 0.1, "G6_RST_bandwidth_hz_min": 0.1},
                    "1:3": {"G6_RST_peak_max": 0.0769, "G6_RST_bandwidth_hz_min": -0.4}},
    "per_pair": [{"pair": "5:5", "feasible": True, "best_worst_margin": 0.1, "unreachable": {}},
                 {"pair": "1:3", "feasible": False, "best_worst_margin": -0.35,
                  "unreachable": {"G6_RST_bandwidth_hz_min": -0.35}}],
    "current": {"5:5": {"gains": {"kp": 1.5, "ki": 75.0, "kd": 0.75, "tf": 100.0},
                        "metrics": _metrics(1.43, 2.4, 24.8)}},
    "uncertainty": {"pairs": {"5:5": {"p_pass": 0.97, "worst_margin_sigma": 0.01}}},
}
VALIDATION = {"params_source": "model/identified.toml", "requirements": [
    {"gears": "5:5", "metric": "G6_RST_peak", "kind": "max", "limit": 1.3, "measured": 1.32, "model": 1.43,
     "source": "measured", "passed": False, "gains": {"kp": 1.5, "ki": 75.0, "kd": 0.75, "tf": 100.0}},
    {"gears": "5:5", "metric": "G6_RST_bandwidth_hz", "kind": "min", "limit": 2.0, "measured": None, "model": 2.4,
     "source": "model", "passed": True, "gains": {"kp": 1.5, "ki": 75.0, "kd": 0.75, "tf": 100.0}}]}
HIL = {"maneuvers": ["tip-in"], "rows": [
    {"pair": "5:5", "gains": "current", "maneuver": "tip-in", "speed_error_rms": 4.0},
    {"pair": "5:5", "gains": "recommended", "maneuver": "tip-in", "speed_error_rms": 5.0}]}


def test_the_recommendation_by_hand() -> None:
    rec = recommendation(TUNING, VALIDATION, HIL)
    assert rec["plant"]["kind"] == "identified"
    assert "mode robust over 5:5, 1:3 with 1 gain set(s)" in rec["differs"]
    five, one = rec["pairs"]
    # the drive's gains: the validation's values (measured where it could), the relative margins by hand
    cur = five["current"]
    assert cur["checked_by"] == "validation"
    assert [(q["value"], q["source"]) for q in cur["requirements"]] == [(1.32, "measured"), (2.4, "model")]
    assert cur["requirements"][0]["margin_rel"] == pytest.approx((1.3 - 1.32) / 1.3)
    assert cur["requirements"][0]["model_margin_rel"] == pytest.approx((1.3 - 1.43) / 1.3)
    assert cur["requirements"][1]["margin_rel"] == pytest.approx((2.4 - 2.0) / 2.0)
    assert (cur["passed"], cur["binding"]) == (False, "G6_RST_peak_max")
    # the recommended: its gains, P(pass), and what it changes (a settling never reached is None)
    r = five["recommended"]
    assert (r["set"], r["gains"]["kp"], r["p_pass"], r["passed"]) == (1, 0.9729, 0.97, True)
    step = five["costs"]["step"]
    assert (step["step_overshoot_pct"]["current"], step["step_overshoot_pct"]["recommended"]) == (24.8, 21.0)
    assert step["step_settling_time_s"]["recommended"] is None
    assert five["costs"]["hil_speed_error_rms"]["tip-in"]["change_rel"] == pytest.approx(0.25)
    assert "step overshoot 24.8 % -> 21 %" in cost_text(five["costs"])
    assert "settling time not reached -> not reached" in cost_text(five["costs"])
    assert "HiL tip-in speed-error RMS +25.0 %" in cost_text(five["costs"])
    # a pair its set fails: no set, no gains, its binding requirement and the best it reaches alone
    q = one["recommended"]
    assert (q["set"], q["gains"], q["binding"], q["best_alone"]) == (None, None, "G6_RST_bandwidth_hz_min", -0.35)
    assert q["why"] == "no gain set of the grid meets every requirement"
    assert one["current"] is None


def test_every_rendering_takes_the_same_numbers() -> None:
    rec = recommendation(TUNING, VALIDATION, HIL)
    rows = gain_rows(rec)
    assert [(r["pair"], r["set"], r["kp"]) for r in rows] == [("5:5", 1, 0.9729), ("1:3", None, None)]
    assert rows[0]["margin_G6_RST_peak_max"] == pytest.approx((1.3 - 1.17) / 1.3)
    assert rows[0]["p_pass"] == 0.97
    assert "p_pass" not in rows[1]
    both = comparison_rows(rec)                        # like for like on the model, the drive's row too
    assert [r["gains"] for r in both] == ["current", "recommended"]
    assert both[0]["margin_G6_RST_peak_max"] == pytest.approx((1.3 - 1.43) / 1.3)
    assert both[0]["passed"] is False
    lines = gains_lines(rec, "processed/c/gains.csv")
    assert lines[0] == ("5:5 set on the drive: Kp 0.9729 N m/(rad/s), Ki 57.97 N m/rad, Kd 1.167 N m/(rad/s^2), "
                        "tF 3.162 s (every requirement met, worst margin +0.1, P(pass) 0.97)")
    assert lines[1].startswith("5:5 what it changes: step overshoot 24.8 % -> 21 %")
    assert lines[2] == ("1:3 no gain set of the grid meets every requirement: G6_RST_bandwidth_hz_min binds "
                        "(best margin -0.35); nothing to set")
    assert lines[3] == "gains table: processed/c/gains.csv (units in gains.json beside it; computed on " \
                       "model/identified.toml)"
    assert verdict_lines(rec) == ["5:5 with the drive's gains: G6_RST_peak 1.32 > limit 1.3 (measured)"]


def test_without_a_validation_the_drive_s_verdict_is_the_model_s_and_without_a_calibration_there_are_no_gains(
) -> None:
    rec = recommendation(TUNING)
    assert rec["pairs"][0]["current"]["checked_by"] == "model"
    assert rec["pairs"][0]["current"]["requirements"][0]["value"] == 1.43
    assert rec["pairs"][0]["costs"]["hil_speed_error_rms"] == {}
    nothing = recommendation(None, VALIDATION)
    assert nothing["calibrated"] is False
    assert gain_rows(nothing) == []
    assert gains_lines(nothing, "x") == []
    assert [p["pair"] for p in nothing["pairs"]] == ["5:5"]
    assert plant_of("Table 1")["kind"] == "table1"
    assert plant_of("bench.toml")["kind"] == "bench"


def test_a_calibration_from_before_rounding_still_renders() -> None:
    """A campaign calibrated by an older benchcal (no plant, no gain digits in tuning.json) gets a
    recommendation on the fly that says so, and the report's summary renders it."""
    from pipeline.model.params import TABLE1
    from pipeline.report.document import Paragraph, Section
    from pipeline.report.sections import CampaignResults, _summary

    old = {k: v for k, v in TUNING.items() if k not in ("plant", "gain_digits")}
    rec = recommendation(old, VALIDATION)
    assert rec["gain_digits"] is None
    assert rec["plant"]["source"] == "model/identified.toml"          # the validation's model
    r = CampaignResults(label="c", entries=[], logger={}, prior=TABLE1, validation={**VALIDATION, "failed": {},
                                                                                    "findings": []},
                        tuning=old, recommendation=rec)
    text = " ".join(b.text for b in _summary(r, Section("summary", "Summary")).blocks if isinstance(b, Paragraph))
    assert "it predates rounding to the drive's resolution" in text
