"""The calibration as a whole, and the paper's quantitative statements against the model.

The calibration as a whole: the brute-force tuning, the time-domain check of every chosen gain set, and the document
``tuning.json`` holds; and the paper's quantitative statements against the model.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from pipeline.model.drive import IDEAL, Drive
from pipeline.model.frf import closed_loop_frf, log_grid, make_plant
from pipeline.model.params import TABLE3, BenchParameters, Gains, GearPair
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


def _uncertainty_doc(params: BenchParameters, res: TuneResult, u: UncertaintySettings, drive: Drive = IDEAL
                     ) -> dict[str, Any]:
    """Per pair at its set: each margin's linearised sigma and Monte Carlo sigma, and P(every requirement met)."""
    names = res.requirements.names()
    offsets = u.model.offsets(u.draws, seed=u.seed)
    out: dict[str, Any] = {"parameters": list(u.model.names), "draws": u.draws,
                           "method": "linearised: central differences of +-1 sigma along the Cholesky factor of "
                                     "the log-parameter covariance; Monte Carlo: draws from that normal", "pairs": {}}
    for label, g in res.gains.items():
        gp = GearPair.parse(label)
        sig = margin_sigma(params, u.model, gp, g[None, :], res.requirements, drive)[:, 0]
        mc = monte_carlo(params, u.model, gp, g[None, :], res.requirements, offsets, drive)[:, :, 0]
        ok = np.all(np.nan_to_num(mc, nan=-1.0) >= 0.0, axis=1)
        out["pairs"][label] = {
            "p_pass": float(ok.mean()),
            "margin_sigma": dict(zip(names, map(float, sig), strict=True)),
            "margin_sigma_mc": dict(zip(names, map(float, np.nanstd(mc, axis=0)), strict=True)),
            "worst_margin_sigma": float(sig[int(np.nanargmin([res.margins[label][n] for n in names]))]),
        }
    return out


def _verify_worst_case(params: BenchParameters, res: TuneResult, u: UncertaintySettings, drive: Drive
                       ) -> dict[str, float]:
    """The worst margin of each pair over ``verify_draws`` draws from inside the 95 % ellipsoid."""
    offsets = u.model.offsets(u.verify_draws, seed=u.seed + 1, region=0.95)
    return {label: float(np.nanmin(monte_carlo(params, u.model, GearPair.parse(label), g[None, :],
                                               res.requirements, offsets, drive)))
            for label, g in res.gains.items()}


def calibrate(params: BenchParameters, pairs: list[GearPair], *, mode: str, requirements: Requirements,
              grid: dict[str, Axis] | None = None, evaluator: Evaluator | None = None, max_sets: int | None = None,
              widen: int = 0, uncertainty: UncertaintySettings | None = None,
              current: dict[str, Gains] | None = None, digits: int = GAIN_DIGITS,
              progress: Progress | None = None, drive: Drive = IDEAL) -> Calibration:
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
    drive : Drive
        The drive the loop closes through (:mod:`pipeline.model.drive`): the grid, the time checks and the
        current gains' verdict all use it, and the document names it.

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
                   max_sets=max_sets, widen=widen, digits=digits, progress=progress, drive=drive)
        if k == 0.0 or uncertainty is None:
            break
        verified = _verify_worst_case(params, res, uncertainty, drive)
        if all(verified[p] >= 0.0 for p in res.feasible_pairs) or attempt == 2:
            break
        k *= 1.25
    checks = {}
    for i, g in enumerate(res.sets):
        users = [GearPair.parse(p) for p, j in res.assignment.items() if j == i]
        checks[f"set {i + 1}"] = delayed_step_check(params, check_pair("set", users or pairs), Gains(*g),
                                                     drive=drive)
    doc = _document(params, res, checks, users_of(res))
    doc["gain_digits"] = digits
    doc["drive"] = drive.to_mapping()
    if uncertainty is not None:
        doc["uncertainty"] = _uncertainty_doc(params, res, uncertainty, drive)
        if k:
            doc["uncertainty"]["worst_case"] = {"k_sigma": k, "draws": uncertainty.verify_draws, "region": 0.95,
                                                "worst_margin_over_draws": verified}
            bad = {p: v for p, v in verified.items() if v < 0}
            if bad:
                doc["notes"].append("over the damping's 95 % region some draws fail: " + ", ".join(
                    f"{p} (worst margin {v:+.3g} over {uncertainty.verify_draws} draws)" for p, v in bad.items()))
    if current:
        doc["current"] = {label: _current_doc(params, GearPair.parse(label), g, requirements, drive)
                          for label, g in current.items()}
    doc["drive_lag"] = lag_sensitivity(params, res.gains, current or {}, requirements, drive)
    return Calibration(res, checks, doc)


#: The drive's torque lags [s] every verdict is also evaluated at (:func:`lag_sensitivity`).
LAG_RANGE_S: tuple[float, ...] = (0.0, 0.0005, 0.001, 0.0015, 0.002, 0.003, 0.004, 0.005)


def lag_sensitivity(params: BenchParameters, recommended: dict[str, np.ndarray], current: dict[str, Gains],
                    req: Requirements, drive: Drive = IDEAL, lags: tuple[float, ...] = LAG_RANGE_S
                    ) -> dict[str, Any]:
    """How each pair's verdict moves with the drive's torque lag over ``lags``, and where it flips.

    A pass/fail answer within a few percent of a limit is not robust to what the model leaves out: a 2 ms
    lag moves the G4_RST peak at 5:5 with Table 3 by 8 %.  The worst relative margin of the Table 2
    (frequency-domain) requirements is evaluated with the recommended and the current gains at every lag, the
    drive's other keys as configured.

    Parameters
    ----------
    params : BenchParameters
        The model.
    recommended : dict of str to (4,) ndarray
        The gains to set, by pair label.
    current : dict of str to Gains
        The drive's gains, by pair label.
    req : Requirements
        The limits (their frequency-domain part).
    drive : Drive
        The configured drive (its lag is the reference the flips are judged against).
    lags : tuple of float
        Torque lags [s].

    Returns
    -------
    dict
        ``lags_s``, ``configured_lag_s``, ``requirements`` (the ones evaluated), and per pair and gains
        (``recommended``, ``current``) the worst margins, ``at_configured`` (at the configured drive) and
        ``flips_at_s``: the lags whose verdict differs from the configured drive's (empty: none in the range).
    """
    freq_req = req.frequency_only()
    out: dict[str, Any] = {"lags_s": list(lags), "configured_lag_s": drive.torque_lag_s,
                           "requirements": "Table 2 (frequency domain)", "pairs": {}}
    for label in sorted({*recommended, *current}):
        gp = GearPair.parse(label)
        row: dict[str, Any] = {}
        for which, g in (("recommended", recommended.get(label)), ("current", current.get(label))):
            if g is None:
                continue
            gains = np.array([[g.kp, g.ki, g.kd, g.tf]]) if isinstance(g, Gains) else np.asarray(g)[None, :]
            base = float(np.nanmin(all_margins(params, gp, gains, freq_req, drive)))
            worst = [float(np.nanmin(all_margins(params, gp, gains, freq_req,
                                                 Drive.from_mapping({**drive.to_mapping(), "torque_lag_s": lag}))))
                     for lag in lags]
            flips = [lag for lag, w in zip(lags, worst, strict=True) if (w >= 0.0) != (base >= 0.0)]
            row[which] = {"worst_margin": worst, "at_configured": base, "flips_at_s": flips}
        out["pairs"][label] = row
    return out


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


def _current_doc(params: BenchParameters, gp: GearPair, g: Gains, req: Requirements, drive: Drive = IDEAL
                 ) -> dict[str, Any]:
    gains = np.array([[g.kp, g.ki, g.kd, g.tf]])
    m = all_margins(params, gp, gains, req, drive)[:, 0]
    vals = requirement_metrics(make_plant(params, gp, drive), gains)
    vals.update(time_metrics(params, gp, gains, drive=drive))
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
        "time_domain_check": {k: {"gears": str(check_pair("set", [GearPair.parse(p) for p in users[i]]
                                                    or [p for p in res.pairs if isinstance(p, GearPair)])),
                                  **c.as_dict()} for i, (k, c) in enumerate(checks.items())},
    }


def comparison_curves(params: BenchParameters, doc: dict[str, Any], points: int = 800, drive: Drive = IDEAL
                      ) -> dict[str, np.ndarray]:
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
    drive : Drive
        The drive the loop closes through.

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
                frf = closed_loop_frf(params, gears, gains, f, response, drive)
                for i, name in enumerate(frf.outputs):
                    out[f"{label}/{which}/{name}"] = frf.H[i, 0, :]
            # the Fig. 24 scenario: a reference step, then a T1 step 2 s later
            tc = delayed_step_check(params, gears, gains, fs=500.0, drive=drive)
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
    return table + fig24_readings(params)


#: Readings of the paper's Fig. 24 (Section 4: 5.6 % overshoot, 0.2 s rise, 0.4 s settling): Table 3's gains,
#: and the Kp = 7.5 that the caption of Fig. 27 prints for its other analytical response, each without and with
#: a 2 ms torque lag (a drive's current loop, :mod:`pipeline.model.drive`).
FIG24_READINGS: tuple[tuple[str, float, float], ...] = (
    ("Table 3 (Kp 1.5)", 1.5, 0.0), ("Table 3 (Kp 1.5), 2 ms torque lag", 1.5, 0.002),
    ("Kp 7.5 (Fig. 27's caption)", 7.5, 0.0), ("Kp 7.5, 2 ms torque lag", 7.5, 0.002),
)


def fig24_readings(params: BenchParameters) -> list[dict[str, Any]]:
    """The Fig. 24 numbers under each reading of :data:`FIG24_READINGS`, beside the paper's, with their definitions.

    Parameters
    ----------
    params : BenchParameters
        The model.

    Returns
    -------
    list of dict
        Rows of the comparison table (quantity, paper, model, difference, verdict).
    """
    from pipeline.model.timeresp import step_metrics, step_response

    rows = []
    for label, kp, lag in FIG24_READINGS:
        r = step_response(params, GearPair(5, 5), Gains(kp, TABLE3.ki, TABLE3.kd, TABLE3.tf),
                          Drive(torque_lag_s=lag))
        m10, m0 = step_metrics(r), step_metrics(r, rise="0-100")
        for what, paper, v in (("overshoot [%]", 5.6, m10["overshoot_pct"]),
                               ("rise time 10-90 % [s]", 0.2, m10["rise_time_s"]),
                               ("rise time 0-100 % (first reaching the final value) [s]", 0.2, m0["rise_time_s"]),
                               ("settling time, 2 % band [s]", 0.4, m10["settling_time_s"])):
            diff, agree = _verdict({"paper": paper}, v)
            rows.append({"quantity": f"Fig. 24 reading, {label}: {what}", "paper": str(paper), "model": v,
                         "difference": diff, "verdict": agree})
    return rows


def fig24_conclusion(table: list[dict[str, Any]]) -> str:
    """What the Fig. 24 readings of a comparison table show, in words, from their own numbers.

    The reading whose overshoot and settling time are nearest the paper's (relative distance) is named, with
    its numbers and those of Table 3's gains beside it.
    """
    def value(label: str, what: str) -> float:
        return float(next(r["model"] for r in table if r["quantity"] == f"Fig. 24 reading, {label}: {what}"))

    def distance(label: str) -> float:
        return abs(value(label, "overshoot [%]") / 5.6 - 1) + abs(value(label, "settling time, 2 % band [s]") / 0.4 - 1)

    labels = [r[0] for r in FIG24_READINGS]
    if not all(any(r["quantity"].startswith(f"Fig. 24 reading, {lab}:") for r in table) for lab in labels):
        return ""
    best = min(labels, key=distance)
    t3 = labels[0]
    return (f"Fig. 24 (5.6 % overshoot, 0.2 s rise, 0.4 s settling in the paper's Section 4): with {t3} the "
            f"model's reference step overshoots by {value(t3, 'overshoot [%]'):.3g} % and settles in "
            f"{value(t3, 'settling time, 2 % band [s]'):.3g} s. The reading nearest the paper is {best}: "
            f"{value(best, 'overshoot [%]'):.3g} % overshoot, {value(best, 'settling time, 2 % band [s]'):.3g} s "
            f"settling, and a rise time of {value(best, 'rise time 10-90 % [s]'):.3g} s from 10 to 90 % or "
            f"{value(best, 'rise time 0-100 % (first reaching the final value) [s]'):.3g} s to first reach the "
            "final value, against the paper's 0.2 s. The model is not adjusted to either.")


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
             "not adjusted to the paper.", "", fig24_conclusion(table), "",
             "| quantity | paper | model | difference | verdict |", "|---|---|---|---|---|"]
    lines += [f"| {r['quantity']} | {r['paper']} | {r['model']:.4g} | {r['difference']} | {r['verdict']} |"
              for r in table]
    return "\n".join(lines) + "\n"
