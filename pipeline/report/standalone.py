"""The figures of ``benchcal tune`` and ``hil simulate`` that need more than the report's: a title and a file name.

The stand-alone commands write figures a reader opens on their own; the campaign stages behind them store
data only, and the campaign report draws its own figures from that data (:mod:`pipeline.report.sections`).
``modal --out`` and ``sensitivity`` take theirs from :mod:`pipeline.report.figures` as they are
(``modal_sweep_figures``, ``family_figures``); each function here returns figures by file name, for
:func:`pipeline.io.analyses.save_figures`.
"""

from __future__ import annotations

from typing import Any

from matplotlib.figure import Figure

from pipeline.report.figures import maneuver_figure, tuning_map_figure


def tuning_figures(result: Any, mode: str, n_pairs: int) -> dict[str, Figure]:
    """The map of the calibration's grid (``tuning_map.svg``): the worst margin over the Kp-Ki plane.

    ``result``: a :class:`pipeline.tune.grid.TuneResult`; ``n_pairs``: the pairs it was tuned on.
    """
    title = (f"{mode}: worst margin over the {len(result.feasible_pairs) or n_pairs} "
             f"{'feasible ' if result.feasible_pairs else ''}gear pair(s)")
    return {"tuning_map.svg": tuning_map_figure(result.grid_sets, result.grid_worst, result.sets[0], title)}


def maneuver_figures(result: Any, name: str, title: str) -> dict[str, Figure]:
    """The figure of a HiL manoeuvre (``result``: a :class:`pipeline.hil.simulate.HilResult`) as ``NAME.svg``."""
    return {f"{name}.svg": maneuver_figure(result, title)}
