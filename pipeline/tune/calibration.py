"""The calibration as a whole, and the paper's quantitative statements against the model.

The calibration as a whole: the brute-force tuning, the time-domain check of every chosen gain set, and the document
``tuning.json`` holds; and the paper's quantitative statements against the model.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from pipeline.model.frf import make_plant
from pipeline.model.params import BenchParameters, Gains, GearPair
from pipeline.model.requirements import METRICS, Requirements, requirement_metrics
from pipeline.tune.grid import GAIN_NAMES, Axis, Evaluator, TuneResult, tune
from pipeline.tune.timecheck import TimeCheck, delayed_step_check


@dataclass(frozen=True, eq=False)
class Calibration:
    """A tuning result, its time-domain checks by label, and the document that describes both."""

    result: TuneResult
    checks: dict[str, TimeCheck]
    doc: dict[str, Any]


def check_pair(label: str, pairs: list[GearPair]) -> GearPair:
    """The gear pair a gain set's time-domain check runs on.

    The gear pair a gain set's time-domain check runs on: its own, or for the robust set 5th/5th (the paper's case)
    when among the pairs, else the first pair.
    """
    if label != "robust":
        return GearPair.parse(label)
    return GearPair(5, 5) if GearPair(5, 5) in pairs else pairs[0]


def calibrate(params: BenchParameters, pairs: list[GearPair], *, mode: str, requirements: Requirements,
              grid: dict[str, Axis] | None = None, evaluator: Evaluator | None = None) -> Calibration:
    """Tune (:func:`~pipeline.tune.grid.tune`) and check every chosen gain set in the time domain (Fig. 24)."""
    res = tune(params, pairs, mode=mode, requirements=requirements, grid=grid, evaluator=evaluator)
    checks = {label: delayed_step_check(params, check_pair(label, pairs), Gains(*g)) for label, g in res.gains.items()}
    doc = {"mode": mode, "pairs": [str(p) for p in pairs], "feasible": res.feasible, "binding": res.binding,
           "notes": res.notes,
           "gains": {k: dict(zip(GAIN_NAMES, map(float, v), strict=True)) for k, v in res.gains.items()},
           "metrics": res.metrics, "margins_rel": res.margins, "worst_margin": res.worst_margin,
           "requirements": asdict(requirements), "grid": {k: asdict(a) for k, a in res.grid.items()},
           "evaluations": res.n_evaluated,
           "time_domain_check": {k: {"gears": str(check_pair(k, pairs)), **c.as_dict()} for k, c in checks.items()}}
    return Calibration(res, checks, doc)


#: Quantitative statements of the paper and where they come from.
PAPER: list[dict[str, Any]] = [
    {"quantity": "G6_RST peak with Table 3 gains (5th/5th)", "paper": "<= 1.3 (Table 2, met by Table 3)",
     "key": "G6_RST_peak", "limit": 1.3},
    {"quantity": "G4_RST peak with Table 3 gains", "paper": "<= 1.5 (Table 2, met by Table 3)", "key": "G4_RST_peak",
     "limit": 1.5},
    {"quantity": "G6_RST -3 dB bandwidth [Hz]", "paper": ">= 2 (Table 2, met by Table 3)",
     "key": "G6_RST_bandwidth_hz", "limit": 2.0},
    {"quantity": "G6_DR half-power band width [Hz]", "paper": "<= 4 (Table 2, met by Table 3)",
     "key": "G6_DR_band_width_hz", "limit": 4.0},
    {"quantity": "G6_DR peak [(rad/s)/(N m)]", "paper": "<= 0.25 (Table 2, met by Table 3)", "key": "G6_DR_peak",
     "limit": 0.25},
    {"quantity": "reference step: overshoot of theta6' [%]", "paper": 5.6, "key": "step.overshoot_pct"},
    {"quantity": "reference step: rise time of theta6' [s]", "paper": 0.2, "key": "step.rise_time"},
    {"quantity": "reference step: settling time of theta6' [s]", "paper": 0.4, "key": "step.settling_time"},
    {"quantity": "T1 step: deviation of theta6' [% of the speed; here a 20 N m step at 30 rad/s, the paper gives "
                 "neither]", "paper": 16.0, "key": "dist.peak_deviation_pct"},
    {"quantity": "T1 step: rejected after [s]", "paper": 1.0, "key": "dist.recovery_time"},
    {"quantity": "brake-disk mode (closed loop, 5th/5th) [Hz]", "paper": "~60", "key": "mode.brake"},
    {"quantity": "first (low) closed-loop resonance [Hz]", "paper": "~2", "key": "mode.low"},
]


def _verdict(item: dict[str, Any], v: float) -> tuple[str, str]:
    p = item["paper"]
    if isinstance(p, float | int):
        return f"{v - p:+.3g}", "agrees" if abs(v - p) <= 0.15 * abs(p) else "DISAGREES"
    if "limit" in item:
        ok = v <= item["limit"] if "<=" in str(p) else v >= item["limit"]
        return f"{v - item['limit']:+.3g} vs the limit", "agrees" if ok else "DISAGREES: the model misses the limit"
    ref = float(str(p).strip("~"))
    return f"{v - ref:+.3g}", "agrees" if abs(v - ref) <= 0.25 * ref else "DISAGREES"


def paper_comparison(params: BenchParameters, modal_rows: list[dict[str, Any]], check: TimeCheck
                     ) -> list[dict[str, Any]]:
    """Every quantitative statement of the paper beside the model's value (Table 3 gains, 5th/5th).

    ``modal_rows`` is the modal table of the default sweeps, ``check`` the Fig. 24 time-domain check.
    """
    gains = Gains()
    m = requirement_metrics(make_plant(params, GearPair(5, 5)), np.array([[gains.kp, gains.ki, gains.kd, gains.tf]]))
    cl = [r for r in modal_rows
          if r["loop"] == "closed" and r["g1"] == "5" and r["g2"] == "5" and r["kind"] == "oscillating"]
    values = {k: float(m[k][0]) for k in METRICS}
    values.update({"step." + k: v for k, v in check.as_dict()["w6"].items()})
    values.update({"dist." + k: v for k, v in check.as_dict()["w6_disturbance"].items()})
    values["mode.low"] = cl[0]["f_damped_hz"]
    values["mode.brake"] = min(cl, key=lambda r: abs(r["f_damped_hz"] - 60.0))["f_damped_hz"]
    table = []
    for item in PAPER:
        v = values[item["key"]]
        diff, agree = _verdict(item, v)
        table.append({"quantity": item["quantity"], "paper": str(item["paper"]), "model": v, "difference": diff,
                      "verdict": agree})
    return table


def comparison_markdown(table: list[dict[str, Any]]) -> str:
    """The paper comparison as a Markdown page."""
    lines = ["# The paper's numbers against this model", "",
             "Table 1 parameters, Table 3 gains, 5th/5th; the model is Eq. (1) as written (docs/model.md), "
             "not adjusted to the paper.", "", "| quantity | paper | model | difference | verdict |",
             "|---|---|---|---|---|"]
    lines += [f"| {r['quantity']} | {r['paper']} | {r['model']:.4g} | {r['difference']} | {r['verdict']} |"
              for r in table]
    return "\n".join(lines) + "\n"
