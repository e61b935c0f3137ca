"""The ``benchcal`` command line (typer): parses arguments, calls the library, prints or writes results.

Every :class:`~pipeline.errors.BenchcalError` and every usage error becomes one line on stderr
(``error: ...``) and exit code 2; nothing prints a traceback for bad input.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Callable, Iterator
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import typer

try:  # typer >= 0.20 vendors its own click
    from typer._click import exceptions as _cx
except ImportError:  # pragma: no cover - older typer on plain click
    from click import exceptions as _cx  # type: ignore[no-redef]

from pipeline import __version__
from pipeline.errors import BenchcalError, ConfigError
from pipeline.io.atomic import write_text_atomic
from pipeline.io.campaign import CampaignStore
from pipeline.io.manifest import MANIFEST_NAME, require_campaign_folders, require_output_folder
from pipeline.io.tables import columns_csv, to_csv, to_json, to_table
from pipeline.model.params import TABLE3, Gains, GearPair
from pipeline.stages.base import StageOutcome

app = typer.Typer(
    name="benchcal",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
    help="Identify a transmission HiL bench's driveline model and calibrate its M2 speed-controller gains.",
)
model_app = typer.Typer(no_args_is_help=True, help="The 6-DOF bench model: modes, FRFs, requirement metrics.")
app.add_typer(model_app, name="model")
hil_app = typer.Typer(no_args_is_help=True, help="HiL software models: engine and vehicle in the loop with the bench.")
app.add_typer(hil_app, name="hil")


@app.callback()
def _root(
    follow_symlinks: Annotated[
        bool, typer.Option("--follow-symlinks", help="Read logs, manifests, parameter files and campaign folders that "
                           "are symlinks resolving outside their campaign (refused by default).")
    ] = False,
) -> None:
    """Identify a transmission HiL bench's driveline model and calibrate its M2 speed-controller gains."""
    if follow_symlinks:
        from pipeline.io.guard import set_follow_symlinks

        set_follow_symlinks(True)


#: Options that make sense only above zero (``pos``) or at zero and above (``nonneg``); every float option is
#: also refused when it is NaN or infinite (:func:`_checked_options`).
OPTION_SIGNS: dict[str, str] = {
    "--duration": "pos", "--rate": "pos", "--drive-rate": "pos", "--budget": "pos", "--max-gap": "pos",
    "--dask-timeout": "pos", "--drift-threshold": "pos", "--max-rel-error": "pos", "--tf": "pos",
    "--jobs": "pos", "--starts": "pos", "--fit-starts": "pos", "--max-pairs": "pos", "--points": "pos",
    "--jitter-us": "nonneg", "--stamp-jitter-us": "nonneg", "--backlash": "nonneg", "--kp": "nonneg",
    "--ki": "nonneg", "--kd": "nonneg", "--bootstrap": "nonneg", "--seed": "nonneg", "--lpm-order": "nonneg",
    "--drop": "nonneg",
}


def _checked_options(command: Any) -> None:
    """Give every numeric option of ``command`` (and its subcommands) the checks of :data:`OPTION_SIGNS`."""
    import math

    try:
        from typer._click import types as click_types
    except ImportError:  # pragma: no cover - older typer on plain click
        from click import types as click_types  # type: ignore[no-redef]

    def wrap(param: Any) -> None:
        inner = param.callback
        name = max(param.opts, key=len) if param.opts else param.name
        sign = OPTION_SIGNS.get(name)

        def check(ctx: Any, p: Any, value: Any) -> Any:
            for v in value if isinstance(value, list | tuple) else [value]:
                if isinstance(v, float) and not math.isfinite(v):
                    msg = f"{name}: expected a finite number, got {v}"
                    raise ConfigError(msg)
                if sign == "pos" and isinstance(v, int | float) and not v > 0:
                    msg = f"{name}: expected a number > 0, got {v:g}"
                    raise ConfigError(msg)
                if sign == "nonneg" and isinstance(v, int | float) and v < 0:
                    msg = f"{name}: expected a number >= 0, got {v:g}"
                    raise ConfigError(msg)
            return inner(ctx, p, value) if inner else value

        param.callback = check

    for param in getattr(command, "params", []):
        if isinstance(param.type, click_types.FloatParamType | click_types.IntParamType):
            wrap(param)
    for sub in getattr(command, "commands", {}).values():
        _checked_options(sub)


class Loop(StrEnum):
    """Which system to analyse."""

    open = "open"
    closed = "closed"


class Response(StrEnum):
    """Which FRFs to evaluate."""

    ol = "ol"
    rst = "rst"
    dr = "dr"


class TableFormat(StrEnum):
    """Output format of tables."""

    table = "table"
    csv = "csv"
    json = "json"


class ReportFormat(StrEnum):
    """Output format of reports."""

    table = "table"
    json = "json"


class Estimator(StrEnum):
    """FRF estimator: H1, H2, Hv (Welch) or lpm (local polynomial method on the full record)."""

    H1 = "H1"
    H2 = "H2"
    Hv = "Hv"
    lpm = "lpm"


class TuneMode(StrEnum):
    """Tuning mode: one pair, one gain set for all pairs, or a gain set per pair."""

    single = "single"
    robust = "robust"
    scheduled = "scheduled"


class Maneuver(StrEnum):
    """A HiL manoeuvre of Sect. 2.2."""

    start_up = "start-up"
    tip_in = "tip-in"
    tip_out = "tip-out"
    run_up = "run-up"
    coast_down = "coast-down"
    engine_start = "engine-start"
    engine_stop = "engine-stop"


G1 = Annotated[str, typer.Option("--g1", help="DCT gear: 1-6 or R.")]
G2 = Annotated[str, typer.Option("--g2", help="MT gear: 1-6 or R.")]
KP = Annotated[float, typer.Option("--kp", help="Proportional gain Kp [N m/(rad/s)] (default: Table 3).")]
KI = Annotated[float, typer.Option("--ki", help="Integral gain Ki [N m/rad].")]
KD = Annotated[float, typer.Option("--kd", help="Derivative gain Kd [N m/(rad/s^2)].")]
TF = Annotated[float, typer.Option("--tf", help="Derivative filter time constant tF [s].")]
PARAMS = Annotated[Path | None, typer.Option("--params", help="Bench parameter TOML (Table 1 keys); default Table 1.")]


@app.command()
def version() -> None:
    """Print the benchcal version."""
    typer.echo(__version__)


class LogFormat(StrEnum):
    """Raw log file format."""

    mcap = "mcap"
    hdf5 = "hdf5"
    csv = "csv"
    tdms = "tdms"


class Encoding(StrEnum):
    """MCAP message encoding."""

    json = "json"
    protobuf = "protobuf"


@app.command()
def synth(
    folder: Annotated[Path, typer.Argument(help="Campaign folder to create, e.g. raw/demo.")],
    params: PARAMS = None,
    seed: Annotated[int, typer.Option(help="Seed of every random effect (noise, jitter, drops).")] = 0,
    fmt: Annotated[LogFormat, typer.Option("--format", help="Log file format.")] = LogFormat.mcap,
    encoding: Annotated[
        Encoding, typer.Option(help="MCAP message encoding (JSON with a JSON schema, or protobuf).")
    ] = Encoding.json,
    duration: Annotated[float, typer.Option(help="Duration of each chirp test [s].")] = 60.0,
    rate: Annotated[
        float, typer.Option(help="DAQ (and simulation) sample rate [Hz]; the drive logs at 1 kHz.")
    ] = 10_000.0,
    backlash: Annotated[float, typer.Option(help="Total angular clearance of the MT stage [rad] (0: linear).")] = 0.0,
    drive_rate: Annotated[
        float, typer.Option("--drive-rate", help="Drive (CAN) sample rate [Hz]; must divide --rate.")
    ] = 1000.0,
    quadrature: Annotated[
        int, typer.Option(help="Edges counted per pulse of the square-wave encoders EM1 and EM2 (1, 2 or 4).")
    ] = 4,
    jitter_us: Annotated[float, typer.Option("--jitter-us", help="RMS latency of the CAN arrival stamps [us].")] = 20.0,
    drop: Annotated[float, typer.Option(help="Fraction of drive messages lost (0 to <1).")] = 0.0,
    stamp_jitter_us: Annotated[
        float, typer.Option("--stamp-jitter-us", help="RMS noise on the drive's own sample stamps [us].")
    ] = 0.0,
    clock_ppm: Annotated[
        float, typer.Option("--clock-ppm", help="Rate offset of the drive's clock from the DAQ's [ppm].")
    ] = 0.0,
    reference_on_daq: Annotated[
        bool, typer.Option("--reference-on-daq", help="Log the speed reference on the DAQ, not the drive topic.")
    ] = False,
    torque_volts: Annotated[
        bool, typer.Option("--torque-volts", help="Log the torque meters as ADC volts (scale and offset in the map).")
    ] = False,
    date: Annotated[
        str | None, typer.Option("--date", help="The campaign's date in its manifest (ISO 8601, e.g. 2026-12-16).")
    ] = None,
    plan: Annotated[
        Path | None,
        typer.Option("--plan", help="Simulate this plan's tests (benchcal plan) with its sensors, not the paper's "
                     "programme (--duration then does not apply)."),
    ] = None,
    force: Annotated[bool, typer.Option("--force", help="Replace an existing campaign.")] = False,
) -> None:
    """Write a synthetic campaign: the paper's test programme (or a plan's) simulated and logged as the bench would."""
    from pipeline.stages.synth import synth_campaign

    plan_doc = None
    if plan is not None:
        from pipeline.io.planfile import load_plan

        plan_doc = load_plan(plan)

    bar, report = _progress_bar("synth")
    with bar:
        result = synth_campaign(
            folder,
            params_file=params,
            seed=seed,
            fmt=fmt.value,
            encoding=encoding.value,
            duration=duration,
            rate=rate,
            backlash=backlash,
            force=force,
            progress=report,
            drive_rate=drive_rate,
            quadrature=quadrature,
            jitter_ns=1e3 * jitter_us,
            drop_fraction=drop,
            stamp_jitter_ns=1e3 * stamp_jitter_us,
            drive_clock_ppm=clock_ppm,
            reference_on_daq=reference_on_daq,
            torque_volts=torque_volts,
            date=date,
            plan=plan_doc,
            plan_name=str(plan) if plan is not None else "synth",
        )
    for f in result.files:
        typer.echo(f"wrote {f}")
    typer.echo(f"wrote {result.manifest}")


@app.command("plan")
def plan_cmd(
    out: Annotated[Path, typer.Argument(help="The plan file to write (TOML), e.g. plan.toml.")] = Path("plan.toml"),
    params: PARAMS = None,
    pairs: Annotated[str, typer.Option("--pairs", help="Gear pairs the lab can run: 'all' or e.g. 3:4,5:5.")] = "all",
    kinds: Annotated[
        str, typer.Option("--kinds", help="Chirp kinds to choose from (comma list).")
    ] = "ol_chirp,rst_chirp,dr_chirp",
    budget: Annotated[float, typer.Option("--budget", help="Test time the lab has [s].")] = 600.0,
    duration: Annotated[float, typer.Option("--duration", help="Duration of each chirp test [s].")] = 60.0,
    max_pairs: Annotated[
        int | None, typer.Option("--max-pairs", help="Gear pairs the plan may use at most (default: any).")
    ] = None,
    noise: Annotated[
        list[str] | None,
        typer.Option("--noise", help="A sensor's noise, repeatable: T1=0.05 / T6=0.05 (torque meter, N m rms), "
                     "w1=1024 / w3=9600 / w6=4096 (encoder pulses per revolution).  Default: the bench's sensors."),
    ] = None,
    kp: Annotated[float | None, typer.Option("--kp", help="The drive's Kp for the closed-loop tests.")] = None,
    ki: Annotated[float | None, typer.Option("--ki", help="The drive's Ki [N m/rad].")] = None,
    kd: Annotated[float | None, typer.Option("--kd", help="The drive's Kd [N m/(rad/s^2)].")] = None,
    tf: Annotated[float | None, typer.Option("--tf", help="The drive's derivative filter tF [s].")] = None,
) -> None:
    """Plan a campaign: which chirp tests identify which damping coefficients, and how well, before the bench is booked.

    From the bench's parameters and sensors it predicts each candidate test's FRFs, coherence and valid band,
    and the fit's intervals from their Fisher information; it chooses tests greedily within the budget and
    writes them as campaign.toml test entries (run them with 'benchcal synth FOLDER --plan PLAN').  It says
    which coefficients no test can identify and why.  Method: docs/plan.md.
    """
    from pipeline.model.params import Gains
    from pipeline.stages.plan import parse_noise, parse_pairs, plan_campaign

    gains = Gains(**{k: v for k, v in (("kp", kp), ("ki", ki), ("kd", kd), ("tf", tf)) if v is not None})
    bar, report = _progress_bar("plan")
    with bar:
        res = plan_campaign(out, params_file=params, pairs=parse_pairs(pairs),
                            kinds=[k.strip() for k in kinds.split(",") if k.strip()], budget_s=budget,
                            duration_s=duration, max_pairs=max_pairs, noise=parse_noise(noise or []), gains=gains,
                            progress=report)
    _print_plan(res.document)
    typer.echo(f"wrote {res.path}")


def _print_plan(doc: dict[str, Any]) -> None:
    p = doc["plan"]
    typer.echo(f"{p['tests']} test(s), {p['duration_s']:g} s of {p['budget_s']:g} s, from {p['candidates']} candidates")
    for t in doc["tests"]:
        e = t["expected"]
        bands = ", ".join(f"{n} {f['valid_from_hz']:.3g}-{f['valid_to_hz']:.3g} Hz" for n, f in e["frfs"].items())
        typer.echo(f"  {t['id']:<16} {t['duration_s']:g} s, preload {e['preload_T1_Nm']:g} N m; valid: {bands}")
    typer.echo(f"identifiable: {p['identifiable']} of {len(doc['predicted'])} "
               f"({p['reachable']} by the plan or every candidate together)")
    for r in doc["predicted"]:
        note = (f" (marginal: a tenfold change raises the cost by {r['cost_rise_tenfold_pct']:.3g} %, near the "
                "fit's 5 %; the campaign's noise decides)") if r["marginal"] else ""
        if r["identifiable"]:
            typer.echo(f"  {r['parameter']:<6} 95 % interval x/÷ {r['ci95_factor']:.4g} "
                       f"(width {100 * r['ci95_relative_width']:.3g} % of the value){note}")
        else:
            typer.echo(f"  {r['parameter']:<6} not identifiable{note}: {r['reason']}")


class _NoBar:
    """What a progress bar offers, doing nothing: stderr is not a terminal (and rich need not be imported)."""

    def __enter__(self) -> _NoBar:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def add_task(self, *args: Any, **kwargs: Any) -> int:
        return 0

    def update(self, *args: Any, **kwargs: Any) -> None:
        return None


def _progress_bar(label: str) -> tuple[Any, Callable[[str, int, int], None]]:
    """A rich progress bar on stderr (none when stderr is not a terminal) and its (item, done, total) callback."""
    if not sys.stderr.isatty():
        return _NoBar(), lambda name, done, total: None
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    columns = (
        TextColumn(label + " {task.description:<18}"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total}"),
        TimeElapsedColumn(),
    )
    # no refresh thread: a stage forks workers (pipeline.parallel) only where no other thread runs, so the bar
    # is redrawn at each progress call instead
    bar = Progress(*columns, transient=True, disable=not sys.stderr.isatty(), auto_refresh=False)
    task = bar.add_task("", total=None)

    def report(name: str, done: int, total: int) -> None:
        bar.update(task, description=name, completed=done, total=total, refresh=True)

    return bar, report


def _label(test_id: str) -> str:
    """A test id as printed: as it is when printable and short, else quoted and cut (one line whatever it holds)."""
    return test_id if test_id.isprintable() and len(test_id) <= 64 else repr(test_id[:64])


def _one_line(text: str) -> str:
    return text.replace("\n", "\\n")


def _report_stage(out: StageOutcome, *, per_test: bool = True) -> int:
    """Print a stage's outcome, a line per test; the exit code (1 when a test failed)."""
    for tid, notes in out.warnings.items():
        for note in notes:
            typer.echo(f"warning {tid}: {note}", err=True)
    if per_test:
        for tid, path in out.written.items():
            typer.echo(f"ok      {_label(tid):<24} {path}")
        for tid in out.skipped:
            typer.echo(f"skipped {_label(tid):<24} (not a kind this stage handles)")
    for tid, err in out.failed.items():
        typer.echo(f"FAILED  {_label(tid):<24} {_one_line(err)}", err=True)
    return 1 if out.failed else 0


@app.command()
def inspect(
    file: Annotated[Path, typer.Argument(help="A log file: MCAP, HDF5, CSV or MDF4.")],
    fmt: Annotated[ReportFormat, typer.Option("--format", help="Output format.")] = ReportFormat.table,
) -> None:
    """List what a log holds, to write a channel map: topics or groups, fields, units, counts, rates."""
    import warnings

    from pipeline.io.inspect_text import inspect_lines
    from pipeline.io.logs import LogWarning, inspect_log

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", LogWarning)
        info = inspect_log(file)
    if fmt is ReportFormat.json:
        typer.echo(to_json(info), nl=False)
        return
    lines = inspect_lines(info)
    typer.echo(lines[0])
    for w in info.get("warnings", []):
        typer.echo(f"warning: {w}", err=True)
    for line in lines[1:]:
        typer.echo(line)


@app.command()
def ingest(
    campaign: Annotated[Path, typer.Argument(help="Campaign folder, e.g. raw/demo.")],
    processed: Annotated[Path, typer.Option(help="Root of the processed store.")] = Path("processed"),
    max_gap: Annotated[float, typer.Option(help="Longest gap allowed in a channel [sample intervals].")] = 5.0,
) -> None:
    """Read every test's log through the channel map into SI signals on one time base (processed/NAME/tests)."""
    from pipeline.signals.ingest import IngestSettings
    from pipeline.stages import ingest as stage

    bar, report = _progress_bar("ingest")
    with bar:
        out = stage.run(CampaignStore.at(campaign, processed), IngestSettings(max_gap=max_gap), report)
    raise typer.Exit(_report_stage(out))


@app.command()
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
    bar, report = _progress_bar("frf")
    with bar:
        out = stage.run(CampaignStore.of_processed(processed_campaign), stage.FrfStageSettings(settings), report)
    raise typer.Exit(_report_stage(out))


@app.command()
def fit(
    processed_campaign: Annotated[Path, typer.Argument(help="Processed campaign with FRFs, e.g. processed/demo.")],
    free: Annotated[
        str | None, typer.Option(help="Comma list of Table 1 parameters to fit; default the damping set.")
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
) -> None:
    """Identify the damping (or any freed parameter) by fitting the model to the measured FRFs.

    Writes processed/NAME/model/identified.toml and fit.h5.
    """
    from pipeline.identify.campaign import parameter_rows
    from pipeline.model.params import DAMPING_KEYS
    from pipeline.stages import fit as stage

    settings = stage.FitSettings(
        free=tuple(x.strip() for x in free.split(",")) if free else DAMPING_KEYS,
        tests=tuple(x.strip() for x in tests.split(",")) if tests else None,
        n_starts=starts,
        seed=seed,
        n_bootstrap=bootstrap,
        correct_estimator=correct_estimator,
    )
    out = stage.run(CampaignStore.of_processed(processed_campaign), settings)
    if out.value is None:
        typer.echo(out.note)
        return
    res, path = out.value.result, out.written["identified"]
    rows = parameter_rows(out.value)
    typer.echo(to_table(rows, list(rows[0]), digits=4), nl=False)
    cols = ["test_id", "name", "bins", "rms_log_mag", "rms_phase_deg", "normalised_residual", "worst_peak_shift_pct"]
    typer.echo(to_table(res.per_frf, cols, digits=4), nl=False)
    typer.echo(f"cost {res.cost:.6g} over {res.n_residuals} residuals, {res.n_evaluations} model evaluations")
    typer.echo(f"wrote {path}")


@app.command()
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
    raise typer.Exit(_report_stage(out, per_test=False))


@app.command()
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
) -> None:
    """Measured against the model: FRF errors, Table 2 on the measured FRFs, steps, linearity findings.

    Writes processed/NAME/validation.h5.  Exit code 0 when every requirement passed and every test was
    validated, 1 otherwise.
    """
    from pipeline.stages import validate as stage

    outcome = stage.run(CampaignStore.of_processed(processed_campaign), stage.ValidateSettings(params, requirements))
    v, out = outcome.value, outcome.written["validation"]
    typer.echo(f"model: {v.params_source}")
    if v.frf:
        typer.echo("FRFs, measured against the model inside the validity band:")
        typer.echo(
            to_table(
                v.frf,
                [
                    "test_id",
                    "name",
                    "band_low_hz",
                    "band_high_hz",
                    "mag_db_worst",
                    "mag_db_rms",
                    "phase_deg_worst",
                    "phase_deg_rms",
                    "mag_db_rms_est",
                    "phase_deg_rms_est",
                ],
                digits=4,
            ),
            nl=False,
        )
    if v.requirements:
        typer.echo("requirements (measured where the band holds them, else the model):")
        typer.echo(
            to_table(
                v.requirements,
                ["gears", "metric", "kind", "limit", "model", "model_as_estimated", "measured", "source", "passed"],
                digits=4,
            ),
            nl=False,
        )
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
    typer.echo(f"wrote {out}")
    raise typer.Exit(0 if v.passed and not v.failed else 1)


@app.command()
def report(
    processed_campaign: Annotated[Path, typer.Argument(help="Processed campaign, e.g. processed/demo.")],
    out: Annotated[Path | None, typer.Option(help="Output folder; default reports/NAME.")] = None,
) -> None:
    """The campaign's report: reports/NAME/index.html (self-contained, SVG figures) and report.pdf."""
    from pipeline.stages import report as stage

    store = CampaignStore.of_processed(processed_campaign, out)
    require_output_folder(store.report, "--out")               # before the figures are drawn, not after
    bar, progress = _progress_bar("report")
    with bar:
        r = stage.run(store, None, progress).value
    typer.echo(f"{len(r.sections)} sections, {r.figures} figures, {r.pages} PDF pages")
    typer.echo(f"wrote {r.pdf}")
    typer.echo(f"wrote {r.html}")


@app.command("run")
def run_cmd(
    campaigns: Annotated[list[Path], typer.Argument(help="Raw campaign folders, e.g. raw/demo raw/other.")],
    processed: Annotated[Path, typer.Option(help="Root of the processed store.")] = Path("processed"),
    reports: Annotated[Path, typer.Option(help="Root of the reports.")] = Path("reports"),
    jobs: Annotated[int, typer.Option("--jobs", min=1, help="Campaigns run in parallel (local processes).")] = 1,
    dask: Annotated[
        str | None,
        typer.Option("--dask", help="Run the campaigns on this Dask scheduler (tcp://HOST:PORT or a scheduler file)."),
    ] = None,
    dask_timeout: Annotated[
        float, typer.Option("--dask-timeout", help="Seconds to wait for the Dask scheduler to answer.")
    ] = 10.0,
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
    fail_on_drift: Annotated[
        bool, typer.Option("--fail-on-drift", help="Exit 4 when the index flags a drift (and nothing else failed).")
    ] = False,
) -> None:
    """Raw logs to report for each campaign: ingest, frf, steps, fit, modal, sensitivity, tune, validate, report.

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
        requirements=requirements, tune_mode=tune_mode.value, fit_starts=fit_starts, tune_workers=None
    )
    stages = tuple(x.strip() for x in only.split(",") if x.strip()) if only else None
    bar, _ = _progress_bar("run")

    def stage_progress(stage: str) -> Callable[[str, int, int], None]:
        task = bar.add_task(stage, total=None)
        return lambda name, done, total: bar.update(task, description=f"{stage}: {name}", completed=done, total=total)

    def done(r: Any) -> None:  # a runner.execute.CampaignResult
        for w in r.warnings:
            typer.echo(f"warning {r.campaign}: {w}", err=True)
        typer.echo(f"{r.campaign}: " + (r.error or ("ok" if r.ok else "finished with failures")), err=not r.ok)

    with _unwind_on_sigterm(), bar:
        results = run_campaigns(campaigns, processed, reports, settings, force=force, only=stages, jobs=jobs,
                                dask=dask, dask_timeout=dask_timeout, stage_progress=stage_progress,
                                on_done=done)
    typer.echo(to_table(summary_rows(results), ["campaign", "stage", "status", "seconds", "note"], digits=3), nl=False)
    for line in failure_lines(results):
        typer.echo(line, err=True)
    if all(r.nothing_to_do for r in results):
        typer.echo("nothing to do: every stage is up to date")
    raise typer.Exit(_finish_run(results, campaigns, processed, reports, fail_on_drift=fail_on_drift))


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
        if store.has_report() and not r.error:
            typer.echo(f"report: {store.html_path}")
        if not r.error:
            unmet += [f"{r.campaign}: {v}" for v in _verdict(store)]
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

    bar, progress = _progress_bar("index")
    with bar:
        res = build_index(processed, out, reports=reports, reference=reference, threshold=threshold,
                          progress=progress)
    typer.echo(f"index: {res.files[0]} ({len(res.rows)} campaigns, reference {res.reference}); "
               f"{', '.join(p.name for p in res.files[1:])} beside it")
    for folder, why in res.unreadable:
        typer.echo(f"unreadable {folder}: {_one_line(why)} (left out of the index)", err=True)
    lines = [f"{c}: {name} changed by z = {z:+.1f} against {res.reference}" for c, name, z in res.flags]
    for line in lines:
        typer.echo(f"drift: {line}", err=True)
    if res.unreadable:
        lines.append("unreadable")
    return lines


@app.command("index")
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


def _verdict(store: CampaignStore) -> list[str]:
    """What a processed campaign does not meet: the validation's requirements, and the calibration's pairs."""
    out = []
    val = store.load_validation()
    if val is not None and not val.get("passed", True):
        bad = sorted({r["metric"] for r in val.get("requirements", []) if not r.get("passed", True)})
        out.append("requirements with the drive's gains: " + ", ".join(bad))
    tuning = store.load_tuning()
    if tuning is not None and not tuning.get("feasible", True):
        failing = [p for p, w in tuning["worst_margin"].items() if w is not None and w < 0]
        out.append("no calibrated gain set passes " + ", ".join(failing))
    return out


GEARS = Annotated[str | None, typer.Option("--gears", help="'all', or g1:g2 pairs such as 5:5,3:4.")]


@app.command()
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


@app.command()
def sensitivity(
    params: PARAMS = None,
    out: Annotated[Path, typer.Option(help="Folder for the figures and sensitivity.json.")] = Path(
        "reports/sensitivity"
    ),
) -> None:
    """Families of G4_RST, G6_RST, G4_DR, G6_DR against g1, g2, Kp, Ki, Kd and tF (Fig. 18-23) with their metrics."""
    from pipeline.model.requirements import METRICS
    from pipeline.stages import sensitivity as stage

    doc, _ = stage.analyse(params, out)
    for parameter, d in doc.items():
        rows = [{"value": v, **{k: d[k][i] for k in METRICS}} for i, v in enumerate(d["values"])]
        typer.echo(f"{parameter}:")
        typer.echo(to_table(rows, ["value", *METRICS], digits=4), nl=False)
    typer.echo(f"wrote {out}")


@app.command("tune")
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
    dask: Annotated[str | None, typer.Option("--dask", help="Dask scheduler address or scheduler file.")] = None,
    dask_timeout: Annotated[
        float, typer.Option("--dask-timeout", help="Seconds to wait for the Dask scheduler to answer.")
    ] = 10.0,
    jobs: Annotated[int | None, typer.Option("--jobs", help="Local worker processes (default: all CPUs).")] = None,
    out: Annotated[Path, typer.Option(help="Folder for tuning.json, gains.csv/json and the map.")] = Path(
        "reports/tuning"
    ),
    fmt: Annotated[ReportFormat, typer.Option("--format", help="Output format.")] = ReportFormat.table,
) -> None:
    """Brute-force PID calibration over a gain grid with local refinement, per gear pair and per drive gain set.

    Prints every pair's best (feasible or not, its binding requirement, what no grid set can meet), the gain
    sets chosen and which pair uses which, and the time-domain check (Fig. 24).  Exit code 0 when every pair
    passes with its set, 1 when some pair does not (the verdict), 2 for bad input.
    """
    from pipeline.runner.parallel import dask_evaluator, process_evaluator
    from pipeline.stages import tune as stage
    from pipeline.tune.analysis import parse_gears
    from pipeline.tune.calibration import gain_table

    settings = stage.TuneSettings(
        mode=mode.value,
        gears=tuple(parse_gears(gears)) if gears else None,
        requirements_file=requirements,
        grid_file=grid,
        evaluator=dask_evaluator(dask, dask_timeout) if dask else process_evaluator(jobs),
        max_sets=max_sets,
        widen=widen,
        fit_file=fit,
        draws=draws,
        worst_case=worst_case,
    )
    bar, report = _progress_bar("tune")
    with bar:
        cal, files = stage.analyse(params, settings, out, progress=report)
    res, doc = cal.result, cal.doc
    if fmt is ReportFormat.json:
        typer.echo(to_json(doc), nl=False)
        raise typer.Exit(0 if res.feasible else 1)
    _print_tuning(doc, gain_table(doc))
    for line in [*res.notes, *res.edges]:
        typer.echo(f"note: {line}", err=True)
    passing = sum(w >= 0 for w in res.worst_margin.values())
    typer.echo(f"{passing} of {len(res.pairs)} gear pairs pass with {len(res.sets)} gain set(s); "
               f"{len(res.feasible_pairs)} can pass at all, and passing all of those needs {res.cover_size} set(s)"
               f" ({res.cover_method})")
    typer.echo(f"wrote {files[0].parent}")
    raise typer.Exit(0 if res.feasible else 1)


def _print_tuning(doc: dict[str, Any], rows: list[dict[str, Any]]) -> None:
    """The gain sets, then one row per pair: its set, margins, its best alone, and what it cannot meet."""
    for s in doc["sets"]:
        passes = [p for p in s["pairs"] if doc["worst_margin"][p] >= 0.0]
        typer.echo(f"set {s['set']}: Kp {s['kp']:.4g} N m/(rad/s)  Ki {s['ki']:.4g} N m/rad  Kd {s['kd']:.4g} "
                   f"N m/(rad/s^2)  tF {s['tf']:.4g} s  -> passes {', '.join(passes) or 'no pair'}"
                   + (f" (serves {len(s['pairs'])} pairs)" if len(s["pairs"]) > len(passes) else ""))
    best = {b["pair"]: b for b in doc["per_pair"]}
    table = []
    for r in rows:
        b = best[r["pair"]]
        row = {"pair": r["pair"], "set": r["set"], "worst_margin": r["worst_margin"], "binding": r["binding"],
               "best_alone": b["best_worst_margin"], "feasible": "yes" if b["feasible"] else "no",
               "cannot_meet": ", ".join(f"{k} {v:+.3g}" for k, v in b["unreachable"].items())
               or ("-" if b["feasible"] else "not all at once")}
        if "p_pass" in r:
            row["p_pass"] = r["p_pass"]
        table.append(row)
    typer.echo(to_table(table, list(table[0]), digits=3), nl=False)
    for label, c in doc["time_domain_check"].items():
        w6, d = c["w6"], c["w6_disturbance"]
        typer.echo(
            f"time check {label} ({c['gears']}): overshoot {w6['overshoot_pct']:.3g} %, rise "
            f"{w6['rise_time']:.3g} s, settling {w6['settling_time']:.3g} s; T1 step: peak "
            f"{d['peak_deviation_pct']:.3g} %, rejected after {d['recovery_time']:.3g} s"
        )


@app.command()
def reproduce(
    params: PARAMS = None,
    out: Annotated[Path, typer.Option(help="Folder for the figures and the comparison table.")] = Path("reports/paper"),
) -> None:
    """The model's versions of Fig. 7-14 and 18-24 and its numbers beside every quantitative statement of the paper."""
    from pipeline.stages import reproduce as stage

    table = stage.analyse(params, out)
    typer.echo(to_table(table, ["quantity", "paper", "model", "difference", "verdict"], digits=4), nl=False)
    typer.echo(f"wrote {out}")


ENGINE = Annotated[
    str | None, typer.Option("--engine", help="Engine: gasoline, diesel, or a TOML file (docs/hil.md).")
]
VEHICLE = Annotated[str | None, typer.Option("--vehicle", help="Vehicle: midsize, or a TOML file (docs/hil.md).")]
LOSSES = Annotated[
    str | None, typer.Option("--losses", help="Driveline losses: wet-dct, none, or a TOML file (docs/hil.md).")
]


@hil_app.command("simulate")
def hil_simulate(
    maneuver: Annotated[Maneuver, typer.Option(help="The manoeuvre (Sect. 2.2).")],
    g1: G1 = "2",
    g2: G2 = "2",
    params: PARAMS = None,
    vehicle: VEHICLE = None,
    engine: ENGINE = None,
    losses: LOSSES = None,
    kp: KP = TABLE3.kp,
    ki: KI = TABLE3.ki,
    kd: KD = TABLE3.kd,
    tf: TF = TABLE3.tf,
    out: Annotated[Path, typer.Option(help="Campaign folder to add the test to (created if need be).")] = Path(
        "raw/hil"
    ),
    backlash: Annotated[float, typer.Option(help="Total angular clearance of the MT stage [rad].")] = 0.0,
    rate: Annotated[float, typer.Option(help="The HiL and drives' rate [Hz].")] = 1000.0,
    seed: Annotated[int, typer.Option(help="Seed of the sensor noise.")] = 0,
    force: Annotated[bool, typer.Option("--force", help="Replace a test of the same manoeuvre.")] = False,
) -> None:
    """Simulate a manoeuvre with the engine and vehicle models closing the loop; log it as a raw MCAP test."""
    from pipeline.stages.hil import hil_stage

    path, entry, summary = hil_stage(
        maneuver=maneuver.value,
        gears=GearPair(g1, g2),
        folder=out,
        params_file=params,
        vehicle=vehicle,
        engine=engine,
        losses=losses,
        gains=Gains(kp, ki, kd, tf),
        backlash=backlash,
        rate=rate,
        seed=seed,
        force=force,
    )
    typer.echo(f"{entry['maneuver']} ({entry['engine_kind']}, gears {entry['g1']}:{entry['g2']}): {entry['notes']}")
    typer.echo(f"  {summary}")
    typer.echo(f"wrote {path}; manifest {out / MANIFEST_NAME}")


@hil_app.command("preset")
def hil_preset(
    name: Annotated[str, typer.Argument(help="gasoline, diesel (engines), midsize (vehicle), wet-dct, none (losses).")],
) -> None:
    """Print a shipped preset file, to copy and edit (benchcal hil preset diesel > my-engine.toml)."""
    from pipeline.io.hilpresets import PRESETS, preset_text

    names = [n for kind in PRESETS.values() for n in kind]
    if name not in names:
        msg = f"preset: expected one of {', '.join(names)}, got {name!r}"
        raise ConfigError(msg)
    typer.echo(preset_text(name), nl=False)


@hil_app.command("compare")
def hil_compare(
    processed_campaign: Annotated[Path, typer.Argument(help="Processed campaign, e.g. processed/demo (after tune).")],
    maneuvers: Annotated[
        str, typer.Option(help="Comma-separated manoeuvres to run with each gain set.")
    ] = "tip-in,tip-out",
    engine: ENGINE = None,
    vehicle: VEHICLE = None,
    losses: LOSSES = None,
) -> None:
    """HiL manoeuvres with the gains the drive ran and the recommended ones, per closed-loop gear pair.

    Reads processed/NAME/tuning/tuning.json and the campaign's model; writes processed/NAME/hil
    (hil_compare.json, .csv and .h5), which the report shows.
    """
    from pipeline.stages import hil_compare as stage

    settings = stage.HilCompareSettings(tuple(m.strip() for m in maneuvers.split(",") if m.strip()), engine, vehicle,
                                        losses)
    bar, progress = _progress_bar("hil compare")
    with bar:
        out = stage.run(CampaignStore.of_processed(processed_campaign), settings, progress)
    if not out.value:
        typer.echo(out.note)
        return
    typer.echo(to_table(out.value, ["pair", "maneuver", "gains", "kp", "ki", "speed_error_rms", "speed_error_max",
                                    "shuffle_ptp", "shuffle_freq", "shuffle_damping", "peak_SA1", "peak_MT"],
                        digits=4), nl=False)
    typer.echo("speed errors [rad/s at M2], shuffle of T6 (peak-to-peak [N m], [Hz], damping ratio), peaks [N m]")
    for p in out.written.values():
        typer.echo(f"wrote {p}")


@model_app.command("modes")
def model_modes(
    g1: G1 = "5",
    g2: G2 = "5",
    loop: Annotated[
        Loop, typer.Option(help="Open loop (Eq. 4) or closed loop with the drive PID (Eq. 9).")
    ] = Loop.open,
    kp: KP = TABLE3.kp,
    ki: KI = TABLE3.ki,
    kd: KD = TABLE3.kd,
    tf: TF = TABLE3.tf,
    params: PARAMS = None,
    fmt: Annotated[TableFormat, typer.Option("--format", help="Output format.")] = TableFormat.table,
) -> None:
    """Modal analysis: one row per mode (frequencies in Hz, damping ratio, shape reduced to the M1 shaft)."""
    from pipeline.io.config import load_params
    from pipeline.model.modal import MODE_COLUMNS, closed_loop_modes, mode_rows, open_loop_modes

    p = load_params(params)
    gears = GearPair(g1, g2)
    if loop is Loop.open:
        modes = open_loop_modes(p, gears)
    else:
        modes = closed_loop_modes(p, gears, Gains(kp, ki, kd, tf))
    rows = mode_rows(modes)
    if fmt is TableFormat.json:
        typer.echo(to_json(rows), nl=False)
    elif fmt is TableFormat.csv:
        typer.echo(to_csv(rows, MODE_COLUMNS), nl=False)
    else:
        typer.echo(to_table(rows, MODE_COLUMNS, digits=5), nl=False)


@model_app.command("frf")
def model_frf(
    g1: G1 = "5",
    g2: G2 = "5",
    response: Annotated[
        Response, typer.Option(help="ol: w1_T6, w3_T6, w6_T6; rst: G4_RST, G6_RST; dr: G4_DR, G6_DR.")
    ] = Response.rst,
    kp: KP = TABLE3.kp,
    ki: KI = TABLE3.ki,
    kd: KD = TABLE3.kd,
    tf: TF = TABLE3.tf,
    params: PARAMS = None,
    f_min: Annotated[float, typer.Option("--f-min", help="Lowest frequency [Hz].")] = 0.1,
    f_max: Annotated[float, typer.Option("--f-max", help="Highest frequency [Hz].")] = 300.0,
    points: Annotated[int, typer.Option(help="Number of log-spaced frequencies.")] = 2000,
    out: Annotated[Path | None, typer.Option("--out", help="CSV file to write (atomically); default stdout.")] = None,
) -> None:
    """Model FRFs on a log grid as CSV: f_hz, then NAME_re, NAME_im for every FRF."""
    from pipeline.io.config import load_params
    from pipeline.model.frf import RESPONSES, closed_loop_frf, log_grid, open_loop_frf

    p = load_params(params)
    gears = GearPair(g1, g2)
    f = log_grid(f_min, f_max, points)
    if response is Response.ol:
        frf = open_loop_frf(p, gears, f)
    else:
        frf = closed_loop_frf(p, gears, Gains(kp, ki, kd, tf), f, response.value)
    cols, data = ["f_hz"], [f]
    for i, name in enumerate(RESPONSES[response.value]):
        cols += [f"{name}_re", f"{name}_im"]
        data += [frf.H[i, 0].real, frf.H[i, 0].imag]
    text = columns_csv(cols, data)
    if out is None:
        typer.echo(text, nl=False)
    else:
        write_text_atomic(out, text)
        typer.echo(f"wrote {out}", err=True)


@model_app.command("requirements")
def model_requirements(
    g1: G1 = "5",
    g2: G2 = "5",
    kp: KP = TABLE3.kp,
    ki: KI = TABLE3.ki,
    kd: KD = TABLE3.kd,
    tf: TF = TABLE3.tf,
    params: PARAMS = None,
    requirements: Annotated[
        Path | None, typer.Option("--requirements", help="Requirements TOML (Table 2 keys); default Table 2.")
    ] = None,
    fmt: Annotated[ReportFormat, typer.Option("--format", help="Output format.")] = ReportFormat.table,
) -> None:
    """Table 2 metrics of one gain set on one gear pair, each requirement with its limit, margin and pass."""
    import numpy as np

    from pipeline.io.config import load_params, load_requirements
    from pipeline.model.frf import make_plant
    from pipeline.model.requirements import METRIC_UNITS, METRICS, assess, requirement_metrics, requirements_doc

    p = load_params(params)
    req = load_requirements(requirements)
    gains = Gains(kp, ki, kd, tf)
    gears = GearPair(g1, g2)
    values = requirement_metrics(make_plant(p, gears), np.array([[gains.kp, gains.ki, gains.kd, gains.tf]]))
    metrics = {k: float(values[k][0]) for k in METRICS}
    checks = assess(values, req)
    if fmt is ReportFormat.json:
        doc = requirements_doc(str(gears), {"kp": kp, "ki": ki, "kd": kd, "tf": tf}, metrics, checks)
        typer.echo(to_json(doc), nl=False)
        return
    rows = [{"metric": k, "value": v, "unit": METRIC_UNITS[k]} for k, v in metrics.items()]
    typer.echo(f"gears {gears}, Kp {kp:g}, Ki {ki:g}, Kd {kd:g}, tF {tf:g}")
    typer.echo(to_table(rows, ["metric", "value", "unit"]), nl=False)
    rows = [
        {
            "requirement": f"{a.metric} {'<=' if a.kind == 'max' else '>='} {a.limit:g}",
            "value": float(a.value[0]),
            "margin": float(a.margin[0]),
            "pass": bool(a.passed[0]),
        }
        for a in checks
    ]
    typer.echo(to_table(rows, ["requirement", "value", "margin", "pass"]), nl=False)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``benchcal`` console script; returns the exit code."""
    args = sys.argv[1:] if argv is None else argv
    command = typer.main.get_command(app)
    _checked_options(command)
    from pipeline.io.guard import FOLLOW_SYMLINKS_ENV

    before = os.environ.get(FOLLOW_SYMLINKS_ENV)
    try:
        return _main(command, args)
    finally:                      # --follow-symlinks holds for this command only (main is called in-process too)
        if before is None:
            os.environ.pop(FOLLOW_SYMLINKS_ENV, None)
        else:
            os.environ[FOLLOW_SYMLINKS_ENV] = before


def _main(command: Any, args: list[str]) -> int:
    try:
        rc = command.main(args=args, prog_name="benchcal", standalone_mode=False)
    except _cx.UsageError as err:
        if type(err).__name__ == "NoArgsIsHelpError" and err.ctx is not None:
            typer.echo(err.ctx.get_help())
            return 2
        typer.echo(f"error: {err.format_message()}", err=True)
        return 2
    except typer.Abort:
        typer.echo("error: aborted", err=True)
        return 130
    except BenchcalError as err:
        typer.echo(f"error: {_one_line(str(err))}", err=True)
        return 2
    except OSError as err:       # the file system refused (read-only, not a folder, no space, name too long)
        where = f"{err.filename}: " if err.filename else ""
        typer.echo(f"error: {where}{err.strerror or err}", err=True)
        return 2
    except _cx.ClickException as err:
        typer.echo(f"error: {err.format_message()}", err=True)
        return err.exit_code
    return rc if isinstance(rc, int) else 0


def run() -> None:
    """Console-script wrapper: exit with :func:`main`'s code."""
    sys.exit(main())


if __name__ == "__main__":
    run()
