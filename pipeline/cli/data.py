"""``benchcal version``, ``synth``, ``plan``, ``inspect`` and ``ingest``: campaigns made, planned, inspected, read."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from pipeline import __version__
from pipeline.cli.common import (
    DRIVE,
    PARAMS,
    Encoding,
    LogFormat,
    ReportFormat,
    report_stage,
)
from pipeline.cli.progress import progress_bar
from pipeline.io.campaign import CampaignStore
from pipeline.io.formats import titles
from pipeline.io.tables import to_json
from pipeline.model.params import Gains


def version() -> None:
    """Print the benchcal version."""
    typer.echo(__version__)


_DATE = Annotated[
    str | None, typer.Option("--date", help="The campaign's date in its manifest (ISO 8601, e.g. 2026-12-16).")]
_START_TIME = Annotated[
    str | None,
    typer.Option("--start-time", help="The logger's clock at the first test (ISO 8601, e.g. 2026-11-30T08:00:00Z): "
                 "MCAP log times count from it, as a recorder on wall-clock time writes them (default: from 0, a "
                 "clock since power-up).")]


_RIPPLE = Annotated[float | None, typer.Option(
    help="Each motor's unmeasured torque ripple, harmonics of its revolution [N m rms] (default 0.1, or the "
         "plan's [process]).")]
_BROADBAND = Annotated[float | None, typer.Option(
    help="Each motor's unmeasured broadband torque noise to 500 Hz [N m rms] (default 0.05).")]
_LOAD = Annotated[float | None, typer.Option(
    help="A slow unmeasured load torque on M2, below 1 Hz [N m rms] (default 0.1).")]
_T1_FULL_SCALE = Annotated[float | None, typer.Option(
    "--t1-full-scale", help="The T1 meter's ADC full scale [N m] (default 500).")]
_T6_FULL_SCALE = Annotated[float | None, typer.Option(
    "--t6-full-scale", help="The T2 (M2) meter's ADC full scale [N m] (default 5000).")]
_DRIVE_RATE = Annotated[float, typer.Option("--drive-rate", help="Drive (CAN) sample rate [Hz]; must divide --rate.")]
_QUADRATURE = Annotated[
    int, typer.Option(help="Edges counted per pulse of the square-wave encoders EM1 and EM2 (1, 2 or 4).")]
_STAMP_JITTER = Annotated[
    float, typer.Option("--stamp-jitter-us", help="RMS noise on the drive's own sample stamps [us].")]
_CLOCK_PPM = Annotated[
    float, typer.Option("--clock-ppm", help="Rate offset of the drive's clock from the DAQ's [ppm].")]


def synth(
    folder: Annotated[Path, typer.Argument(help="Campaign folder to create, e.g. raw/demo.")],
    params: PARAMS = None,
    seed: Annotated[int, typer.Option(help="Seed of every random effect (noise, jitter, drops).")] = 0,
    fmt: Annotated[LogFormat, typer.Option("--format", help="Log file format.")] = "mcap",
    encoding: Annotated[
        Encoding, typer.Option(help="MCAP message encoding (JSON with a JSON schema, or protobuf).")
    ] = Encoding.json,
    duration: Annotated[float, typer.Option(help="Duration of each chirp test [s].")] = 60.0,
    rate: Annotated[
        float, typer.Option(help="DAQ (and simulation) sample rate [Hz]; the drive logs at 1 kHz.")
    ] = 10_000.0,
    backlash: Annotated[float, typer.Option(help="Total angular clearance of the MT stage [rad] (0: linear).")] = 0.0,
    drive_rate: _DRIVE_RATE = 1000.0,
    quadrature: _QUADRATURE = 4,
    jitter_us: Annotated[float, typer.Option("--jitter-us", help="RMS latency of the CAN arrival stamps [us].")] = 20.0,
    drop: Annotated[float, typer.Option(help="Fraction of drive messages lost (0 to <1).")] = 0.0,
    stamp_jitter_us: _STAMP_JITTER = 0.0,
    clock_ppm: _CLOCK_PPM = 0.0,
    reference_on_daq: Annotated[
        bool, typer.Option("--reference-on-daq", help="Log the speed reference on the DAQ, not the drive topic.")
    ] = False,
    torque_volts: Annotated[
        bool, typer.Option("--torque-volts", help="Log the torque meters as ADC volts (scale and offset in the map).")
    ] = False,
    date: _DATE = None,
    start_time: _START_TIME = None,
    plan: Annotated[
        Path | None,
        typer.Option("--plan", help="Simulate this plan's tests (benchcal plan) with its sensors, not the paper's "
                     "programme (--duration then does not apply)."),
    ] = None,
    drive: DRIVE = None,
    ripple: _RIPPLE = None,
    broadband: _BROADBAND = None,
    load: _LOAD = None,
    t1_full_scale: _T1_FULL_SCALE = None,
    t6_full_scale: _T6_FULL_SCALE = None,
    force: Annotated[bool, typer.Option("--force", help="Replace an existing campaign.")] = False,
) -> None:
    """Write a synthetic campaign: the paper's test programme (or a plan's) simulated and logged as the bench would.

    The closed-loop tests run through the drive model (``--drive``, else the ``--params`` file's ``[drive]``),
    which the campaign's ``bench.toml`` keeps.  The motors carry unmeasured torques (process noise: ripple,
    broadband, load; docs/cli.md, synth), so that two seeds differ in their speeds too; ``--ripple 0
    --broadband 0 --load 0`` simulates the ideal bench.  A torque beyond a meter's full scale reads as its
    extreme code, and ingest refuses the test.
    """
    from pipeline.stages.synth import synth_campaign

    plan_doc = _plan_document(plan)               # checked before anything is simulated
    process = _process_noise(plan_doc, str(plan), ripple, broadband, load)
    full_scale = {k: v for k, v in (("T1", t1_full_scale), ("T6", t6_full_scale)) if v is not None}
    bar, report = progress_bar("synth")
    with bar:
        result = synth_campaign(
            folder, params_file=params, seed=seed, fmt=str(fmt), encoding=encoding.value, duration=duration,
            rate=rate, backlash=backlash, force=force, progress=report, drive_rate=drive_rate, quadrature=quadrature,
            jitter_ns=1e3 * jitter_us, drop_fraction=drop, stamp_jitter_ns=1e3 * stamp_jitter_us,
            drive_clock_ppm=clock_ppm, reference_on_daq=reference_on_daq, torque_volts=torque_volts, date=date,
            start_time=start_time, plan=plan_doc, plan_name=str(plan) if plan is not None else "synth",
            drive_file=drive, process=process, full_scale=full_scale)
    for f in result.files:
        typer.echo(f"wrote {f}")
    typer.echo(f"wrote {result.manifest}")
    typer.echo(f"next: benchcal run {folder}")


def _process_noise(plan_doc: dict[str, Any] | None, plan_name: str, ripple: float | None, broadband: float | None,
                   load: float | None) -> Any:
    """The process noise of the options over a plan's ``[process]`` table (None: none given, the default)."""
    given = {k: v for k, v in (("ripple_nm", ripple), ("broadband_nm", broadband), ("load_nm", load))
             if v is not None}
    if not given:
        return None
    from pipeline.signals.disturbance import ProcessNoise

    base = dict(plan_doc.get("process", {})) if plan_doc is not None else {}
    return ProcessNoise.from_mapping(base | given, plan_name if plan_doc is not None else "synth")


def _plan_document(plan: Path | None) -> dict[str, Any] | None:
    """The plan file's document (checked), or None without ``--plan``."""
    if plan is None:
        return None
    from pipeline.io.planfile import load_plan

    return load_plan(plan)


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
    drive: DRIVE = None,
    ripple: _RIPPLE = None,
    broadband: _BROADBAND = None,
    load: _LOAD = None,
) -> None:
    """Plan a campaign: which chirp tests identify which damping coefficients, and how well, before the bench is booked.

    From the bench's parameters and sensors it predicts each candidate test's FRFs, coherence and valid band,
    and the fit's intervals from their Fisher information; it chooses tests greedily within the budget and
    writes them as campaign.toml test entries (run them with 'benchcal synth FOLDER --plan PLAN').  It says
    which coefficients no test can identify and why.  The closed-loop tests run through the drive model
    (--drive, else the --params file's [drive]).  The prediction allows for the motors' unmeasured torques
    (--ripple, --broadband, --load; by default those synth simulates), which the plan keeps.  Method:
    docs/plan.md.
    """
    from pipeline.stages.plan import parse_noise, parse_pairs, plan_campaign

    gains = Gains(**{k: v for k, v in (("kp", kp), ("ki", ki), ("kd", kd), ("tf", tf)) if v is not None})
    bar, report = progress_bar("plan")
    with bar:
        res = plan_campaign(out, params_file=params, pairs=parse_pairs(pairs),
                            kinds=[k.strip() for k in kinds.split(",") if k.strip()], budget_s=budget,
                            duration_s=duration, max_pairs=max_pairs, noise=parse_noise(noise or []), gains=gains,
                            progress=report, drive_file=drive,
                            process=_process_noise(None, "plan", ripple, broadband, load))
    _print_plan(res.document)
    typer.echo(f"wrote {res.path}")
    typer.echo(f"next: benchcal synth raw/NAME --plan {res.path} (or run its tests on the bench)")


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


def inspect(
    file: Annotated[Path, typer.Argument(help=f"A log file: {titles()}.")],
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


def ingest(
    campaign: Annotated[Path, typer.Argument(help="Campaign folder, e.g. raw/demo.")],
    processed: Annotated[Path, typer.Option(help="Root of the processed store.")] = Path("processed"),
    max_gap: Annotated[float, typer.Option(help="Longest gap allowed in a channel [sample intervals].")] = 5.0,
) -> None:
    """Read every test's log through the channel map into SI signals on one time base (processed/NAME/tests)."""
    from pipeline.signals.ingest import IngestSettings
    from pipeline.stages import ingest as stage

    bar, report = progress_bar("ingest")
    with bar:
        out = stage.run(CampaignStore.at(campaign, processed), IngestSettings(max_gap=max_gap), report)
    raise typer.Exit(report_stage(out))
