"""``benchcal model modes``, ``frf``, ``requirements`` and ``step``: the model of one gear pair, gain set and drive."""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import typer

from pipeline.cli.common import (
    CSV_OUT,
    DRIVE,
    F_MAX,
    F_MIN,
    G1,
    G2,
    KD,
    KI,
    KP,
    PARAMS,
    POINTS,
    TF,
    Loop,
    ReportFormat,
    Response,
    TableFormat,
    emit_csv,
)
from pipeline.io.tables import columns_csv, to_csv, to_json, to_table
from pipeline.model.params import TABLE3, Gains, GearPair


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
    drive: DRIVE = None,
    fmt: Annotated[TableFormat, typer.Option("--format", help="Output format.")] = TableFormat.table,
) -> None:
    """Modal analysis: one row per mode (frequencies in Hz, damping ratio, shape reduced to the M1 shaft)."""
    from pipeline.io.config import load_drive, load_params
    from pipeline.model.modal import MODE_COLUMNS, closed_loop_modes, mode_rows, open_loop_modes

    p = load_params(params)
    d = load_drive(drive, params)
    gears = GearPair(g1, g2)
    if loop is Loop.open:
        modes = open_loop_modes(p, gears)
    else:
        modes = closed_loop_modes(p, gears, Gains(kp, ki, kd, tf), d)
    rows = mode_rows(modes)
    if fmt is TableFormat.json:
        typer.echo(to_json(rows), nl=False)
    elif fmt is TableFormat.csv:
        typer.echo(to_csv(rows, MODE_COLUMNS), nl=False)
    else:
        typer.echo(to_table(rows, MODE_COLUMNS, digits=5), nl=False)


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
    drive: DRIVE = None,
    f_min: F_MIN = 0.1,
    f_max: F_MAX = 300.0,
    points: POINTS = 2000,
    out: CSV_OUT = None,
) -> None:
    """Model FRFs on a log grid as CSV: f_hz, then NAME_re, NAME_im for every FRF."""
    from pipeline.io.config import load_drive, load_params
    from pipeline.model.frf import RESPONSES, closed_loop_frf, log_grid, open_loop_frf

    p = load_params(params)
    d = load_drive(drive, params)
    gears = GearPair(g1, g2)
    f = log_grid(f_min, f_max, points)
    if response is Response.ol:
        frf = open_loop_frf(p, gears, f)
    else:
        frf = closed_loop_frf(p, gears, Gains(kp, ki, kd, tf), f, response.value, d)
    cols, data = ["f_hz"], [f]
    for i, name in enumerate(RESPONSES[response.value]):
        cols += [f"{name}_re", f"{name}_im"]
        data += [frf.H[i, 0].real, frf.H[i, 0].imag]
    emit_csv(columns_csv(cols, data), out)


def model_requirements(
    g1: G1 = "5",
    g2: G2 = "5",
    kp: KP = TABLE3.kp,
    ki: KI = TABLE3.ki,
    kd: KD = TABLE3.kd,
    tf: TF = TABLE3.tf,
    params: PARAMS = None,
    drive: DRIVE = None,
    requirements: Annotated[
        Path | None, typer.Option("--requirements", help="Requirements TOML (Table 2 keys); default Table 2.")
    ] = None,
    fmt: Annotated[ReportFormat, typer.Option("--format", help="Output format.")] = ReportFormat.table,
) -> None:
    """Table 2 metrics of one gain set on one gear pair, each requirement with its limit, margin and pass.

    The margin is relative, (limit - value)/limit, positive when met.  Exit code 0 when every requirement is
    met, 1 when one is not (the verdict), 2 for bad input.
    """
    import numpy as np

    from pipeline.io.config import load_drive, load_params, load_requirements
    from pipeline.model.frf import make_plant
    from pipeline.model.requirements import requirement_metrics
    from pipeline.model.timeresp import closed_loop_mode

    p = load_params(params)
    d = load_drive(drive, params)
    gains = Gains(kp, ki, kd, tf)
    gears = GearPair(g1, g2)
    values = requirement_metrics(make_plant(p, gears, d), np.array([[gains.kp, gains.ki, gains.kd, gains.tf]]))
    first = closed_loop_mode(p, gears, gains, d)          # the lowest closed-loop mode: what sets the overshoot
    report_requirements(f"gears {gears}", str(gears), gains, d, values, load_requirements(requirements), fmt, first)


def report_requirements(header: str, label: str, gains: Gains, d: Any, values: dict[str, Any], req: Any,
                        fmt: ReportFormat, first: tuple[float, float] | None = None) -> None:
    """Print Table 2's metrics of one gain set with each requirement's limit, margin and pass; exit 0 or 1.

    ``header`` opens the table's heading, ``label`` names the gear pair (or the bench's selection) in the JSON,
    ``first`` is the lowest closed-loop mode (natural frequency [Hz], damping ratio) where known.
    """
    from pipeline.model.requirements import METRIC_UNITS, METRICS, assess, requirements_doc

    kp, ki, kd, tf = gains.kp, gains.ki, gains.kd, gains.tf
    metrics = {k: float(values[k][0]) for k in METRICS}
    checks = assess(values, req)
    met = all(bool(a.passed[0]) for a in checks)
    if fmt is ReportFormat.json:
        doc = requirements_doc(label, {"kp": kp, "ki": ki, "kd": kd, "tf": tf}, metrics, checks)
        doc = {"gears": doc.pop("gears"), "gains": doc.pop("gains"), "drive": d.to_mapping(),
               **({"first_mode": {"f_natural_hz": first[0], "damping_ratio": first[1]}} if first else {}), **doc}
        typer.echo(to_json(doc), nl=False)
        raise typer.Exit(0 if met else 1)
    rows = [{"metric": k, "value": v, "unit": METRIC_UNITS[k]} for k, v in metrics.items()]
    if first:
        rows += [{"metric": "first_mode_f_natural_hz", "value": first[0], "unit": "Hz"},
                 {"metric": "first_mode_damping_ratio", "value": first[1], "unit": "-"}]
    typer.echo(f"{header}, Kp {kp:g} N m/(rad/s), Ki {ki:g} N m/rad, Kd {kd:g} N m/(rad/s^2), tF {tf:g} s; "
               f"drive {d.describe()}")
    typer.echo(to_table(rows, ["metric", "value", "unit"]), nl=False)
    rows = [{"requirement": f"{a.metric} {'<=' if a.kind == 'max' else '>='} {a.limit:g}",
             "value": float(a.value[0]), "margin": float(a.margin_rel[0]), "pass": bool(a.passed[0])}
            for a in checks]
    typer.echo(to_table(rows, ["requirement", "value", "margin", "pass"]), nl=False)
    typer.echo("margin: (limit - value)/limit for a maximum, (value - limit)/limit for a minimum; positive when met")
    typer.echo("every requirement met" if met else
               "NOT MET: " + ", ".join(a.metric for a in checks if not bool(a.passed[0])))
    raise typer.Exit(0 if met else 1)


class Rise(StrEnum):
    """How the rise time is measured."""

    r10_90 = "10-90"
    r0_100 = "0-100"


def model_step(
    g1: G1 = "5",
    g2: G2 = "5",
    kp: KP = TABLE3.kp,
    ki: KI = TABLE3.ki,
    kd: KD = TABLE3.kd,
    tf: TF = TABLE3.tf,
    params: PARAMS = None,
    drive: DRIVE = None,
    rise: Annotated[Rise, typer.Option(help="Rise time from 10 to 90 % of the step, or from 0 to 100 % (the "
                                            "first time it reaches the final value).")] = Rise.r10_90,
    settling_band: Annotated[float, typer.Option("--settling-band", help="Settling band, a fraction of the "
                                                                          "step (also the T1 step's recovery band).")
                             ] = 0.02,
    step: Annotated[float, typer.Option(help="Speed-reference step [rad/s].")] = 10.0,
    torque_step: Annotated[float, typer.Option("--torque-step", help="T1 step [N m], 2 s after it.")] = 20.0,
    fmt: Annotated[ReportFormat, typer.Option("--format", help="Output format.")] = ReportFormat.table,
) -> None:
    """The Figure 24 time response: a speed-reference step, then a T1 step 2 s later; each number with its definition.

    Simulated exactly (piecewise-constant inputs, the matrix exponential) on the closed loop through the
    drive.  Also the first closed-loop mode, which sets the overshoot.
    """
    from pipeline.io.config import load_drive, load_params
    from pipeline.model.statespace import PADE_ORDER
    from pipeline.model.timeresp import StepScenario, closed_loop_mode, definitions, step_metrics, step_response

    if step == 0:
        msg = "expected a step other than 0 rad/s"
        raise typer.BadParameter(msg, param_hint="--step")
    p = load_params(params)
    d = load_drive(drive, params)
    gains, gears = Gains(kp, ki, kd, tf), GearPair(g1, g2)
    sc = StepScenario(step=step, torque_step=torque_step)
    values = step_metrics(step_response(p, gears, gains, d, sc), sc, rise=rise.value, settling_band=settling_band)
    f_hz, zeta = closed_loop_mode(p, gears, gains, d)
    values |= {"first_mode_f_natural_hz": f_hz, "first_mode_damping_ratio": zeta}
    meaning = definitions(rise.value, settling_band) | {
        "first_mode_f_natural_hz": "natural frequency of the lowest oscillating closed-loop mode",
        "first_mode_damping_ratio": "its damping ratio"}
    if fmt is ReportFormat.json:
        typer.echo(to_json({"gears": str(gears), "gains": {"kp": kp, "ki": ki, "kd": kd, "tf": tf},
                            "drive": d.to_mapping(), "rise": rise.value, "settling_band": settling_band,
                            "delay_in_time": None if d.exact_in_time else f"Pade approximant of order {PADE_ORDER}",
                            "step_rad_s": step, "torque_step_n_m": torque_step,
                            "metrics": {k: {"value": v, "definition": meaning[k]} for k, v in values.items()}}),
                   nl=False)
        return
    typer.echo(f"gears {gears}, Kp {kp:g} N m/(rad/s), Ki {ki:g} N m/rad, Kd {kd:g} N m/(rad/s^2), tF {tf:g} s; "
               f"drive {d.describe()}; a {step:g} rad/s reference step, a {torque_step:g} N m T1 step 2 s later")
    if not d.exact_in_time:
        typer.echo(f"the delay is simulated as its Pade approximant of order {PADE_ORDER} (the FRFs and "
                   "requirement metrics use it exactly)")
    rows = [{"metric": k, "value": v, "definition": meaning[k]} for k, v in values.items()]
    typer.echo(to_table(rows, ["metric", "value", "definition"], digits=4), nl=False)
