"""The calibration as a whole, and the paper's quantitative statements against the model.

The calibration as a whole: the brute-force tuning, the time-domain check of every chosen gain set, and the document
``tuning.json`` holds; and the paper's quantitative statements against the model.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from pipeline.model.frf import closed_loop_frf, log_grid, make_plant
from pipeline.model.params import BenchParameters, Gains, GearPair
from pipeline.model.requirements import METRICS, Requirements, requirement_metrics
from pipeline.tune.grid import (
    GAIN_DIGITS,
    GAIN_NAMES,
    Axis,
    Evaluator,
    Progress,
    TuneResult,
    all_margins,
    evaluate_pairs,
    tune,
)
from pipeline.tune.stepresp import time_metrics
from pipeline.tune.timecheck import TimeCheck, delayed_step_check
from pipeline.tune.uncertainty import ParameterUncertainty, margin_sigma, monte_carlo, worst_case_evaluator


@dataclass(frozen=True, eq=False)
class Calibration:
    """A tuning result, the time-domain check of each chosen set, and the document that describes both."""

    result: TuneResult
    checks: dict[str, TimeCheck]
    doc: dict[str, Any]


@dataclass(frozen=True)
class UncertaintySettings:
    """How the damping's uncertainty enters the calibration.

    Attributes
    ----------
    model : ParameterUncertainty
        The fit's distribution of the identifiable parameters.
    draws : int
        Monte Carlo draws for the probability of passing, per gear pair.
    worst_case : bool
        Tune for the first-order worst margin over the 95 % ellipsoid instead of the point estimate, and
        verify the result on ``verify_draws`` draws from inside it.
    verify_draws : int
    seed : int
    """

    model: ParameterUncertainty
    draws: int = 400
    worst_case: bool = False
    verify_draws: int = 1000
    seed: int = 0


def check_pair(label: str, pairs: list[GearPair]) -> GearPair:
    """The gear pair a gain set's time-domain check runs on.

    ``label`` is a pair ("5:5") or a set ("set 2", whose first pair is given first in ``pairs``); for a set,
    5th/5th (the paper's case) when among ``pairs``, else the first.

    Parameters
    ----------
    label : str
        A pair or a set label.
    pairs : list of GearPair
        The calibration's pairs.

    Returns
    -------
    GearPair
    """
    if ":" in label:
        return GearPair.parse(label)
    return GearPair(5, 5) if GearPair(5, 5) in pairs else pairs[0]


def _gains_doc(g: np.ndarray) -> dict[str, float]:
    return dict(zip(GAIN_NAMES, map(float, g), strict=True))


def _uncertainty_doc(params: BenchParameters, res: TuneResult, u: UncertaintySettings) -> dict[str, Any]:
    """Per pair at its set: each margin's linearised sigma and Monte Carlo sigma, and P(every requirement met)."""
    names = res.requirements.names()
    offsets = u.model.offsets(u.draws, seed=u.seed)
    out: dict[str, Any] = {"parameters": list(u.model.names), "draws": u.draws,
                           "method": "linearised: central differences of +-1 sigma along the Cholesky factor of "
                                     "the log-parameter covariance; Monte Carlo: draws from that normal", "pairs": {}}
    for label, g in res.gains.items():
        gp = GearPair.parse(label)
        sig = margin_sigma(params, u.model, gp, g[None, :], res.requirements)[:, 0]
        mc = monte_carlo(params, u.model, gp, g[None, :], res.requirements, offsets)[:, :, 0]
        ok = np.all(np.nan_to_num(mc, nan=-1.0) >= 0.0, axis=1)
        out["pairs"][label] = {
            "p_pass": float(ok.mean()),
            "margin_sigma": dict(zip(names, map(float, sig), strict=True)),
            "margin_sigma_mc": dict(zip(names, map(float, np.nanstd(mc, axis=0)), strict=True)),
            "worst_margin_sigma": float(sig[int(np.nanargmin([res.margins[label][n] for n in names]))]),
        }
    return out


def _verify_worst_case(params: BenchParameters, res: TuneResult, u: UncertaintySettings) -> dict[str, float]:
    """The worst margin of each pair over ``verify_draws`` draws from inside the 95 % ellipsoid."""
    offsets = u.model.offsets(u.verify_draws, seed=u.seed + 1, region=0.95)
    return {label: float(np.nanmin(monte_carlo(params, u.model, GearPair.parse(label), g[None, :],
                                               res.requirements, offsets)))
            for label, g in res.gains.items()}


def calibrate(params: BenchParameters, pairs: list[GearPair], *, mode: str, requirements: Requirements,
              grid: dict[str, Axis] | None = None, evaluator: Evaluator | None = None, max_sets: int | None = None,
              widen: int = 0, uncertainty: UncertaintySettings | None = None,
              current: dict[str, Gains] | None = None, digits: int = GAIN_DIGITS,
              progress: Progress | None = None) -> Calibration:
    """Tune (:func:`~pipeline.tune.grid.tune`), check every chosen set in the time domain (Fig. 24), and report.

    With ``uncertainty``, every pair's margins get their spread and probability of passing; with its
    ``worst_case``, the tuning maximises m - k sigma_m (k for the 95 % ellipsoid), and the chosen sets are
    checked on draws from inside the ellipsoid: where one still fails, k grows by a quarter (twice at most).
    ``current``: the gains the drive runs with, by pair label, to compare with.

    Parameters
    ----------
    params : BenchParameters
        The model calibrated on.
    pairs : list of GearPair
        The gear pairs.
    mode : {"single", "robust", "scheduled"}
        See :func:`pipeline.tune.grid.tune`.
    requirements : Requirements
        Table 2 and any time-domain limits.
    grid : dict of Axis, optional
        The gain grid.
    evaluator : callable, optional
        Where the grid is evaluated (:func:`pipeline.runner.parallel.grid_evaluator`).
    max_sets : int, optional
        The drive's gain sets.
    widen : int
        Rounds of widening the grid.
    uncertainty : UncertaintySettings, optional
        The fit's covariance and the draws.
    current : dict of str to Gains, optional
        The drive's gains by pair.
    digits : int
        The drive's parameter resolution: the chosen gains are rounded to this many significant digits before
        their margins are evaluated (:func:`pipeline.tune.grid.round_gains`).
    progress : callable, optional
        ``(item, done, total)``.

    Returns
    -------
    Calibration
        The result and its document (``tuning.json``).
    """
    ev = evaluator or evaluate_pairs
    k = uncertainty.model.k(0.95) if uncertainty is not None and uncertainty.worst_case else 0.0
    verified: dict[str, float] = {}
    for attempt in range(3):
        use = ev if k == 0.0 or uncertainty is None else worst_case_evaluator(ev, uncertainty.model, k)
        res = tune(params, pairs, mode=mode, requirements=requirements, grid=grid, evaluator=use,
                   max_sets=max_sets, widen=widen, digits=digits, progress=progress)
        if k == 0.0 or uncertainty is None:
            break
        verified = _verify_worst_case(params, res, uncertainty)
        if all(verified[p] >= 0.0 for p in res.feasible_pairs) or attempt == 2:
            break
        k *= 1.25
    checks = {}
    for i, g in enumerate(res.sets):
        users = [GearPair.parse(p) for p, j in res.assignment.items() if j == i]
        checks[f"set {i + 1}"] = delayed_step_check(params, check_pair("set", users or pairs), Gains(*g))
    doc = _document(params, res, checks, users_of(res))
    doc["gain_digits"] = digits
    if uncertainty is not None:
        doc["uncertainty"] = _uncertainty_doc(params, res, uncertainty)
        if k:
            doc["uncertainty"]["worst_case"] = {"k_sigma": k, "draws": uncertainty.verify_draws, "region": 0.95,
                                                "worst_margin_over_draws": verified}
            bad = {p: v for p, v in verified.items() if v < 0}
            if bad:
                doc["notes"].append("over the damping's 95 % region some draws fail: " + ", ".join(
                    f"{p} (worst margin {v:+.3g} over {uncertainty.verify_draws} draws)" for p, v in bad.items()))
    if current:
        doc["current"] = {label: _current_doc(params, GearPair.parse(label), g, requirements)
                          for label, g in current.items()}
    return Calibration(res, checks, doc)


def users_of(res: TuneResult) -> list[list[str]]:
    """The pair labels each chosen set serves.

    Parameters
    ----------
    res : TuneResult
        A calibration.

    Returns
    -------
    list of list of str
        Per set, its pairs.
    """
    return [[p for p, j in res.assignment.items() if j == i] for i in range(len(res.sets))]


def _current_doc(params: BenchParameters, gp: GearPair, g: Gains, req: Requirements) -> dict[str, Any]:
    gains = np.array([[g.kp, g.ki, g.kd, g.tf]])
    m = all_margins(params, gp, gains, req)[:, 0]
    vals = requirement_metrics(make_plant(params, gp), gains)
    vals.update(time_metrics(params, gp, gains))
    margins = dict(zip(req.names(), map(float, m), strict=True))
    return {"gains": _gains_doc(gains[0]), "metrics": {k: float(v[0]) for k, v in vals.items()},
            "margins_rel": margins, "worst_margin": float(np.nanmin(m)), "passed": bool(np.nanmin(m) >= 0.0)}


def _document(params: BenchParameters, res: TuneResult, checks: dict[str, TimeCheck], users: list[list[str]]
              ) -> dict[str, Any]:
    req = res.requirements
    return {
        "mode": res.mode, "max_sets": res.max_sets, "pairs": [str(p) for p in res.pairs], "feasible": res.feasible,
        "binding": res.binding, "notes": res.notes, "edges": res.edges,
        "sets": [{"set": i + 1, **_gains_doc(g), "pairs": users[i]} for i, g in enumerate(res.sets)],
        "assignment": {p: i + 1 for p, i in res.assignment.items()},
        "gains": {p: _gains_doc(g) for p, g in res.gains.items()},
        "metrics": res.metrics, "margins_rel": res.margins, "worst_margin": res.worst_margin,
        "per_pair": [{"pair": label, "feasible": b.feasible, "best_worst_margin": b.worst_margin,
                      "best_gains": _gains_doc(b.gains), "binding": b.binding, "unreachable": b.unreachable}
                     for label, b in res.best.items()],
        "feasible_pairs": res.feasible_pairs,
        "cover": {"size": res.cover_size, "method": res.cover_method},
        "requirements": asdict(req), "requirement_names": req.names(),
        "grid": {k: asdict(a) for k, a in res.grid.items()}, "evaluations": res.n_evaluated,
        "time_domain_check": {k: {"gears": str(check_pair("set", [GearPair.parse(p) for p in users[i]] or res.pairs)),
                                  **c.as_dict()} for i, (k, c) in enumerate(checks.items())},
    }


def comparison_curves(params: BenchParameters, doc: dict[str, Any], points: int = 800) -> dict[str, np.ndarray]:
    """The closed-loop FRFs with the current and the recommended gains, per pair the drive ran (the report's overlay).

    Arrays ``<pair>/freq`` [Hz] and ``<pair>/<current|recommended>/<G4_RST|G6_RST|G4_DR|G6_DR>`` (complex) on a
    log grid of 0.1-100 Hz, and ``.../step_t`` [s], ``.../step_w6`` [rad/s]: theta6' in the Fig. 24 scenario (a
    10 rad/s reference step at 1 s from 20 rad/s, then a 20 N m T1 step at 3 s).

    Parameters
    ----------
    params : BenchParameters
        The model.
    doc : dict
        ``tuning.json`` with its ``current`` gains.
    points : int
        Frequencies on the grid.

    Returns
    -------
    dict of str to ndarray
    """
    out: dict[str, np.ndarray] = {}
    f = log_grid(0.1, 100.0, points)
    for label, cur in doc.get("current", {}).items():
        if label not in doc["gains"]:
            continue
        gears = GearPair.parse(label)
        out[f"{label}/freq"] = f
        for which, g in (("current", cur["gains"]), ("recommended", doc["gains"][label])):
            gains = Gains(**{k: g[k] for k in GAIN_NAMES})
            for response in ("rst", "dr"):
                frf = closed_loop_frf(params, gears, gains, f, response)
                for i, name in enumerate(frf.outputs):
                    out[f"{label}/{which}/{name}"] = frf.H[i, 0, :]
            # the Fig. 24 scenario: a reference step, then a T1 step 2 s later
            tc = delayed_step_check(params, gears, gains, fs=500.0)
            out[f"{label}/{which}/step_t"] = tc.t
            out[f"{label}/{which}/step_w6"] = tc.omega6
    return out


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

    Parameters
    ----------
    params : BenchParameters
        The model.
    modal_rows : list of dict
        The default sweeps' modal table.
    check : TimeCheck
        The Fig. 24 check.

    Returns
    -------
    list of dict
        Per statement: quantity, the paper's value, the model's, the difference and a verdict.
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
    """The paper comparison as a Markdown page.

    Parameters
    ----------
    table : list of dict
        :func:`paper_comparison`.

    Returns
    -------
    str
        Markdown.
    """
    lines = ["# The paper's numbers against this model", "",
             "Table 1 parameters, Table 3 gains, 5th/5th; the model is Eq. (1) as written (docs/model.md), "
             "not adjusted to the paper.", "", "| quantity | paper | model | difference | verdict |",
             "|---|---|---|---|---|"]
    lines += [f"| {r['quantity']} | {r['paper']} | {r['model']:.4g} | {r['difference']} | {r['verdict']} |"
              for r in table]
    return "\n".join(lines) + "\n"
