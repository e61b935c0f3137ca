"""A campaign's verdict, derived once from its validation and its calibration.

The verdict answers two questions: are the requirements met with the gains the drive ran with (the
validation), and can a calibrated gain set meet them on every closed-loop gear pair (the calibration)?  The
``verdict`` stage stores it (``processed/NAME/verdict.json``); ``benchcal run``'s closing lines and exit code,
the report's summary and the cross-campaign index all read that file.
"""

from __future__ import annotations

from typing import Any

from pipeline.model.requirements import margin


def relative_margin(row: dict[str, Any]) -> float | None:
    """A validated requirement's relative margin, (limit - value)/|limit| for a maximum (positive: met).

    The value is the measured one where the validity band holds it, else the model's (as the validation's
    pass/fail uses it); None where there is neither or no limit.
    """
    value = row["measured"] if row.get("measured") is not None else row.get("model")
    limit = row.get("limit")
    if value is None or not limit:
        return None
    return float(margin(value, limit, str(row.get("kind")))) / abs(limit)


def campaign_verdict(validation: dict[str, Any] | None, tuning: dict[str, Any] | None) -> dict[str, Any]:
    """The verdict of a campaign from its validation summary and its calibration document (None: not run).

    Parameters
    ----------
    validation : dict or None
        The validation's summary (``validation.json``): ``passed``, ``requirements`` (rows with ``metric``,
        ``gears``, ``kind``, ``limit``, ``measured``, ``model``, ``source``, ``passed``).
    tuning : dict or None
        The calibration (``tuning/tuning.json``): ``feasible``, ``pairs``, ``worst_margin`` per pair.

    Returns
    -------
    dict
        ``validated`` and ``passed`` (None when not validated): the requirements with the drive's gains;
        ``pairs``: the gear pairs they were validated on, in the validation's order;
        ``failed``: the requirements not met (metric, gears, value, limit, source, relative margin), sorted;
        ``margins``: each requirement's worst relative margin over the pairs; ``calibrated`` and
        ``feasible`` (None when not calibrated) and ``failing_pairs``: the pairs no calibrated set passes;
        ``unmet``: one line per question answered no; ``met``: nothing validated or calibrated fails.
    """
    rows = (validation or {}).get("requirements", [])
    margins: dict[str, float] = {}
    failed = []
    for row in rows:
        m = relative_margin(row)
        if m is not None:
            margins[row["metric"]] = min(margins.get(row["metric"], m), m)
        if not row.get("passed", True):
            value = row["measured"] if row.get("measured") is not None else row.get("model")
            failed.append({"metric": row["metric"], "gears": row.get("gears"), "value": value,
                           "limit": row.get("limit"), "kind": row.get("kind"), "source": row.get("source"),
                           "margin_rel": m})
    failed.sort(key=lambda r: (r["metric"], str(r["gears"])))
    passed = None if validation is None else bool(validation.get("passed", True))
    feasible = None if tuning is None else bool(tuning.get("feasible", True))
    failing_pairs = [p for p, w in (tuning or {}).get("worst_margin", {}).items() if w is not None and w < 0]
    unmet = []
    if passed is False:
        unmet.append("requirements with the drive's gains: " + ", ".join(sorted({r["metric"] for r in failed})))
    if feasible is False:
        unmet.append("no calibrated gain set passes " + ", ".join(failing_pairs))
    return {"validated": validation is not None, "passed": passed,
            "pairs": list(dict.fromkeys(str(r["gears"]) for r in rows)), "failed": failed, "margins": margins,
            "calibrated": tuning is not None, "feasible": feasible, "failing_pairs": failing_pairs,
            "unmet": unmet, "met": not unmet}
