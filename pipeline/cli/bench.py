"""``benchcal bench list``, ``show``, ``modes``, ``frf``, ``requirements`` and ``step`` (docs/bench-format.md)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pipeline.cli.common import (
    CSV_OUT,
    DRIVE,
    F_MAX,
    F_MIN,
    KD,
    KI,
    KP,
    POINTS,
    TF,
    Loop,
    ReportFormat,
    TableFormat,
    emit_csv,
)
from pipeline.errors import ConfigError
from pipeline.io.tables import to_csv, to_json, to_table
from pipeline.model.params import TABLE3, Gains

BENCH_ARG = Annotated[str, typer.Argument(help="A shipped bench's name (benchcal bench list) or a bench TOML file.")]
GEAR = Annotated[
    list[str] | None, typer.Option("--gear", help="STAGE=LABEL: the gear a stage is in (repeat per stage; default "
                                   "each stage's default), e.g. --gear g1=3 --gear g2=4.")
]


def _chosen(gear: list[str] | None) -> dict[str, str]:
    out = {}
    for g in gear or []:
        stage, eq, label = g.partition("=")
        if not eq or not stage or not label:
            msg = f"--gear: expected STAGE=LABEL (such as g1=3), got {g!r}"
            raise ConfigError(msg)
        out[stage.strip()] = label.strip()
    return out


def bench_list(fmt: Annotated[TableFormat, typer.Option("--format", help="Output format.")] = TableFormat.table
               ) -> None:
    """The shipped benches: name, size, stages, motors and what each is."""
    from pipeline.io.benchfile import load_bench, shipped_benches

    rows = []
    for name in shipped_benches():
        b = load_bench(name)
        rows.append({"bench": name, "bodies": len(b.bodies), "couplings": len(b.couplings), "gears": len(b.gears),
                     "stages": " ".join(f"{s.name}({'/'.join(s.labels)})" for s in b.stages) or "-",
                     "motors": " ".join(f"{m.name}:{m.control}" for m in b.motors),
                     "description": b.description})
    cols = ("bench", "bodies", "couplings", "gears", "stages", "motors", "description")
    typer.echo(to_json(rows) if fmt is TableFormat.json else to_csv(rows, cols) if fmt is TableFormat.csv
               else to_table(rows, cols), nl=False)


def bench_show(
    bench: BENCH_ARG,
    gear: GEAR = None,
    out: Annotated[Path | None, typer.Option("--out", help="The picture to write, SVG or PNG by its suffix "
                                             "(atomically); default NAME.svg.")] = None,
) -> None:
    """Draw the driveline (bodies, couplings, gears, motors, sensors, with their names) and say what it holds."""
    from pipeline.io.benchfile import load_bench
    from pipeline.io.results import save_figure
    from pipeline.report.benchfig import draw_bench

    b = load_bench(bench)
    chosen = _chosen(gear)
    path = out or Path(f"{b.name}.svg")
    if path.suffix.lower() not in (".svg", ".png"):
        msg = f"--out: expected a .svg or .png file, got {str(path)!r}"
        raise ConfigError(msg)
    save_figure(draw_bench(b, chosen), path)
    a = b.mck(chosen)
    typer.echo(f"{b.name}: {b.description}")
    typer.echo(f"  {len(b.bodies)} bodies ({a.M.shape[0]} coordinates after the gears), {len(b.couplings)} "
               f"coupling(s), {len(b.gears)} gear(s); ratios "
               + (", ".join(f"{k} {v:.4g}" for k, v in a.ratios.items()) or "none"))
    typer.echo("  motors: " + (", ".join(f"{m.name} on {m.body} ({m.control}, input {m.input})" for m in b.motors)
                               or "none"))
    typer.echo("  sensors: " + (", ".join(f"{s.name} ({s.kind} on {s.on})" for s in b.sensors) or "none"))
    typer.echo(f"  damping a fit would identify: {', '.join(b.damping_names) or 'none'}")
    typer.echo(f"wrote {path}", err=True)


def bench_modes(
    bench: BENCH_ARG,
    gear: GEAR = None,
    fmt: Annotated[TableFormat, typer.Option("--format", help="Output format.")] = TableFormat.table,
) -> None:
    """The bench's modes, free at both ends (no drive loop): frequencies [Hz], damping ratio, who moves most."""
    from pipeline.io.benchfile import load_bench
    from pipeline.model.bench import bench_modes as modes

    rows = modes(load_bench(bench), _chosen(gear))
    cols = ("mode", "kind", "f_natural_hz", "f_damped_hz", "damping_ratio", "peak_body", "peak_share")
    typer.echo(to_json(rows) if fmt is TableFormat.json else to_csv(rows, cols) if fmt is TableFormat.csv
               else to_table(rows, cols, digits=5), nl=False)


def bench_frf(
    bench: BENCH_ARG,
    gear: GEAR = None,
    loop: Annotated[Loop, typer.Option(help="Open loop (every motor torque-driven) or closed loop (the speed-"
                                       "controlled motor under its drive's PID).")] = Loop.open,
    kp: KP = TABLE3.kp,
    ki: KI = TABLE3.ki,
    kd: KD = TABLE3.kd,
    tf: TF = TABLE3.tf,
    drive: DRIVE = None,
    f_min: F_MIN = 0.1,
    f_max: F_MAX = 300.0,
    points: POINTS = 2000,
    out: CSV_OUT = None,
) -> None:
    """A described bench's FRFs as CSV: f_hz, then OUTPUT/INPUT_re and _im for every body's speed and input."""
    from pipeline.io.benchfile import load_bench
    from pipeline.io.config import load_drive
    from pipeline.io.tables import columns_csv
    from pipeline.model.benchfrf import closed_loop_frfs, open_loop_frf
    from pipeline.model.frf import log_grid

    b = load_bench(bench)
    f = log_grid(f_min, f_max, points)
    chosen = _chosen(gear)
    frfs = [open_loop_frf(b, f, chosen)] if loop is Loop.open else \
        list(closed_loop_frfs(b, f, Gains(kp, ki, kd, tf), load_drive(drive, None), chosen))
    cols, data = ["f_hz"], [f]
    for r in frfs:
        for i, o in enumerate(r.outputs):
            for j, u in enumerate(r.inputs):
                cols += [f"{o}/{u}_re", f"{o}/{u}_im"]
                data += [r.H[i, j].real, r.H[i, j].imag]
    emit_csv(columns_csv(cols, data), out)


def bench_requirements(
    bench: BENCH_ARG,
    gear: GEAR = None,
    kp: KP = TABLE3.kp,
    ki: KI = TABLE3.ki,
    kd: KD = TABLE3.kd,
    tf: TF = TABLE3.tf,
    drive: DRIVE = None,
    requirements: Annotated[
        Path | None, typer.Option("--requirements", help="Requirements TOML (Table 2 keys); default Table 2.")
    ] = None,
    fmt: Annotated[ReportFormat, typer.Option("--format", help="Output format.")] = ReportFormat.table,
) -> None:
    """Table 2 metrics of one gain set on a described bench (G6: the controlled body, G4: [calibration] bounded).

    Each requirement with its limit, margin and pass; exit code 0 when every one is met, 1 when one is not.
    """
    import numpy as np

    from pipeline.cli.model import report_requirements
    from pipeline.io.benchfile import load_bench
    from pipeline.io.config import load_drive, load_requirements
    from pipeline.model.benchfrf import bench_plant, controlled_motor
    from pipeline.model.requirements import requirement_metrics

    b = load_bench(bench)
    chosen = _chosen(gear)
    d = load_drive(drive, None)
    gains = Gains(kp, ki, kd, tf)
    values = requirement_metrics(bench_plant(b, chosen, drive=d), np.array([[kp, ki, kd, tf]]))
    sel = b.selection(chosen)
    label = ", ".join(f"{s.name} = {s.labels[sel[s.name]]}" for s in b.stages) or "its only selection"
    ctrl = controlled_motor(b)
    report_requirements(f"bench {b.name} ({label}; G6: {ctrl.body} under {ctrl.name}'s PID, G4: {b.bounded}, "
                        f"DR: {b.disturbance}'s torque)", label, gains, d, values, load_requirements(requirements),
                        fmt)


def bench_step(
    bench: BENCH_ARG,
    gear: GEAR = None,
    kp: KP = TABLE3.kp,
    ki: KI = TABLE3.ki,
    kd: KD = TABLE3.kd,
    tf: TF = TABLE3.tf,
    step: Annotated[float, typer.Option(help="Speed-reference step [rad/s].")] = 10.0,
    torque_step: Annotated[float, typer.Option("--torque-step", help="The disturbance motor's torque step [N m], "
                                               "2 s after it.")] = 20.0,
    settling_band: Annotated[float, typer.Option("--settling-band", help="Settling band, a fraction of the step "
                                                 "(also the torque step's recovery band).")] = 0.02,
    fmt: Annotated[ReportFormat, typer.Option("--format", help="Output format.")] = ReportFormat.table,
) -> None:
    """The Figure 24 scenario on a described bench: a reference step, then the disturbance's torque step 2 s later.

    Simulated exactly (the matrix exponential) on the closed loop of the speed-controlled motor's PID (the
    ideal drive of Eq. 6); each number with its definition.
    """
    from pipeline.io.benchfile import load_bench
    from pipeline.model.benchfrf import bench_step as simulate
    from pipeline.model.benchfrf import controlled_motor, disturbance_motor
    from pipeline.model.timeresp import StepScenario, definitions, step_metrics

    if step == 0:
        msg = "expected a step other than 0 rad/s"
        raise typer.BadParameter(msg, param_hint="--step")
    b = load_bench(bench)
    sc = StepScenario(step=step, torque_step=torque_step)
    values = step_metrics(simulate(b, Gains(kp, ki, kd, tf), sc, _chosen(gear)), sc, settling_band=settling_band)
    body = controlled_motor(b).body
    disturbing = disturbance_motor(b)          # the simulation above has refused a bench without one
    dist = disturbing.name if disturbing else ""
    meaning = {k: v.replace("theta6'", f"{body}'s speed").replace("T1 step", f"{dist}'s torque step")
               for k, v in definitions("10-90", settling_band).items()}
    if fmt is ReportFormat.json:
        typer.echo(to_json({"bench": b.name, "gains": {"kp": kp, "ki": ki, "kd": kd, "tf": tf}, "step_rad_s": step,
                            "torque_step_n_m": torque_step, "settling_band": settling_band,
                            "metrics": {k: {"value": v, "definition": meaning[k]} for k, v in values.items()}}),
                   nl=False)
        return
    typer.echo(f"bench {b.name}: {body} under the PID, Kp {kp:g} N m/(rad/s), Ki {ki:g} N m/rad, Kd {kd:g} "
               f"N m/(rad/s^2), tF {tf:g} s; a {step:g} rad/s reference step, a {torque_step:g} N m step of {dist} "
               "2 s later")
    rows = [{"metric": k, "value": v, "definition": meaning[k]} for k, v in values.items()]
    typer.echo(to_table(rows, ["metric", "value", "definition"], digits=4), nl=False)
