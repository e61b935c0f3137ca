"""The calibration of a described bench's campaign: its drive's PID gains on the identified bench.

The search is :func:`pipeline.tune.grid.tune` (the grid, the local refinement, the fewest sets that pass),
run on the campaign's bench (:class:`~pipeline.model.benchfrf.BenchModel`: the description with the fitted
values) over the selections of gears its closed-loop tests ran in, with Table 2's frequency-domain
requirements (G6 the speed-controlled motor's body, G4 the description's ``[calibration] bounded`` body,
DR the disturbance motor's torque).  Beside each selection's recommended set, the gains its tests ran with
are judged against the same requirements, so that the answer says whether they needed changing.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import numpy as np

from pipeline.errors import ConfigError
from pipeline.model.bench import Bench
from pipeline.model.benchfrf import BenchModel, StageGears, rigid_inertia
from pipeline.model.params import Gains, entry_gains
from pipeline.model.requirements import TABLE2, Requirements
from pipeline.tune.grid import DEFAULT_GRID, GAIN_DIGITS, Axis, Evaluator, Progress, TuneResult, all_margins, tune

#: The gains' names and units, as the drive takes them.
GAIN_UNITS = {"kp": "N m/(rad/s)", "ki": "N m/rad", "kd": "N m/(rad/s^2)", "tf": "s"}


#: The selection of the paper's bench (``paper-dct-mt``) the default grid
#: (:data:`~pipeline.tune.grid.DEFAULT_GRID`, around Table 3) was drawn for.
REFERENCE_GEARS = {"g1": "5", "g2": "5"}


#: Rounds of widening the scaled grid where a chosen gain sits on its edge (:func:`~pipeline.tune.grid.widen_grid`):
#: the scaling by inertia is a rule of thumb, and another bench's best gains may lie beyond the paper's ranges.
WIDEN = 2


def scaled_grid(model: BenchModel, selections: list[StageGears], paper: Bench) -> dict[str, Axis]:
    """The default gain grid scaled to a described bench: Kp, Ki and Kd by its rigid inertia over the paper's.

    A PID closes the same loop around a rigid inertia J with gains proportional to J (the same bandwidth,
    the same damping), and the loop's filter time constant tF does not scale; so the paper's grid, drawn
    around Table 3 on its 5:5 pair, is moved to the bench's inertia at the controlled motor
    (:func:`~pipeline.model.benchfrf.rigid_inertia`): its lower ends by the smallest ratio over the
    selections, its upper ends by the largest.

    Parameters
    ----------
    model : BenchModel
        The bench with its values.
    selections : list of StageGears
        The selections calibrated.
    paper : Bench
        The paper's bench described (``paper-dct-mt``), in :data:`REFERENCE_GEARS`.

    Returns
    -------
    dict of str to Axis
    """
    ref = rigid_inertia(paper, REFERENCE_GEARS)
    ratios = [rigid_inertia(model.bench, dict(gp.selection), model.values) / ref for gp in selections]
    lo, hi = min(ratios), max(ratios)
    return {k: (replace(a, lo=a.lo * lo, hi=a.hi * hi) if k != "tf" else a) for k, a in DEFAULT_GRID.items()}


def current_gains(bench: Bench, entries: list[dict[str, Any]]) -> dict[StageGears, Gains]:
    """Each selection of gears a closed-loop chirp of the campaign ran in, with the gains it ran with.

    Parameters
    ----------
    bench : Bench
        The bench.
    entries : list of dict
        The campaign's test entries (their ``gears`` tables and ``gains``).

    Returns
    -------
    dict of StageGears to Gains
        In the entries' order (a later test in the same selection gives its gains).
    """
    from pipeline.identify.benchcampaign import selection_of

    return {StageGears(selection_of(bench, e)): g for e in entries
            if e.get("kind") in ("rst_chirp", "dr_chirp") and (g := entry_gains(e)) is not None}


def _current(model: BenchModel, gp: StageGears, gains: Gains, req: Requirements) -> dict[str, Any]:
    """The requirements' relative margins at the gains a selection's tests ran with, and whether all pass."""
    g = np.array([[gains.kp, gains.ki, gains.kd, gains.tf]])
    at = all_margins(model, gp, g, req)[:, 0]
    names = req.names()
    return {"gains": {"kp": gains.kp, "ki": gains.ki, "kd": gains.kd, "tf": gains.tf},
            "margins": {n: float(m) for n, m in zip(names, at, strict=True)},
            "worst_margin": float(np.nanmin(at)), "passes": bool(np.nanmin(at) >= 0.0),
            "failing": [n for n, m in zip(names, at, strict=True) if m < 0]}


def calibrate_bench(model: BenchModel, current: Mapping[StageGears, Gains], paper: Bench, *,
                    mode: str = "scheduled", requirements: Requirements = TABLE2, max_sets: int | None = None,
                    digits: int = GAIN_DIGITS, evaluator: Evaluator | None = None, progress: Progress | None = None
                    ) -> tuple[TuneResult, dict[str, Any]]:
    """Calibrate the PID on a described bench's selections, and judge the gains the tests ran with.

    Parameters
    ----------
    model : BenchModel
        The bench with its identified values.
    current : mapping of StageGears to Gains
        Each selection a closed-loop test ran in, with the gains it ran with.
    paper : Bench
        The paper's bench described: the default grid is scaled from its inertia (:func:`scaled_grid`).
    mode : {"robust", "scheduled", "single"}
        One set for every selection, or each its own (``single``: robust over one selection).
    requirements : Requirements
        Table 2's limits (frequency-domain only: the time-domain ones are the paper's bench's so far).
    max_sets : int, optional
        The drive holds this many gain sets.
    digits : int
        The drive's parameter resolution (significant digits).
    evaluator : callable, optional
        Where the gain sets are evaluated (:func:`~pipeline.tune.grid.tune`'s).
    progress : callable, optional
        ``(item, done, total)``.

    Returns
    -------
    result : TuneResult
    doc : dict
        ``tuning.json``: the bench, the plant, the mode, a one-line summary, each set with its gains [SI], and
        per selection its set, worst margin, binding requirement, metrics, and the current gains' margins.

    Raises
    ------
    ConfigError
        No selection, or time-domain limits among the requirements.
    """
    if not current:
        msg = f"bench {model.bench.name!r}: no closed-loop test to calibrate"
        raise ConfigError(msg)
    if requirements.time_limits():
        msg = "time-domain limits are evaluated on the paper's bench only so far; give Table 2's keys"
        raise ConfigError(msg)
    pairs = list(current)
    grid = scaled_grid(model, pairs, paper)
    res = tune(model, pairs, mode="robust" if mode == "single" else mode, max_sets=max_sets, widen=WIDEN,
               requirements=requirements, grid=grid, digits=digits, evaluator=evaluator, progress=progress)
    sets = [dict(zip(GAIN_UNITS, (float(x) for x in g), strict=True)) for g in res.sets]
    selections = []
    for gp in pairs:
        label = str(gp)
        selections.append({"gears": label, "set": res.assignment[label] + 1, "gains": sets[res.assignment[label]],
                           "worst_margin": res.worst_margin[label], "passes": res.worst_margin[label] >= 0.0,
                           "binding": res.best[label].binding, "metrics": res.metrics[label],
                           "margins": res.margins[label], "current": _current(model, gp, current[gp], requirements)})
    summary = (f"every selection passes with {len(res.sets)} gain set(s)" if res.feasible else
               f"NOT feasible on {sum(w < 0 for w in res.worst_margin.values())} of {len(pairs)} selection(s)")
    doc = {"bench": model.bench.name, "mode": res.mode, "summary": f"{summary} ({res.mode})",
           "plant": "the fitted values" if model.values else f"the description {model.bench.name!r}",
           "feasible": res.feasible, "units": GAIN_UNITS, "sets": sets, "selections": selections,
           "n_evaluated": res.n_evaluated, "requirements": requirements.names(),
           "notes": [*res.notes, *res.edges],
           "grid": {k: {"lo": a.lo, "hi": a.hi, "n": a.n, "scale": a.scale} for k, a in grid.items()}}
    return res, doc
