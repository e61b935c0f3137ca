"""The closing lines of ``benchcal run``: per campaign, the verdict, the gains to set, the report, what next.

The verdict is with the drive's gains, pair by pair; the gains to set come with their units and the table
they are in.  They are printed whatever stdout is (a terminal or a log), from the campaign's stored verdict and
calibration (``verdict.json``, ``tuning/tuning.json``), so that a run never ends without the answer.
"""

from __future__ import annotations

from typing import Any

import typer

from pipeline.formatting import format_value
from pipeline.io.campaign import CampaignStore

#: The gains as the drive's parameters, with their units.
_GAINS = (("kp", "Kp", "N m/(rad/s)"), ("ki", "Ki", "N m/rad"), ("kd", "Kd", "N m/(rad/s^2)"), ("tf", "tF", "s"))


def gains_text(g: dict[str, Any]) -> str:
    """``Kp 0.9729 N m/(rad/s), Ki 57.97 N m/rad, Kd 1.167 N m/(rad/s^2), tF 3.162 s``."""
    return ", ".join(f"{label} {float(g[key]):.4g} {unit}" for key, label, unit in _GAINS)


def verdict_lines(verdict: dict[str, Any]) -> list[str]:
    """One line per gear pair validated with the drive's gains (``verdict``: :meth:`CampaignStore.verdict`).

    Either every requirement met, or each failing one with its value, its limit and where the value is from.
    """
    failed: dict[str, list[str]] = {}
    for f in verdict.get("failed", []):
        sign = ">" if f.get("kind") == "max" else "<"
        failed.setdefault(str(f["gears"]), []).append(
            f"{f['metric']} {format_value(f.get('value'))} {sign} limit {format_value(f.get('limit'))} "
            f"({f.get('source')})")
    return [f"{pair} with the drive's gains: " + ("; ".join(failed[pair]) if pair in failed else
                                                   "every requirement met") for pair in verdict.get("pairs", [])]


def gains_lines(store: CampaignStore) -> list[str]:
    """One line per calibrated pair: the gains to set (or why there are none), then where the table is."""
    tuning = store.load_tuning()
    if tuning is None:
        return []
    lines = []
    for pair in tuning["pairs"]:
        worst = tuning["worst_margin"][pair]
        if worst is not None and worst >= 0:
            lines.append(f"{pair} set on the drive: {gains_text(tuning['gains'][pair])} "
                         f"(every requirement met, worst margin {worst:+.3g})")
        else:
            margins = [(v, k) for k, v in tuning["margins_rel"].get(pair, {}).items() if v is not None]
            binding = min(margins)[1] if margins else "no requirement evaluated"
            best = "not evaluated" if worst is None else f"{worst:+.3g}"
            lines.append(f"{pair} no gain set meets every requirement: {binding} binds (worst margin {best}); "
                         "nothing to set")
    lines.append(f"gains table: {store.gains_table_path} (units in gains.json beside it)")
    return lines


def print_closing(store: CampaignStore, verdict: dict[str, Any]) -> None:
    """The campaign's closing lines on stdout (``verdict``: its :meth:`CampaignStore.verdict`)."""
    name = store.name
    for line in [*verdict_lines(verdict), *gains_lines(store)]:
        typer.echo(f"{name}: {line}")
    if store.has_report():
        typer.echo(f"{name}: report {store.html_path} (and {store.pdf_path.name} beside it)")
        typer.echo(f"{name}: next: open the report, or compare campaigns with 'benchcal index "
                   f"{store.processed.parent}'")
