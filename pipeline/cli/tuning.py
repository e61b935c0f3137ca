"""The bench model over gears and gains: ``benchcal modal``, ``sensitivity``, ``tune`` and ``reproduce``."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated, Any

import typer

from pipeline.cli.common import (
    DASK_TIMEOUT,
    DRIVE,
    GAIN_DIGITS,
    GEARS,
    KD,
    KI,
    KP,
    PARAMS,
    TF,
    ReportFormat,
    TableFormat,
    TuneMode,
    dask_help,
    jobs_help,
)
from pipeline.cli.progress import progress_bar
from pipeline.io.tables import to_csv, to_json, to_table
from pipeline.model.params import TABLE3, Gains


def modal(
    params: PARAMS = None,
    gears: GEARS = None,
    kp: KP = TABLE3.kp,
    ki: KI = TABLE3.ki,
    kd: KD = TABLE3.kd,
    tf: TF = TABLE3.tf,
    fmt: Annotated[TableFormat, typer.Option("--format", help="Output format.")] = TableFormat.table,
    out: Annotated[Path | None, typer.Option(help="Folder for modal.csv and the sweep figures.")] = None,
) -> None:
    """Open- and closed-loop modes over gear pairs, closed-loop modes paired to open-loop ones by MAC.

    Default gears: the g2 sweep at g1 = 5th and the g1 sweep at g2 = 5th (Fig. 7-14).
    """
    from pipeline.stages import modal as stage
    from pipeline.tune.analysis import MODAL_COLUMNS, parse_gears

    settings = stage.ModalSettings(tuple(parse_gears(gears)) if gears else None, Gains(kp, ki, kd, tf))
    rows, _ = stage.analyse(params, settings, out)
    if out is not None and settings.gears is None:         # the default sweeps: Fig. 7-14
        from pipeline.io.analyses import save_figures
        from pipeline.report.figures import modal_sweep_figures

        save_figures(out, modal_sweep_figures(rows))
    if fmt is TableFormat.json:
        typer.echo(to_json(rows), nl=False)
    elif fmt is TableFormat.csv:
        typer.echo(to_csv(rows, MODAL_COLUMNS), nl=False)
    else:
        cols = [
            "g1",
            "g2",
            "loop",
            "mode",
            "kind",
            "f_damped_hz",
            "f_natural_hz",
            "damping_ratio",
            "paired_open_mode",
            "mac",
        ]
        typer.echo(to_table(rows, cols, digits=5), nl=False)


def sensitivity(
    params: PARAMS = None,
    out: Annotated[Path, typer.Option(help="Folder for the figures and sensitivity.json.")] = Path(
        "reports/sensitivity"
    ),
) -> None:
    """Families of G4_RST, G6_RST, G4_DR, G6_DR against g1, g2, Kp, Ki, Kd and tF (Fig. 18-23) with their metrics."""
    from pipeline.io.analyses import save_figures
    from pipeline.model.requirements import METRICS
    from pipeline.report.figures import family_figures
    from pipeline.stages import sensitivity as stage

    doc, _, families = stage.analyse(params, out)
    save_figures(out, family_figures(families))
    for parameter, d in doc.items():
        rows = [{"value": v, **{k: d[k][i] for k in METRICS}} for i, v in enumerate(d["values"])]
        typer.echo(f"{parameter}:")
        typer.echo(to_table(rows, ["value", *METRICS], digits=4), nl=False)
    typer.echo(f"wrote {out}")


def tune_cmd(
    params: PARAMS = None,
    requirements: Annotated[
        Path | None,
        typer.Option("--requirements", help="Requirements TOML (Table 2 keys; optional time-domain limits)."),
    ] = None,
    grid: Annotated[Path | None, typer.Option("--grid", help="Gain grid TOML: [kp] min, max, n, scale; ...")] = None,
    gears: GEARS = None,
    mode: Annotated[
        TuneMode, typer.Option(help="single (one pair), robust (one set for all pairs), scheduled (per pair).")
    ] = TuneMode.robust,
    max_sets: Annotated[
        int | None,
        typer.Option("--max-sets", min=1, help="The drive holds this many gain sets: the fewest (<= N) that pass "
                     "every feasible pair (overrides the mode's count)."),
    ] = None,
    widen: Annotated[
        int, typer.Option("--widen", min=0, help="Rounds of widening the grid where a chosen gain sits on its edge.")
    ] = 0,
    fit: Annotated[
        Path | None,
        typer.Option("--fit", help="A fit's model/fit.h5: margins get the damping's spread and P(pass)."),
    ] = None,
    draws: Annotated[int, typer.Option("--draws", min=10, help="Monte Carlo draws per pair (with --fit).")] = 400,
    worst_case: Annotated[
        bool, typer.Option("--worst-case", help="Tune for the worst margin over the damping's 95 % region (--fit).")
    ] = False,
    gain_digits: GAIN_DIGITS = 4,
    drive: DRIVE = None,
    dask: Annotated[str | None, typer.Option("--dask", help=dask_help("the gain grid's chunks"))] = None,
    dask_timeout: DASK_TIMEOUT = 10.0,
    jobs: Annotated[int | None, typer.Option("--jobs", help=jobs_help("the gain grid's chunks", "one per CPU"))] = None,
    out: Annotated[Path | None, typer.Option(help="Folder for tuning.json, gains.csv/json and the map (default "
                                               "reports/tuning/MODE, or reports/tuning/max-sets-N).")] = None,
    fmt: Annotated[ReportFormat, typer.Option("--format", help="Output format.")] = ReportFormat.table,
) -> None:
    """Brute-force PID calibration over a gain grid with local refinement, per gear pair and per drive gain set.

    Prints every pair's best (feasible or not, its binding requirement, what no grid set can meet), the gain
    sets chosen and which pair uses which, and the time-domain check (Fig. 24).  Exit code 0 when every pair
    passes with its set, 1 when some pair does not (the verdict), 2 for bad input.
    """
    from pipeline.io.analyses import save_recommendation
    from pipeline.parallel import Executor
    from pipeline.runner.parallel import grid_evaluator
    from pipeline.stages import tune as stage
    from pipeline.tune.analysis import parse_gears
    from pipeline.validate.recommend import recommendation

    out = out or Path("reports/tuning") / (f"max-sets-{max_sets}" if max_sets else mode.value)
    settings = stage.TuneSettings(
        mode=mode.value, gears=tuple(parse_gears(gears)) if gears else None, requirements_file=requirements,
        grid_file=grid, evaluator=grid_evaluator(Executor.of_options(jobs or os.cpu_count(), dask, dask_timeout)),
        max_sets=max_sets, widen=widen, fit_file=fit, draws=draws, worst_case=worst_case, digits=gain_digits,
        drive_file=drive)
    bar, report = progress_bar("tune")
    with bar:
        cal, files = stage.analyse(params, settings, out, progress=report)
        rec = recommendation(cal.doc)
        files += save_recommendation(out, rec)
        files += _tuning_figures(cal, settings, out)
    _print_outcome(cal, rec, files, fmt)
    raise typer.Exit(0 if cal.result.feasible else 1)


def _print_outcome(cal: Any, rec: dict[str, Any], files: list[Path], fmt: ReportFormat) -> None:
    """The calibration as JSON (``tuning.json``), or as tables with the verdict and the files written."""
    if fmt is ReportFormat.json:
        typer.echo(to_json(cal.doc), nl=False)
    else:
        _print_tuning(cal.doc, rec)
        _print_tuning_verdict(cal.result, files)


def _tuning_figures(cal: Any, settings: Any, out: Path) -> list[Path]:
    """The map of the grid beside ``tuning.json`` (the campaign's tune stage leaves it to the report)."""
    from pipeline.io.analyses import save_figures
    from pipeline.report.standalone import tuning_figures

    return save_figures(out, tuning_figures(cal.result, settings.mode, len(cal.result.pairs)))


def _print_tuning_verdict(res: Any, files: list[Path]) -> None:
    """The calibration's notes (on stderr), its one-line count of the pairs that pass, and where it wrote."""
    from pipeline.tune.grid import INFEASIBLE_NOTE

    for line in [*res.notes, *res.edges]:
        if INFEASIBLE_NOTE not in line:                   # those pairs are printed one to a line already
            typer.echo(f"note: {line}", err=True)
    passing = sum(w >= 0 for w in res.worst_margin.values())
    typer.echo(f"{passing} of {len(res.pairs)} gear pairs pass with {len(res.sets)} gain set(s); "
               f"{len(res.feasible_pairs)} can pass at all, and passing all of those needs {res.cover_size} set(s)"
               f" ({res.cover_method})")
    typer.echo(f"wrote {files[0].parent}")


def _print_tuning(doc: dict[str, Any], rec: dict[str, Any]) -> None:
    """The gain sets and the pairs each passes, then the pairs they pass, then each pair that fails.

    A pair that fails is one line: the binding requirement and the best margin any gain set reaches.  The
    gains are the recommendation's (``rec``), as ``gains.csv`` holds them.
    """
    from pipeline.validate.recommend import gain_rows, lag_flips

    sets = [{"set": s["set"], "kp": s["kp"], "ki": s["ki"], "kd": s["kd"], "tf": s["tf"],
             "passes": ", ".join(p for p in s["pairs"] if doc["worst_margin"][p] >= 0.0) or "none"}
            for s in doc["sets"]]
    typer.echo("gain sets:")
    typer.echo(to_table(sets, list(sets[0]), digits=4, headings=["set", "Kp [N m/(rad/s)]", "Ki [N m/rad]",
                                                                 "Kd [N m/(rad/s^2)]", "tF [s]", "passes"]),
               nl=False)
    typer.echo(f"plant: {rec['plant']['words']}, through {rec['plant']['drive']}; gains rounded to "
               f"{doc['gain_digits']} significant digits, the values checked")
    rows = gain_rows(rec)
    passing: list[dict[str, Any]] = [{k: r[k] for k in ("pair", "set", "worst_margin", "binding", "p_pass") if k in r}
                                     for r in rows if r["passed"]]
    if passing:
        typer.echo("pairs that pass (worst relative margin, the requirement closest to failing):")
        typer.echo(to_table(passing, list(passing[0]), digits=3), nl=False)
    best = {b["pair"]: b for b in doc["per_pair"]}
    for r in rows:
        if r["passed"]:
            continue
        b = best[r["pair"]]
        if b["feasible"]:
            typer.echo(f"fails {r['pair']} with the drive's {len(doc['sets'])} set(s): {r['binding']} at "
                       f"{r['worst_margin']:+.3g}; a set of its own passes it (margin {b['best_worst_margin']:+.3g})")
        else:
            why = (", ".join(f"{k} at best {v:+.3g}" for k, v in b["unreachable"].items())
                   or "each requirement alone can be met, not all at once")
            typer.echo(f"no gain set meets {r['pair']}: {b['binding']}, best margin {b['best_worst_margin']:+.3g} "
                       f"({why})")
    for flip in lag_flips(rec):
        typer.echo(f"robustness: {flip}")
    for label, c in doc["time_domain_check"].items():
        w6, d = c["w6"], c["w6_disturbance"]
        typer.echo(
            f"time check {label} ({c['gears']}): overshoot {w6['overshoot_pct']:.3g} %, rise "
            f"{_seconds(w6['rise_time'])}, settling {_seconds(w6['settling_time'])}; T1 step: peak "
            f"{d['peak_deviation_pct']:.3g} %, rejected after {_seconds(d['recovery_time'])}"
        )


def _seconds(v: Any) -> str:
    """A time [s] as printed, or "not reached" where the response never got there (None or NaN)."""
    return "not reached" if v is None or v != v else f"{v:.3g} s"


def reproduce(
    params: PARAMS = None,
    out: Annotated[Path, typer.Option(help="Folder for the figures and the comparison table.")] = Path("reports/paper"),
) -> None:
    """The model's versions of Fig. 7-14 and 18-24 and its numbers beside every quantitative statement of the paper."""
    from pipeline.stages import reproduce as stage

    bar, report = progress_bar("reproduce")
    with bar:
        table = stage.analyse(params, out, report)
    typer.echo(to_table(table, ["quantity", "paper", "model", "difference", "verdict"], digits=4), nl=False)
    typer.echo(f"wrote {out}: index.html (open it), report.pdf, comparison.md and .csv, the figures")
