"""``benchcal bench identify`` and ``bench tune``: a described bench's damping from chirps, and its PID's gains."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from pipeline.cli.bench import BENCH_ARG, GEAR, _chosen
from pipeline.cli.common import DRIVE, KD, KI, KP, TF, LogFormat, ReportFormat, TableFormat, TuneMode
from pipeline.errors import ConfigError
from pipeline.io.tables import to_csv, to_json, to_table
from pipeline.model.params import TABLE3, Gains

COLUMNS = ("parameter", "truth", "fitted", "ci_low", "ci_high", "identifiable", "covered", "error_pct")

#: The chirp programme's options (bench identify, bench synth): :class:`~pipeline.identify.benchid.BenchProgramme`
F_MIN = Annotated[float, typer.Option("--f-min", help="The chirps' lowest frequency [Hz].")]
F_MAX = Annotated[float, typer.Option("--f-max", help="The chirps' highest frequency [Hz].")]
SWEEP = Annotated[float, typer.Option("--sweep", help="Each chirp's duration [s].")]
FS = Annotated[float, typer.Option("--fs", help="Sample rate [Hz] (the drives hold their inputs 8 times faster).")]
SWING = Annotated[float, typer.Option(
    "--swing", help="The speed swing [rad/s] the torque chirps give the bench's rigid motion at --f-min, and the "
    "reference chirp's amplitude.")]
TORQUE_NOISE = Annotated[float, typer.Option("--torque-noise", help="RMS of the unmeasured broadband torque on "
                                             "every motor [N m].")]
SPEED = Annotated[float, typer.Option("--speed", help="The steady speed of the controlled motor's body the tests "
                                      "run at [rad/s] (the encoders count it).")]
SEED = Annotated[int, typer.Option(help="Seed of the noise and the encoders' zero angles.")]
TRUTH = Annotated[list[str] | None, typer.Option(
    "--set", help="NAME=VALUE: a damping of the simulated bench [N m s/rad] (repeat; default the description's). "
    "The fit starts from the description's.")]


def _truth(items: list[str] | None) -> dict[str, float]:
    out = {}
    for item in items or []:
        name, eq, value = item.partition("=")
        try:
            out[name.strip()] = float(value) if eq and name.strip() else float("nan")
        except ValueError:
            out[name.strip()] = float("nan")
        if not out[name.strip()] >= 0:
            msg = f"--set: expected NAME=VALUE with a damping >= 0 [N m s/rad], got {item!r}"
            raise ConfigError(msg)
    return out


def bench_identify(
    bench: BENCH_ARG,
    gear: GEAR = None,
    truth: TRUTH = None,
    free: Annotated[list[str] | None, typer.Option(
        "--free", help="A damping coefficient to fit (repeat; default every one the description has). The others "
        "are held at the truth.")] = None,
    kp: KP = TABLE3.kp,
    ki: KI = TABLE3.ki,
    kd: KD = TABLE3.kd,
    tf: TF = TABLE3.tf,
    f_min: F_MIN = 1.0,
    f_max: F_MAX = 400.0,
    sweep: SWEEP = 60.0,
    fs: FS = 5000.0,
    swing: SWING = 5.0,
    torque_noise: TORQUE_NOISE = 0.05,
    speed: SPEED = 50.0,
    seed: SEED = 0,
    fmt: Annotated[TableFormat, typer.Option("--format", help="Output format.")] = TableFormat.table,
    out: Annotated[Path | None, typer.Option("--out", help="Also write the table as CSV here (atomically).")] = None,
    plot: Annotated[Path | None, typer.Option("--plot", help="Draw every FRF fitted, measured against the fitted "
                                              "model, magnitude and phase (PNG, SVG or PDF by the suffix).")] = None,
) -> None:
    """Simulate a chirp programme on a described bench and fit its damping: what the programme identifies.

    The three chirps (open-loop torque on the speed-controlled motor, its speed reference, the disturbance
    motor's torque) are simulated on the bench at the truth, every encoder's speed logged; their Welch FRFs
    are fitted with the bench's damping coefficients free, starting from the description's values.  Each
    coefficient with its truth, fit, 95 % interval, whether it is identifiable and whether the interval
    covers the truth.  A fit of many coefficients the data do not see takes long (the thruster's 22: minutes);
    ``--free`` narrows it.
    """
    from pipeline.cli.progress import progress_bar
    from pipeline.identify.benchid import identify_bench
    from pipeline.io.atomic import write_text_atomic
    from pipeline.io.benchfile import load_bench

    _check_options(f_min, f_max, sweep, fs, swing, plot)
    b = load_bench(bench)
    programme = _programme(b, gear, Gains(kp, ki, kd, tf), f_min, f_max, sweep, fs, swing, torque_noise, speed)
    selection = programme.selections[0]
    bar, report = progress_bar(f"identify {b.name}")
    with bar:
        ident = identify_bench(b, programme, truth=_truth(truth), free=tuple(free) if free else None, seed=seed,
                               progress=report)
    rows = ident.rows()
    for line in ident.notes:
        typer.echo(f"note: {line}", err=True)
    if out is not None:
        write_text_atomic(out, to_csv(rows, COLUMNS))
    if plot is not None:
        _plot(ident, fs, plot)
    if fmt is not TableFormat.table:
        typer.echo(to_json(rows) if fmt is TableFormat.json else to_csv(rows, COLUMNS), nl=False)
        return
    _print_identification(ident, rows, selection)


def _programme(b: Any, gear: list[str] | None, gains: Gains, f_min: float, f_max: float, sweep: float, fs: float,
               swing: float, torque_noise: float, speed: float) -> Any:
    """The chirp programme of the options, on the selection ``--gear`` gives."""
    from pipeline.identify.benchid import BenchProgramme
    from pipeline.signals.benchchirp import BenchNoise

    sel = b.selection(_chosen(gear))
    selection = tuple((s.name, s.labels[sel[s.name]]) for s in b.stages)
    return BenchProgramme(selections=(selection,), gains=gains, f_min_hz=f_min, f_max_hz=f_max, sweep_s=sweep,
                          fs=fs, swing_rad_s=swing, noise=BenchNoise(torque_nm=torque_noise, speed_rad_s=speed))


def bench_synth(
    bench: Annotated[str, typer.Argument(help="A shipped bench's name (benchcal bench list).")],
    folder: Annotated[Path, typer.Argument(help="Campaign folder to create, e.g. raw/b2b.")],
    gear: GEAR = None,
    truth: TRUTH = None,
    kp: KP = TABLE3.kp,
    ki: KI = TABLE3.ki,
    kd: KD = TABLE3.kd,
    tf: TF = TABLE3.tf,
    f_min: F_MIN = 1.0,
    f_max: F_MAX = 400.0,
    sweep: SWEEP = 60.0,
    fs: FS = 5000.0,
    swing: SWING = 5.0,
    torque_noise: TORQUE_NOISE = 0.05,
    speed: SPEED = 50.0,
    seed: SEED = 0,
    fmt: Annotated[LogFormat, typer.Option("--format", help="Log file format.")] = "hdf5",
    force: Annotated[bool, typer.Option("--force", help="Replace an existing campaign.")] = False,
) -> None:
    """Write a described bench's synthetic campaign: the chirps of ``bench identify``, logged as a DAQ would.

    Each chirp (open-loop torque on the speed-controlled motor, its speed reference, the disturbance motor's
    torque) is simulated on the bench and logged with the swept command and every encoder's counter; the
    manifest names the bench (``campaign.bench_model``).  ``benchcal run FOLDER`` ingests it and estimates its
    FRFs against the description's model; the later stages model the paper's bench only so far.
    """
    from pipeline.cli.progress import progress_bar
    from pipeline.io.benchfile import load_bench, shipped_benches
    from pipeline.stages.synth_bench import synth_bench_campaign

    _check_options(f_min, f_max, sweep, fs, swing, None)
    if bench not in shipped_benches():
        msg = f"expected a shipped bench ({', '.join(shipped_benches())}): a campaign names its bench by name"
        raise typer.BadParameter(msg, param_hint="BENCH")
    b = load_bench(bench)
    programme = _programme(b, gear, Gains(kp, ki, kd, tf), f_min, f_max, sweep, fs, swing, torque_noise, speed)
    values = _truth(truth)
    unknown = sorted(set(values) - set(b.damping_names))
    if unknown:
        msg = f"--set: {unknown[0]!r} is not a damping of bench {b.name!r} ({', '.join(b.damping_names)})"
        raise ConfigError(msg)
    bar, report = progress_bar(f"synth {b.name}")
    with bar:
        result = synth_bench_campaign(folder, b, programme, truth=values, seed=seed, fmt=str(fmt), force=force,
                                      progress=report)
    for f in result.files:
        typer.echo(f"wrote {f}")
    typer.echo(f"wrote {result.manifest}")
    typer.echo(f"next: benchcal run {folder}")


def _print_identification(ident: Any, rows: list[dict], selection: tuple[tuple[str, str], ...]) -> None:
    n_frf = sum(len(e.outputs) for e in ident.estimates)
    typer.echo(f"bench {ident.bench.name}: {len(ident.estimates)} chirps, {n_frf} FRFs, "
               f"{ident.result.n_residuals // 2} bins fitted; gears {dict(selection) or 'its only selection'}")
    typer.echo(to_table(rows, COLUMNS, digits=4), nl=False)
    typer.echo(_summary(rows))


def _plot(ident: Any, fs: float, path: Path) -> None:
    """The fit figure of ``benchcal fit``'s report for a described bench's identification."""
    import numpy as np

    from pipeline.identify.fit import model_of
    from pipeline.io.results import save_figure
    from pipeline.model.benchfrf import bench_response
    from pipeline.report.figures import fit_figure
    from pipeline.signals.benchchirp import chirp_chain

    model = ident.result.params
    curves: list[tuple[str, np.ndarray, np.ndarray, np.ndarray, str]] = []
    dense: list[tuple[np.ndarray, np.ndarray] | None] = []
    for d in ident.data:
        unit = "(rad/s)/(rad/s)" if d.input == "w_ref" else "(rad/s)/(N m)"
        curves.append((f"{d.test_id.split('_')[0]}: {d.name}", d.freq, d.H, model_of(model, d), unit))
        f = np.geomspace(d.freq[0], d.freq[-1], 600)      # the model through the logging, not the estimator
        dense.append((f, bench_response(model.bench, d.loop, d.input, (d.output,), dict(d.gears), d.gains, f,
                                        model.values)[0] * chirp_chain(f, fs)))
    save_figure(fit_figure(curves, dense), path)
    typer.echo(f"wrote {path}", err=True)


def _check_options(f_min: float, f_max: float, sweep: float, fs: float, swing: float, plot: Path | None) -> None:
    if plot is not None and plot.suffix.lower() not in (".png", ".svg", ".pdf"):
        msg = f"expected a .png, .svg or .pdf file, got {str(plot)!r}"
        raise typer.BadParameter(msg, param_hint="--plot")
    for name, value in (("--f-min", f_min), ("--sweep", sweep), ("--fs", fs), ("--swing", swing)):
        if not value > 0:
            msg = f"expected a value > 0, got {value}"
            raise typer.BadParameter(msg, param_hint=name)
    if not f_max > f_min or not f_max < fs / 2:
        msg = f"expected --f-min < --f-max < --fs/2 ({fs / 2:g} Hz), got {f_max}"
        raise typer.BadParameter(msg, param_hint="--f-max")


def _summary(rows: list[dict]) -> str:
    ok = [r for r in rows if r["identifiable"]]
    covered = sum(1 for r in ok if r["covered"])
    worst = max((abs(r["error_pct"]) for r in ok if r["error_pct"] is not None), default=0.0)
    return (f"{len(ok)} of {len(rows)} identifiable; {covered} of {len(ok)} intervals cover the truth; "
            f"largest error {worst:.2g} %")


def bench_tune(
    bench: BENCH_ARG,
    gear: GEAR = None,
    all_gears: Annotated[bool, typer.Option("--all-gears", help="Every selection of the stages' gears (default: "
                                            "the one --gear gives).")] = False,
    requirements: Annotated[Path | None, typer.Option(
        "--requirements", help="Requirements TOML (Table 2 keys); default Table 2.")] = None,
    grid: Annotated[Path | None, typer.Option("--grid", help="Gain grid TOML: [kp] min, max, n, scale; ... "
                                              "(default the paper's, around Table 3).")] = None,
    mode: Annotated[TuneMode, typer.Option(help="robust (one set for every selection) or scheduled (a set each).")
                    ] = TuneMode.robust,
    max_sets: Annotated[int | None, typer.Option("--max-sets", min=1, help="The drive holds this many gain sets.")
                        ] = None,
    drive: DRIVE = None,
    fmt: Annotated[ReportFormat, typer.Option("--format", help="Output format.")] = ReportFormat.table,
) -> None:
    """Brute-force PID calibration on a described bench: Table 2 over a gain grid, refined, per selection of gears.

    The search of ``benchcal tune`` (the grid, the local refinement, the fewest sets that pass), with the
    bench's loop (``[calibration]``: G6 the controlled body, G4 the bounded one, DR the disturbance motor's
    torque).  Frequency-domain requirements only.  Exit code 0 when every selection passes, 1 when one does not.
    """
    import itertools

    from pipeline.cli.progress import progress_bar
    from pipeline.io.benchfile import DEFAULT_BENCH, load_bench
    from pipeline.io.config import load_drive, load_requirements, read_toml
    from pipeline.model.benchfrf import BenchModel, StageGears
    from pipeline.tune.benchtune import WIDEN, scaled_grid
    from pipeline.tune.grid import grid_from_mapping, tune

    if mode is TuneMode.single:
        msg = "expected robust or scheduled (a described bench's single selection is robust)"
        raise typer.BadParameter(msg, param_hint="--mode")
    b = load_bench(bench)
    req = load_requirements(requirements)
    if req.time_limits():
        msg = f"{requirements}: time-domain limits are evaluated on the paper's bench only; give Table 2's keys"
        raise ConfigError(msg)
    sel = b.selection(_chosen(gear))
    choices = itertools.product(*[s.labels for s in b.stages]) if all_gears else \
        [tuple(s.labels[sel[s.name]] for s in b.stages)]
    pairs = [StageGears(tuple(zip([s.name for s in b.stages], c, strict=True))) for c in choices]
    axes = grid_from_mapping(read_toml(grid), source=str(grid)) if grid else \
        None if b.name == DEFAULT_BENCH else scaled_grid(BenchModel(b), pairs, load_bench(DEFAULT_BENCH))
    bar, report = progress_bar(f"tune {b.name}")
    with bar:
        res = tune(BenchModel(b), pairs, mode=mode.value, max_sets=max_sets, requirements=req, grid=axes,
                   drive=load_drive(drive, None), progress=report,
                   widen=WIDEN if grid is None and b.name != DEFAULT_BENCH else 0)     # the scaled grid's
    rows = [{"gears": p, "set": res.assignment[p] + 1, "worst_margin": res.worst_margin[p],
             "binding": res.best[p].binding, "passes": res.worst_margin[p] >= 0.0} for p in res.worst_margin]
    sets = [{"set": i + 1, "kp": g[0], "ki": g[1], "kd": g[2], "tf": g[3]} for i, g in enumerate(res.sets)]
    if fmt is ReportFormat.json:
        typer.echo(to_json({"bench": b.name, "sets": sets, "selections": rows, "notes": res.notes}), nl=False)
    else:
        typer.echo(f"bench {b.name}: {len(pairs)} selection(s), {res.n_evaluated} gain sets evaluated")
        typer.echo(to_table(sets, list(sets[0]), digits=4, headings=["set", "Kp [N m/(rad/s)]", "Ki [N m/rad]",
                                                                     "Kd [N m/(rad/s^2)]", "tF [s]"]), nl=False)
        typer.echo(to_table(rows, list(rows[0]), digits=3), nl=False)
        for line in res.notes:
            typer.echo(f"note: {line}", err=True)
    raise typer.Exit(0 if res.feasible else 1)
