"""``benchcal run`` (raw logs to reports, campaign by campaign) and ``benchcal index`` (many campaigns at a glance)."""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Annotated, Any

import typer

from pipeline.cli.closing import described_lines, print_closing
from pipeline.cli.common import (
    DASK_TIMEOUT,
    GAIN_DIGITS,
    TuneMode,
    dask_help,
    jobs_help,
    one_line,
)
from pipeline.cli.progress import progress_bar
from pipeline.io.benchfile import DEFAULT_BENCH
from pipeline.io.campaign import CampaignStore
from pipeline.io.manifest import require_campaign_folders, require_output_folder
from pipeline.io.tables import to_table


def run_cmd(
    campaigns: Annotated[list[Path], typer.Argument(help="Raw campaign folders, e.g. raw/demo raw/other.")],
    processed: Annotated[Path, typer.Option(help="Root of the processed store.")] = Path("processed"),
    reports: Annotated[Path, typer.Option(help="Root of the reports.")] = Path("reports"),
    jobs: Annotated[int, typer.Option("--jobs", min=1, help=jobs_help("the campaigns", "1, one after the other"))] = 1,
    dask: Annotated[str | None, typer.Option("--dask", help=dask_help("the campaigns"))] = None,
    dask_timeout: DASK_TIMEOUT = 10.0,
    force: Annotated[bool, typer.Option("--force", help="Rerun every stage, up to date or not.")] = False,
    only: Annotated[str | None, typer.Option("--only", help="Comma list of stages to run (default: all).")] = None,
    requirements: Annotated[
        Path | None, typer.Option("--requirements", help="Requirements TOML (Table 2 keys).")
    ] = None,
    tune_mode: Annotated[
        TuneMode,
        typer.Option("--tune-mode", help="single, robust or scheduled over the campaign's closed-loop gear pairs."),
    ] = TuneMode.scheduled,
    fit_starts: Annotated[int, typer.Option("--fit-starts", help="Random starts of the fit's global stage.")] = 12,
    fit_free: Annotated[str | None, typer.Option(
        "--fit-free", help="Comma list of the parameters the fit frees (as benchcal fit --free; default the damping "
        "set, on a described bench the coefficients its tests see).")] = None,
    gain_digits: GAIN_DIGITS = 4,
    fail_on_drift: Annotated[
        bool, typer.Option("--fail-on-drift", help="Exit 4 when the index flags a drift (and nothing else failed).")
    ] = False,
) -> None:
    """Raw logs to report for each campaign, every stage in turn.

    The stages: ingest, frf, steps, fit, modal, sensitivity, tune, validate, verdict, hil_compare, recommend,
    report.
    Over several campaigns it also writes the cross-campaign index (reports/index.html; see benchcal index).

    A stage whose inputs (content hashes), settings and tool version are unchanged is skipped. Exit code 0
    when nothing failed and every requirement is met, 1 when all ran but a requirement is not met (with the
    drive's gains, or by any calibrated set), 3 when a campaign, stage or test failed, 2 for bad input.
    """
    from pipeline.runner.execute import failure_lines, run_campaigns, summary_rows
    from pipeline.runner.plan import RunSettings

    require_campaign_folders(campaigns)
    require_output_folder(processed, "--processed")
    require_output_folder(reports, "--reports")
    settings = RunSettings(
        requirements=requirements, tune_mode=tune_mode.value, fit_starts=fit_starts, tune_workers=None,
        gain_digits=gain_digits, fit_free=tuple(x.strip() for x in fit_free.split(",") if x.strip()) if fit_free
        else None)
    stages = tuple(x.strip() for x in only.split(",") if x.strip()) if only else None
    bar, _ = progress_bar("run")
    with _unwind_on_sigterm(), bar:
        results = run_campaigns(campaigns, processed, reports, settings, force=force, only=stages, jobs=jobs,
                                dask=dask, dask_timeout=dask_timeout, stage_progress=_stage_progress(bar),
                                on_done=_campaign_done)
    typer.echo(to_table(summary_rows(results), ["campaign", "stage", "status", "seconds", "note"], digits=3), nl=False)
    for line in failure_lines(results):
        typer.echo(line, err=True)
    if all(r.nothing_to_do for r in results):
        typer.echo("nothing to do: every stage is up to date")
    raise typer.Exit(_finish_run(results, campaigns, processed, reports, fail_on_drift=fail_on_drift))


def _stage_progress(bar: Any) -> Callable[[str], Callable[[str, int, int], None]]:
    """For each stage the runner starts, a task on ``bar`` and its (item, done, total) callback."""
    def start(stage: str) -> Callable[[str, int, int], None]:
        task = bar.add_task(stage, total=None)
        bar.update(task, description=stage, completed=0, total=None)        # the stage shows from its start
        return lambda name, done, total: bar.update(task, description=f"{stage}: {name}", completed=done, total=total)

    return start


def _campaign_done(r: Any) -> None:
    """A campaign's warnings and its one-line outcome, as it finishes (``r``: a runner.execute.CampaignResult)."""
    for w in r.warnings:
        typer.echo(f"warning {r.campaign}: {w}", err=True)
    from pipeline.runner.execute import PAPER_ONLY, RAN, UP_TO_DATE

    left = [s for s in r.stages if s.status == PAPER_ONLY]
    done = "every stage finished" if not left else (
        f"{', '.join(s.stage for s in r.stages if s.status in (RAN, UP_TO_DATE))} finished; "
        f"{', '.join(s.stage for s in left)} model the paper's bench only so far ({left[0].note})")
    typer.echo(f"{r.campaign}: " + (r.error or (done if r.ok else "finished with failures")), err=not r.ok)


@contextlib.contextmanager
def _unwind_on_sigterm() -> Iterator[None]:
    """SIGTERM raises SystemExit while the block runs, so that temporary files are removed on the way out.

    The previous handler comes back after it: a caller in this process (a test) keeps its own, and the
    worker processes forked later do not inherit this one (:func:`pipeline.parallel.fork_map` resets it).
    """
    import signal

    def terminate(signum: int, frame: object) -> None:
        raise SystemExit(128 + signum)

    previous = signal.signal(signal.SIGTERM, terminate)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _finish_run(results: list[Any], campaigns: list[Path], processed: Path, reports: Path, *,
                fail_on_drift: bool) -> int:
    """Print each campaign's report and verdict, write the index over several; the run's exit code."""
    unmet = []
    done_folders = []
    for r, raw in zip(results, campaigns, strict=True):
        store = CampaignStore.at(raw, processed, reports)
        if r.error:
            continue
        if store.bench_model() != DEFAULT_BENCH:                # a described bench: its calibration's lines
            lines, said = described_lines(store.load_tuning(), store.tuning_path)
            for line in lines + ([f"report {store.html_path} (and {store.pdf_path.name} beside it)"]
                                 if store.has_report() else []):
                typer.echo(f"{r.campaign}: {line}")
            unmet += [f"{r.campaign}: {v}" for v in said]
            continue
        verdict = store.verdict()
        print_closing(store)
        unmet += [f"{r.campaign}: {v}" for v in verdict["unmet"]]
        if store.logger_info():
            done_folders.append(store.processed)
    for line in unmet:
        typer.echo(f"not met: {line}", err=True)
    drifted = _write_index(done_folders, reports, reports, None, 3.0) if len(done_folders) > 1 else []
    code = 3 if not all(r.ok for r in results) or "unreadable" in drifted else (1 if unmet else 0)
    drifted = [d for d in drifted if d != "unreadable"]
    return EXIT_DRIFT if code == 0 and drifted and fail_on_drift else code


#: Exit code of ``benchcal index`` (and of ``run --index``) when a coefficient has drifted beyond the threshold.
EXIT_DRIFT = 4


def _write_index(processed: list[Path], out: Path, reports: Path, reference: str | None, threshold: float
                 ) -> list[str]:
    """Write the cross-campaign index; print where and its drift flags; return the flag lines."""
    from pipeline.stages.index import build_index

    bar, progress = progress_bar("index")
    with bar:
        res = build_index(processed, out, reports=reports, reference=reference, threshold=threshold,
                          progress=progress)
    typer.echo(f"index: {res.files[0]} ({len(res.rows)} campaigns, reference {res.reference}: {res.reference_why}); "
               f"{', '.join(p.name for p in res.files[1:])} beside it")
    if res.replaced:
        typer.echo(f"index: replaced the index of {', '.join(res.replaced)} in {out}, which this one leaves out",
                   err=True)
    for folder, why in res.unreadable:
        typer.echo(f"unreadable {folder}: {one_line(why)} (left out of the index)", err=True)
    lines = [f"{c}: {name} changed by z = {z:+.1f} against {res.reference}" for c, name, z in res.flags]
    for line in lines:
        typer.echo(f"drift: {line}", err=True)
    if res.unreadable:
        lines.append("unreadable")
    return lines


def index_cmd(
    processed: Annotated[
        list[Path], typer.Argument(help="Processed campaigns (processed/a processed/b ...), or a root of them.")
    ],
    reports: Annotated[Path, typer.Option(help="Root of the campaign reports the index links to.")] = Path("reports"),
    out: Annotated[
        Path | None,
        typer.Option(help="Folder of the index (index.html, .pdf, .csv, .json, drift.csv); default --reports."),
    ] = None,
    reference: Annotated[
        str | None, typer.Option("--reference", help="The campaign drift is judged against (default: the oldest).")
    ] = None,
    drift_threshold: Annotated[
        float, typer.Option("--drift-threshold", help="Flag a change beyond this many combined standard errors.")
    ] = 3.0,
) -> None:
    """Many campaigns at a glance: verdicts, gains, identified damping, its trends and drift.

    Exit code 0, or 4 when a coefficient has drifted beyond the threshold (for a nightly job to alert on),
    1 when a campaign could not be read (each named on its own line, left out of the index), 2 for bad input.
    """
    out = out or reports
    require_output_folder(out, "--out")
    lines = _write_index(processed, out, reports, reference, drift_threshold)
    if "unreadable" in lines:
        raise typer.Exit(1)
    if lines:
        raise typer.Exit(EXIT_DRIFT)
