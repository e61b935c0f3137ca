"""The campaign stages one at a time: ``benchcal frf``, ``fit``, ``steps``, ``validate`` and ``report``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from pipeline.cli.common import (
    DRIVE,
    Estimator,
    report_stage,
)
from pipeline.cli.progress import progress_bar
from pipeline.io.campaign import CampaignStore
from pipeline.io.manifest import require_output_folder
from pipeline.io.tables import to_table


def frf(
    processed_campaign: Annotated[Path, typer.Argument(help="Processed campaign, e.g. processed/demo.")],
    estimator: Annotated[
        Estimator,
        typer.Option(
            help="H1, H2 or Hv (Welch), or lpm (local polynomial method on "
            "the full record, with a standard error per bin)."
        ),
    ] = Estimator.H1,
    max_rel_error: Annotated[
        float, typer.Option("--max-rel-error", help="lpm: largest relative standard error of a valid bin.")
    ] = 0.02,
    lpm_half_width: Annotated[
        int,
        typer.Option("--lpm-half-width", help="lpm: half width n of the local window [bins]; 2n+1 bins are fitted."),
    ] = 24,
    lpm_order: Annotated[int, typer.Option("--lpm-order", help="lpm: order of the local polynomials.")] = 2,
    coherence: Annotated[float, typer.Option(help="Coherence threshold of the validity band.")] = 0.9,
    nperseg: Annotated[int | None, typer.Option(help="Welch segment length [samples]; default from the chirp.")] = None,
    window: Annotated[str, typer.Option(help="Welch window (scipy name).")] = "hann",
    overlap: Annotated[
        float, typer.Option(help="Segment overlap, a fraction (0.75: the squared Hann window adds up to a constant).")
    ] = 0.75,
) -> None:
    """FRFs (Welch, or --estimator lpm) with coherence and validity band of every chirp test, the model beside.

    Writes processed/NAME/frf/<test>.h5.
    """
    from pipeline.signals.frfest import FrfSettings
    from pipeline.signals.spectral import WelchSettings
    from pipeline.stages import frf as stage

    settings = FrfSettings(
        estimator=estimator.value,
        coherence_threshold=coherence,
        overlap=overlap,
        max_rel_error=max_rel_error,
        lpm_half_width=lpm_half_width,
        lpm_order=lpm_order,
        welch=WelchSettings(nperseg=nperseg, window=window),
    )
    bar, report = progress_bar("frf")
    with bar:
        out = stage.run(CampaignStore.of_processed(processed_campaign), stage.FrfStageSettings(settings), report)
    raise typer.Exit(report_stage(out))


def fit(
    processed_campaign: Annotated[Path, typer.Argument(help="Processed campaign with FRFs, e.g. processed/demo.")],
    free: Annotated[
        str | None, typer.Option(help="Comma list of Table 1 parameters to fit; default the damping set. On a "
                                 "described bench's campaign its damping names (C1.damping; default every one).")
    ] = None,
    tests: Annotated[str | None, typer.Option(help="Comma list of test ids; default every chirp test.")] = None,
    starts: Annotated[int, typer.Option(help="Random starts of the global stage.")] = 12,
    seed: Annotated[int, typer.Option(help="Seed of the global stage.")] = 0,
    bootstrap: Annotated[int, typer.Option(help="Bootstrap resamples over the FRFs (0: none).")] = 0,
    correct_estimator: Annotated[
        bool,
        typer.Option(
            "--correct-estimator/--no-correct-estimator",
            help="Refit with each model seen through the Welch estimator as well (simulated FRFs against measured).",
        ),
    ] = True,
    drive_params: Annotated[
        str | None,
        typer.Option("--drive-params", help="Comma list of drive time constants to estimate beside the damping, "
                     "from the closed-loop chirps: torque_lag_s, delay_s, speed_filter_s, reference_filter_s."),
    ] = None,
) -> None:
    """Identify the damping (or any freed parameter) by fitting the model to the measured FRFs.

    With --drive-params the fit also estimates those time constants of M2's drive (docs/model.md), each with
    its 95 % interval and identifiability; identified.toml's [drive] then holds the identified ones, and the
    later stages (validate, tune, modal, sensitivity) close the loop through it.  Writes
    processed/NAME/model/identified.toml and fit.h5.
    """
    from pipeline.identify.campaign import parameter_rows
    from pipeline.identify.fit import misfit_band
    from pipeline.model.params import DAMPING_KEYS
    from pipeline.stages import fit as stage

    settings = stage.FitSettings(
        free=tuple(x.strip() for x in free.split(",")) if free else DAMPING_KEYS,
        tests=tuple(x.strip() for x in tests.split(",")) if tests else None,
        n_starts=starts,
        seed=seed,
        n_bootstrap=bootstrap,
        correct_estimator=correct_estimator,
        drive_params=tuple(x.strip() for x in drive_params.split(",") if x.strip()) if drive_params else (),
    )
    bar, report = progress_bar("fit")
    with bar:
        out = stage.run(CampaignStore.of_processed(processed_campaign), settings, report)
    if out.value is None:
        typer.echo(out.note)
        return
    res, path = out.value.result, out.written["identified"]
    rows = parameter_rows(out.value)
    typer.echo(to_table(rows, list(rows[0]), digits=4), nl=False)
    cols = ["test_id", "name", "bins", "rms_log_mag", "rms_phase_deg", "normalised_residual", "worst_peak_shift_pct",
            "systematic_misfit"]
    per = [p | {"systematic_misfit": misfit_band(p.get("misfit"))} for p in res.per_frf]
    typer.echo(to_table(per, cols, digits=4), nl=False)
    typer.echo(f"cost {res.cost:.6g} over {res.n_residuals} residuals, {res.n_evaluations} model evaluations")
    typer.echo(out.note)
    for tid, notes in out.warnings.items():
        for note in notes:
            typer.echo(f"warning {tid}: {note}", err=True)
    typer.echo(f"wrote {path}")


def steps(
    processed_campaign: Annotated[Path, typer.Argument(help="Processed campaign, e.g. processed/demo.")],
    settling_band: Annotated[float, typer.Option(help="Settling band, a fraction of the step.")] = 0.02,
) -> None:
    """Step metrics (rise, settling, overshoot, peak; disturbance peak and recovery) -> processed/NAME/steps.json."""
    from pipeline.stages import steps as stage

    out = stage.run(CampaignStore.of_processed(processed_campaign), stage.StepsSettings(settling_band))
    if out.value is not None:
        for tid, r in out.value["tests"].items():
            s = r["signals"]["w6"]
            typer.echo(
                f"{tid}: w6 rise {s['rise_time']} s, settling {s['settling_time']} s, overshoot "
                f"{s['overshoot_pct']:.3g} %, peak {s['peak']:.4g} at {s['peak_time']:.4g} s"
            )
            if "disturbance" in r:
                d = r["disturbance"]
                typer.echo(
                    f"    disturbance: peak deviation {d['peak_deviation']:.4g} rad/s "
                    f"({d['peak_deviation_pct']:.3g} %) at {d['peak_time']:.4g} s, recovered after "
                    f"{d['recovery_time']} s"
                )
    raise typer.Exit(report_stage(out, per_test=False))


def validate(
    processed_campaign: Annotated[Path, typer.Argument(help="Processed campaign, e.g. processed/demo.")],
    params: Annotated[
        Path | None,
        typer.Option(
            "--params",
            help="Bench parameter TOML; default the campaign's "
            "model/identified.toml, else its bench.toml, else Table 1.",
        ),
    ] = None,
    requirements: Annotated[
        Path | None, typer.Option("--requirements", help="Requirements TOML (Table 2 keys).")
    ] = None,
    drive: DRIVE = None,
) -> None:
    """Measured against the model: FRF errors, Table 2 on the measured FRFs, steps, linearity findings.

    Writes processed/NAME/validation.h5.  Exit code 0 when every requirement passed and every test was
    validated, 1 otherwise.
    """
    from pipeline.stages import validate as stage

    bar, report = progress_bar("validate")
    with bar:
        report("comparing the tests with the model", 0, 0)
        outcome = stage.run(CampaignStore.of_processed(processed_campaign),
                            stage.ValidateSettings(params, requirements, drive), report)
    v, out = outcome.value, outcome.written["validation"]
    _print_validation(v)
    typer.echo(f"wrote {out}")
    raise typer.Exit(0 if v.passed and not v.failed else 1)


def _print_validation(v: Any) -> None:
    """A validation's tables (FRF errors, requirements, steps), findings, failures and verdict line."""
    typer.echo(f"model: {v.params_source}")
    if v.frf:
        typer.echo("FRFs, measured against the model inside the validity band:")
        cols = ["test_id", "name", "band_low_hz", "band_high_hz", "mag_db_worst", "mag_db_rms", "phase_deg_worst",
                "phase_deg_rms", "mag_db_rms_est", "phase_deg_rms_est"]
        typer.echo(to_table(v.frf, cols, digits=4), nl=False)
    if v.requirements:
        typer.echo("requirements (measured where the band holds them, else the model):")
        cols = ["gears", "metric", "kind", "limit", "model", "model_as_estimated", "measured", "source", "passed"]
        typer.echo(to_table(v.requirements, cols, digits=4), nl=False)
    if v.steps:
        typer.echo("steps, measured against simulated:")
        typer.echo(
            to_table(v.steps, ["test_id", "response", "metric", "measured", "simulated", "difference"], digits=4),
            nl=False,
        )
        typer.echo(to_table(v.step_errors, ["test_id", "rms_error_rad_s", "rms_error_pct_of_step"], digits=4), nl=False)
    for f in v.findings:
        typer.echo(f"{f['severity']:<8} {f['test_id']}: {f['message']}")
    for tid, err in v.failed.items():
        typer.echo(f"FAILED  {tid:<24} {err}", err=True)
    typer.echo(
        "every requirement passed"
        if v.passed
        else "REQUIREMENTS FAILED: "
        + ", ".join(sorted({f"{r['metric']} ({r['gears']})" for r in v.requirements if not r["passed"]}))
    )


def report(
    processed_campaign: Annotated[Path, typer.Argument(help="Processed campaign, e.g. processed/demo.")],
    out: Annotated[Path | None, typer.Option(help="Output folder; default reports/NAME.")] = None,
) -> None:
    """The campaign's report: reports/NAME/index.html (self-contained, SVG figures) and report.pdf."""
    from pipeline.stages import report as stage

    store = CampaignStore.of_processed(processed_campaign, out)
    require_output_folder(store.report, "--out")               # before the figures are drawn, not after
    bar, progress = progress_bar("report")
    with bar:
        r = stage.run(store, None, progress).value
    typer.echo(f"{len(r.sections)} sections, {r.figures} figures, {r.pages} PDF pages")
    typer.echo(f"wrote {r.pdf}")
    typer.echo(f"wrote {r.html}")

