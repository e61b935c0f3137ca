"""The recommendation: what to set on the drive per gear pair, what it changes, and on which plant it was computed.

One document per campaign (``processed/NAME/recommendation.json``, the ``recommend`` stage) or per ``benchcal
tune`` run (beside its ``tuning.json``), built from the calibration (``tuning.json``), the validation
(``validation.json``) and the HiL comparison (``hil/hil_compare.json``) where they are there.  The terminal's
closing lines, the report's first page, ``gains.csv``/``gains.json`` and the cross-campaign index all render
it, so that they cannot disagree.

Per gear pair it holds the verdict with the drive's gains (each requirement's value, limit, relative margin
and whether the value is measured or the model's), the recommended gains (rounded to the drive's resolution,
the values the requirements were checked at) with the verdict with them, and what they change elsewhere: the
Fig. 24 step's overshoot, rise and settling, the HiL manoeuvres' speed-error RMS and the probability of
passing under the damping's uncertainty.  A pair no gain set meets has no gains, only its binding requirement
and the best margin reached.
"""

from __future__ import annotations

import math
from typing import Any

#: The gains as the drive's parameters: (key, symbol, unit).
GAIN_PARAMETERS: tuple[tuple[str, str, str], ...] = (
    ("kp", "Kp", "N m/(rad/s)"), ("ki", "Ki", "N m/rad"), ("kd", "Kd", "N m/(rad/s^2)"), ("tf", "tF", "s"))

#: The Fig. 24 step metrics a recommendation compares (the calibration's metric names), with their units.
STEP_COSTS: tuple[tuple[str, str, str], ...] = (
    ("step_overshoot_pct", "step overshoot", "%"), ("step_rise_time_s", "rise time", "s"),
    ("step_settling_time_s", "settling time", "s"), ("dist_peak_deviation_pct", "T1-step deviation", "%"),
    ("dist_recovery_time_s", "T1-step recovery", "s"))

#: Columns of the gain table (``gains.csv``), with their units (``gains.json``).
GAIN_TABLE_UNITS: dict[str, str] = {"pair": "g1:g2", "set": "-", **{k: u for k, _, u in GAIN_PARAMETERS},
                                    "worst_margin": "-", "passed": "-", "binding": "-", "p_pass": "-",
                                    "worst_margin_sigma": "-"}


def _number(v: Any) -> float | None:
    """A finite float, or None (a metric not reached, or not evaluated)."""
    return float(v) if isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) else None


def plant_of(source: str) -> dict[str, str]:
    """Which plant a calibration ran on, in words (``source``: ``Table 1``, a bench file, an identified model).

    Parameters
    ----------
    source : str
        The parameter file as the results name it (``model/identified.toml``, ``bench.toml``, ``Table 1``).

    Returns
    -------
    dict
        ``source``, ``kind`` (``table1``, ``bench`` or ``identified``) and ``words``.
    """
    if source == "Table 1":
        return {"source": source, "kind": "table1", "words": "Table 1 of the paper (not fitted to this bench)"}
    if source.endswith("identified.toml"):
        return {"source": source, "kind": "identified",
                "words": f"the campaign's identified model ({source}: its bench file with the damping fitted to "
                         "its FRFs)"}
    return {"source": source, "kind": "bench", "words": f"the bench file {source} (not fitted to measurements)"}


def drive_words(drive: dict[str, Any]) -> str:
    """The drive a result assumed, in words: the ideal PID of Eq. 6, or its keys (:mod:`pipeline.model.drive`)."""
    if not drive:
        return "the ideal drive of Eq. 6 (no torque lag, delay or filters)"
    return "a drive with " + ", ".join(f"{k} = {v:g}" if isinstance(v, int | float) else f"{k} = {v}"
                                       for k, v in drive.items())


def _differs(plant: dict[str, str], tuning: dict[str, Any]) -> str:
    """Why another calibration gives other gains: the plant, the pairs and the drive's number of gain sets."""
    sets = len(tuning.get("sets", []))
    return (f"computed on {plant['words']} through {plant.get('drive', drive_words({}))}, mode "
            f"{tuning.get('mode')} over {', '.join(tuning.get('pairs', []))} with {sets} gain set(s) for a drive "
            f"holding {tuning.get('max_sets')}: another plant (Table 1, another campaign's fit), another drive "
            "model, other gear pairs sharing a set, or another number of sets gives other gains, because the "
            "requirements bind near their limits")


def _requirement(metric: str, kind: str, limit: float, value: Any, source: str, model: Any = None
                 ) -> dict[str, Any]:
    # the model's tables imported here, not with the module: the closing lines of a run that computes nothing
    # render a stored recommendation and must not load the model (and scipy) for it
    from pipeline.model.requirements import METRIC_UNITS

    v, mv = _number(value), _number(model if model is not None else value)
    return {"name": f"{metric}_{kind}", "metric": metric, "kind": kind, "limit": limit,
            "unit": METRIC_UNITS.get(metric, "-"), "value": v, "model": mv, "source": source,
            "margin_rel": _relative(v, limit, kind), "model_margin_rel": _relative(mv, limit, kind),
            "passed": None if v is None or not limit else _relative(v, limit, kind) >= 0.0}


def _relative(v: float | None, limit: float, kind: str) -> Any:
    """(limit - value)/|limit| for a maximum, (value - limit)/|limit| for a minimum; None without a value."""
    from pipeline.model.requirements import margin

    return None if v is None or not limit else float(margin(v, limit, kind)) / abs(limit)


def _model_rows(tuning: dict[str, Any], metrics: dict[str, Any]) -> list[dict[str, Any]]:
    """Each requirement of the calibration at the metrics of one gain set (values from the model)."""
    from pipeline.model.requirements import split_requirement

    limits = tuning.get("requirements", {})
    return [_requirement(m, k, float(limits[name]), metrics.get(m), "model")
            for name in tuning.get("requirement_names", []) for m, k in [split_requirement(name)]]


def _verdict(rows: list[dict[str, Any]]) -> dict[str, Any]:
    judged = [r for r in rows if r["passed"] is not None]
    valued = [r for r in rows if r["margin_rel"] is not None]
    worst = min(valued, key=lambda r: r["margin_rel"]) if valued else None
    return {"requirements": rows, "passed": None if not judged else all(r["passed"] for r in judged),
            "worst_margin": None if worst is None else worst["margin_rel"],
            "binding": None if worst is None else worst["name"]}


def _current(pair: str, tuning: dict[str, Any] | None, validation: dict[str, Any] | None) -> dict[str, Any] | None:
    """The verdict with the drive's gains: the validation's rows (measured where it could), else the model's."""
    rows = [r for r in (validation or {}).get("requirements", []) if str(r.get("gears")) == pair]
    cur = (tuning or {}).get("current", {}).get(pair)
    if rows:
        gains = rows[0].get("gains") or (cur or {}).get("gains")
        out = [_requirement(r["metric"], str(r["kind"]), float(r["limit"]),
                            r["measured"] if r.get("measured") is not None else r.get("model"),
                            str(r.get("source") or "model"), r.get("model")) for r in rows]
        for q, r in zip(out, rows, strict=True):     # the validation's pass/fail stands, a value or not
            if r.get("passed") is not None:
                q["passed"] = bool(r["passed"])
        return {"gains": gains, "checked_by": "validation", **_verdict(out)}
    if cur is None:
        return None
    return {"gains": cur["gains"], "checked_by": "model", **_verdict(_model_rows(tuning or {}, cur["metrics"]))}


def _recommended(pair: str, tuning: dict[str, Any]) -> dict[str, Any]:
    """The gain set a pair is given and the verdict with it; no gains where that set fails the pair."""
    best = {b["pair"]: b for b in tuning.get("per_pair", [])}.get(pair, {})
    unc = tuning.get("uncertainty", {}).get("pairs", {}).get(pair, {})
    verdict = _verdict(_model_rows(tuning, tuning["metrics"][pair]))
    passed = tuning["worst_margin"][pair] is not None and tuning["worst_margin"][pair] >= 0.0
    set_no = tuning["assignment"][pair]
    out: dict[str, Any] = {"set": set_no if passed else None,
                           "gains": dict(tuning["gains"][pair]) if passed else None,
                           "shared_with": [p for p in tuning["assignment"]
                                           if tuning["assignment"][p] == set_no and p != pair],
                           "p_pass": _number(unc.get("p_pass")),
                           "worst_margin_sigma": _number(unc.get("worst_margin_sigma")),
                           **verdict, "passed": passed}
    if not passed:
        out["best_alone"] = _number(best.get("best_worst_margin"))
        out["feasible_alone"] = bool(best.get("feasible", False))
        out["unreachable"] = dict(best.get("unreachable") or {})
        out["why"] = ("fails with the drive's gain sets; a set of its own passes it" if out["feasible_alone"]
                      else "no gain set of the grid meets every requirement")
    return out


def _hil_costs(pair: str, hil: dict[str, Any] | None) -> dict[str, dict[str, Any]]:
    """Per manoeuvre: M2's speed-error RMS [rad/s] with the current and the recommended gains, and the change."""
    by = {(r["maneuver"], r["gains"]): r for r in (hil or {}).get("rows", []) if r.get("pair") == pair}
    out = {}
    for m in (hil or {}).get("maneuvers", []):
        a, b = by.get((m, "current")), by.get((m, "recommended"))
        if a is None or b is None:
            continue
        cur, rec = _number(a.get("speed_error_rms")), _number(b.get("speed_error_rms"))
        out[m] = {"current": cur, "recommended": rec,
                  "change_rel": None if cur is None or rec is None or cur == 0 else rec / cur - 1.0}
    return out


def _costs(pair: str, tuning: dict[str, Any], hil: dict[str, Any] | None) -> dict[str, Any]:
    """What the recommended gains change against the drive's: the Fig. 24 step metrics and the HiL tracking.

    ``compared`` is whether the drive's gains are known; a metric the response never reaches is None.
    """
    cur = tuning.get("current", {}).get(pair, {}).get("metrics")
    rec = tuning["metrics"][pair]
    step = {key: {"what": what, "unit": unit, "current": _number(cur.get(key)) if cur else None,
                  "recommended": _number(rec.get(key))}
            for key, what, unit in STEP_COSTS if key in rec}
    return {"compared": cur is not None, "step": step, "hil_speed_error_rms": _hil_costs(pair, hil)}


def recommendation(tuning: dict[str, Any] | None, validation: dict[str, Any] | None = None,
                   hil: dict[str, Any] | None = None) -> dict[str, Any]:
    """The recommendation from a calibration, a validation and a HiL comparison (each None where not run).

    Parameters
    ----------
    tuning : dict or None
        ``tuning.json``, with ``plant`` (the parameter source it ran on) and ``gain_digits``.
    validation : dict or None
        ``validation.json``: the requirements with the drive's gains, measured where its FRFs hold them.
    hil : dict or None
        ``hil/hil_compare.json``: the manoeuvres with the current and recommended gains.

    Returns
    -------
    dict
        ``calibrated``, ``validated``, ``plant`` (:func:`plant_of`) and ``differs`` (why another
        calibration's gains differ), ``mode``, ``gain_digits``, ``units`` (the gains'), and ``pairs``: per
        gear pair, ``pair``, ``current`` (the drive's gains and the verdict with them, or None), ``recommended``
        (set, gains or None, the verdict, P(pass)), ``costs`` (the step metrics and the HiL speed error with
        both).
    """
    pairs = list(dict.fromkeys([*(str(r["gears"]) for r in (validation or {}).get("requirements", [])),
                                *((tuning or {}).get("pairs", []))]))
    plant = plant_of(str((tuning or {}).get("plant") or (validation or {}).get("params_source") or "Table 1"))
    drive = dict((tuning or {}).get("drive") or (validation or {}).get("drive") or {})
    plant["drive"] = drive_words(drive)
    out: dict[str, Any] = {"calibrated": tuning is not None, "validated": validation is not None, "plant": plant,
                           "drive": drive, "units": {k: u for k, _, u in GAIN_PARAMETERS}, "pairs": []}
    if tuning is not None:
        out.update(mode=tuning.get("mode"), max_sets=tuning.get("max_sets"), gain_digits=tuning.get("gain_digits"),
                   differs=_differs(plant, tuning))
    for pair in pairs:
        row: dict[str, Any] = {"pair": pair, "current": _current(pair, tuning, validation)}
        if tuning is not None and pair in tuning.get("gains", {}):
            row["recommended"] = _recommended(pair, tuning)
            row["costs"] = _costs(pair, tuning, hil)
        lag = (tuning or {}).get("drive_lag", {})
        if pair in lag.get("pairs", {}):
            row["drive_lag"] = {"lags_s": lag["lags_s"], **lag["pairs"][pair]}
        out["pairs"].append(row)
    return out


def lag_flips(rec: dict[str, Any]) -> list[str]:
    """Each verdict that flips inside the torque-lag range, in words; none when every verdict holds over it.

    The range and the margins are :func:`pipeline.tune.calibration.lag_sensitivity`'s.
    """
    out = []
    for p in rec.get("pairs", []):
        lag = p.get("drive_lag", {})
        for which in ("current", "recommended"):
            v = lag.get(which)
            if not v or not v.get("flips_at_s"):
                continue
            verdict = "passes" if v["at_configured"] >= 0 else "fails"
            at = ", ".join(f"{1000 * x:g}" for x in v["flips_at_s"])
            out.append(f"{p['pair']} with the {which} gains {verdict} through the drive as configured but "
                       f"{'fails' if verdict == 'passes' else 'passes'} with a torque lag of {at} ms")
    return out


def gain_rows(rec: dict[str, Any]) -> list[dict[str, Any]]:
    """``gains.csv``: one row per calibrated pair, its set and gains (None where the set fails it), the margins.

    A pair its set does not pass gets no set and no gains, so that a failing set cannot be loaded onto the drive
    from the table by mistake: only its margins, the binding requirement and the worst margin.

    Parameters
    ----------
    rec : dict
        :func:`recommendation`.

    Returns
    -------
    list of dict
        Per pair: ``pair``, ``set``, Kp [N m/(rad/s)], Ki [N m/rad], Kd [N m/(rad/s^2)], tF [s], ``worst_margin``,
        ``passed``, ``binding``, each requirement's ``margin_<metric>_<kind>``, and ``p_pass`` and
        ``worst_margin_sigma`` where the damping's uncertainty was known.
    """
    rows = []
    for p in rec["pairs"]:
        r = p.get("recommended")
        if r is None:
            continue
        gains = r["gains"] or {}
        row: dict[str, Any] = {"pair": p["pair"], "set": r["set"], **{k: gains.get(k) for k, _, _ in GAIN_PARAMETERS},
                               "worst_margin": r["worst_margin"], "passed": r["passed"], "binding": r["binding"]}
        row.update({f"margin_{q['name']}": q["margin_rel"] for q in r["requirements"]})
        if r.get("p_pass") is not None:
            row.update(p_pass=r["p_pass"], worst_margin_sigma=r["worst_margin_sigma"])
        rows.append(row)
    return rows


def comparison_rows(rec: dict[str, Any]) -> list[dict[str, Any]]:
    """Current against recommended gains on the model, per pair the drive ran and a set passes: two rows each.

    Both rows are the model's (like for like: the recommended gains have not been measured), so the drive's
    row may differ from the verdict with its gains where that is measured.

    Parameters
    ----------
    rec : dict
        :func:`recommendation`.

    Returns
    -------
    list of dict
        Per pair, a row with the drive's gains and one with the recommended: ``pair``, ``gains``
        (``current``/``recommended``), the gains, ``worst_margin``, ``passed`` and each requirement's margin.
    """
    rows = []
    for p in rec["pairs"]:
        cur, r = p.get("current"), p.get("recommended")
        if cur is None or r is None or r["gains"] is None or not cur.get("gains"):
            continue
        for which, side in (("current", cur), ("recommended", r)):
            margins = {f"margin_{q['name']}": q["model_margin_rel"] for q in side["requirements"]}
            judged = [m for m in margins.values() if m is not None]
            worst = min(judged) if judged else None
            rows.append({"pair": p["pair"], "gains": which, **{k: side["gains"][k] for k, _, _ in GAIN_PARAMETERS},
                         "worst_margin": worst, "passed": None if worst is None else worst >= 0.0, **margins})
    return rows


def gains_text(g: dict[str, Any]) -> str:
    """``Kp 0.9729 N m/(rad/s), Ki 57.97 N m/rad, Kd 1.167 N m/(rad/s^2), tF 3.162 s`` (the stored digits).

    Parameters
    ----------
    g : dict
        ``kp``, ``ki``, ``kd``, ``tf`` in SI.

    Returns
    -------
    str
    """
    return ", ".join(f"{label} {float(g[key]):.15g} {unit}" for key, label, unit in GAIN_PARAMETERS)


def cost_text(costs: dict[str, Any]) -> str:
    """What the recommended gains change, in one line: step metrics current -> recommended, HiL RMS change.

    Parameters
    ----------
    costs : dict
        A pair's ``costs`` (:func:`recommendation`).

    Returns
    -------
    str
        ``step overshoot 24.8 % -> 21.1 %; ...; HiL tip-in speed-error RMS +22.6 %``; without the drive's gains,
        the recommended values alone.
    """
    if costs["compared"]:
        parts = [f"{s['what']} {_q(s['current'], s['unit'])} -> {_q(s['recommended'], s['unit'])}"
                 for s in costs["step"].values()]
    else:
        parts = [f"{s['what']} {_q(s['recommended'], s['unit'])}" for s in costs["step"].values()]
    parts += [f"HiL {m} speed-error RMS {h['change_rel'] * 100:+.1f} %"
              for m, h in costs["hil_speed_error_rms"].items() if h["change_rel"] is not None]
    return "; ".join(parts)


def _q(v: float | None, unit: str) -> str:
    """A value with its unit as printed, or "not reached" (a response that never got there)."""
    return "not reached" if v is None else f"{v:.3g} {unit}"
