"""``benchcal hil simulate``, ``preset`` and ``compare``: the engine and vehicle models in the loop (Sect. 2.2)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pipeline.cli.common import (
    DRIVE,
    ENGINE,
    G1,
    G2,
    KD,
    KI,
    KP,
    LOSSES,
    PARAMS,
    TF,
    VEHICLE,
    Maneuver,
)
from pipeline.cli.progress import progress_bar
from pipeline.errors import ConfigError
from pipeline.io.campaign import CampaignStore
from pipeline.io.manifest import MANIFEST_NAME
from pipeline.io.tables import to_table
from pipeline.model.params import TABLE3, Gains, GearPair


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
    drive: DRIVE = None,
) -> None:
    """Simulate a manoeuvre with the engine and vehicle models closing the loop; log it as a raw MCAP test.

    M2's loop closes through the drive model (``--drive``, else the ``--params`` file's ``[drive]``; a new
    campaign's bench.toml declares it, and a campaign keeps the drive it was simulated through).
    """
    from pipeline.hil.simulate import describe
    from pipeline.io.analyses import save_figures
    from pipeline.report.standalone import maneuver_figures
    from pipeline.stages.hil import hil_stage

    bar, report = progress_bar("hil simulate")
    with bar:
        report(f"simulating {maneuver.value} at {rate:g} Hz", 0, 1)
        path, entry, result, title = hil_stage(
            maneuver=maneuver.value, gears=GearPair(g1, g2), folder=out, params_file=params, vehicle=vehicle,
            engine=engine, losses=losses, gains=Gains(kp, ki, kd, tf), backlash=backlash, rate=rate, seed=seed,
            force=force, drive_file=drive)
    [figure] = save_figures(out, maneuver_figures(result, entry["id"], title))
    typer.echo(f"{entry['maneuver']} ({entry['engine_kind']}, gears {entry['g1']}:{entry['g2']}): {entry['notes']}")
    typer.echo(f"  {describe(result)}")
    typer.echo(f"wrote {path}; manifest {out / MANIFEST_NAME}")
    typer.echo(f"wrote {figure}")
    typer.echo(f"next: benchcal ingest {out}, or benchcal hil compare processed/NAME after a run")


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

    Reads processed/NAME/tuning/tuning.json and the campaign's model; the loop closes through the drive the
    calibration was made for (tuning.json's drive).  Writes processed/NAME/hil (hil_compare.json, .csv and
    .h5), which the report shows.
    """
    from pipeline.stages import hil_compare as stage

    settings = stage.HilCompareSettings(tuple(m.strip() for m in maneuvers.split(",") if m.strip()), engine, vehicle,
                                        losses)
    bar, progress = progress_bar("hil compare")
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

