"""The closing lines of ``benchcal run``: per campaign, the verdict, the gains to set, the report, what next.

The verdict is with the drive's gains, pair by pair; the gains to set come with their units, what they change
and the table they are in.  They are printed whatever stdout is (a terminal or a log), from the campaign's
stored recommendation (``recommendation.json``), so that a run never ends without the answer and tells the
same one as the report, ``gains.csv`` and the index.
"""

from __future__ import annotations

from typing import Any

import typer

from pipeline.formatting import format_value
from pipeline.io.campaign import CampaignStore
from pipeline.validate.recommend import cost_text, gains_text, lag_flips


def verdict_lines(rec: dict[str, Any]) -> list[str]:
    """One line per gear pair checked with the drive's gains (``rec``: :meth:`CampaignStore.recommendation`).

    Either every requirement met, or each failing one with its value, its limit and where the value is from.
    """
    lines = []
    for p in rec.get("pairs", []):
        cur = p.get("current")
        if cur is None:
            continue
        bad = [f"{q['metric']} {format_value(q['value'])} {'>' if q['kind'] == 'max' else '<'} limit "
               f"{format_value(q['limit'])} ({q['source']})" for q in cur["requirements"] if q["passed"] is False]
        lines.append(f"{p['pair']} with the drive's gains: " + ("; ".join(bad) if bad else "every requirement met"))
    return lines


def gains_lines(rec: dict[str, Any], table: Any) -> list[str]:
    """One line per calibrated pair: the gains to set (or why there are none) and what they change; the table."""
    lines = []
    for p in rec.get("pairs", []):
        r = p.get("recommended")
        if r is None:
            continue
        if r["gains"]:
            lines.append(f"{p['pair']} set on the drive: {gains_text(r['gains'])} (every requirement met, worst "
                         f"margin {r['worst_margin']:+.3g}" + ("" if r.get("p_pass") is None else
                                                                f", P(pass) {r['p_pass']:.2f}") + ")")
            cost = cost_text(p["costs"])
            if cost:
                lines.append(f"{p['pair']} what it changes: {cost}")
        else:
            best = "not evaluated" if r.get("best_alone") is None else f"{r['best_alone']:+.3g}"
            lines.append(f"{p['pair']} {r['why']}: {r['binding']} binds (best margin {best}); nothing to set")
    if lines:
        drive = f" through {rec['plant']['drive']}" if rec.get("drive") else ""
        lines += [f"robustness: {flip}" for flip in lag_flips(rec)]
        lines.append(f"gains table: {table} (units in gains.json beside it; computed on {rec['plant']['source']}"
                     f"{drive})")
    return lines


def print_closing(store: CampaignStore) -> None:
    """The campaign's closing lines on stdout, rendered from its recommendation."""
    name = store.name
    rec = store.recommendation()
    for line in [*verdict_lines(rec), *gains_lines(rec, store.gains_table_path)]:
        typer.echo(f"{name}: {line}")
    if store.has_report():
        typer.echo(f"{name}: report {store.html_path} (and {store.pdf_path.name} beside it)")
        typer.echo(f"{name}: next: open the report, or compare campaigns with 'benchcal index "
                   f"{store.processed.parent}'")


def described_lines(tuning: dict[str, Any] | None, path: Any) -> tuple[list[str], list[str]]:
    """A described bench's closing lines, from its ``tuning/tuning.json``, and what is not met.

    Per selection of gears: the gains its tests ran with against Table 2 on the fitted model (there is no
    measured validation on a described bench yet), then the gains to set or why there are none; then where
    they are.  The not-met lines are the ones the run's exit code 1 stands for.

    Parameters
    ----------
    tuning : dict or None
        The calibration (:func:`pipeline.tune.benchtune.calibrate_bench`'s document); None before the tune.
    path : Path
        Its file.

    Returns
    -------
    lines, unmet : list of str
    """
    if tuning is None:
        return [], []
    lines, unmet = [], []
    for s in tuning["selections"]:
        cur, where = s["current"], ("its fixed gears" if s["gears"] == "default" else f"gears {s['gears']}")
        said = "every requirement met" if cur["passes"] else f"{', '.join(cur['failing'])} not met"
        lines.append(f"{where} with the tests' gains: {said} (on {tuning['plant']})")
        if not cur["passes"]:
            unmet.append(f"requirements with the tests' gains in {where}: {', '.join(cur['failing'])}")
        if s["passes"]:
            lines.append(f"{where} set on the drive: {gains_text(s['gains'])} (every requirement met, worst "
                         f"margin {s['worst_margin']:+.3g})")
        else:
            lines.append(f"{where}: no gain set of the grid passes: {s['binding']} binds (best margin "
                         f"{s['worst_margin']:+.3g}); nothing to set")
            unmet.append(f"no calibrated gain set passes {where}")
    lines.append(f"gains: {path} (computed on {tuning['plant']}, the grid scaled to bench {tuning['bench']!r})")
    lines += [f"note: {n}" for n in tuning.get("notes", [])]
    return lines, unmet
