"""What the command modules share: the choices as Enums, the common options, progress bars and the per-test lines."""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from pipeline.io.formats import WRITABLE
from pipeline.stages.base import StageOutcome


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
GAIN_DIGITS = Annotated[int, typer.Option(
    "--gain-digits", min=1, max=15,
    help="Significant digits the drive takes a gain to (its parameter resolution): the gains are rounded to "
         "them before they are checked against the requirements.")]
PARAMS = Annotated[Path | None, typer.Option("--params", help="Bench parameter TOML (Table 1 keys); default Table 1.")]
#: ``--drive``, the same in every command that closes the loop.
F_MIN = Annotated[float, typer.Option("--f-min", help="Lowest frequency [Hz].")]
F_MAX = Annotated[float, typer.Option("--f-max", help="Highest frequency [Hz].")]
POINTS = Annotated[int, typer.Option(help="Number of log-spaced frequencies.")]
CSV_OUT = Annotated[Path | None, typer.Option("--out", help="CSV file to write (atomically); default stdout.")]
DRIVE = Annotated[Path | None, typer.Option(
    "--drive", help="Drive TOML (torque_lag_s, delay_s, speed_filter_s, setpoint_weight_p/_d, reference_filter_s; "
                    "docs/model.md); default the bench file's [drive] section, else the ideal drive of Eq. 6.")]


#: ``--dask-timeout``, the same in every command that takes ``--dask``.
DASK_TIMEOUT = Annotated[float, typer.Option("--dask-timeout", help="Seconds to wait for the Dask scheduler to answer "
                                                                   "[s].")]


def emit_csv(text: str, out: Path | None) -> None:
    """A CSV table to ``out`` (atomically, saying so on stderr), else to stdout."""
    if out is None:
        typer.echo(text, nl=False)
        return
    from pipeline.io.atomic import write_text_atomic

    write_text_atomic(out, text)
    typer.echo(f"wrote {out}", err=True)


def jobs_help(work: str, default: str) -> str:
    """The help of ``--jobs``: one meaning in every command (the command's independent ``work``, locally)."""
    return f"Local worker processes for {work} (default: {default}); not used with --dask."


def dask_help(work: str) -> str:
    """The help of ``--dask``: one meaning in every command (the command's independent ``work``, as Dask tasks)."""
    return f"Run {work} as tasks on this Dask scheduler (tcp://HOST:PORT or a scheduler file)."


GEARS = Annotated[str | None, typer.Option("--gears", help="'all', or g1:g2 pairs such as 5:5,3:4.")]

ENGINE = Annotated[
    str | None, typer.Option("--engine", help="Engine: gasoline, diesel, or a TOML file (docs/hil.md).")
]
VEHICLE = Annotated[str | None, typer.Option("--vehicle", help="Vehicle: midsize, or a TOML file (docs/hil.md).")]
LOSSES = Annotated[
    str | None, typer.Option("--losses", help="Driveline losses: wet-dct, none, or a TOML file (docs/hil.md).")
]


if TYPE_CHECKING:
    LogFormat = str
else:
    #: The formats ``synth`` writes, as choices: the registry's (:data:`pipeline.io.formats.WRITABLE`).
    LogFormat = StrEnum("LogFormat", {name: name for name in WRITABLE})


class Encoding(StrEnum):
    """MCAP message encoding."""

    json = "json"
    protobuf = "protobuf"


def label(test_id: str) -> str:
    """A test id as printed: as it is when printable and short, else quoted and cut (one line whatever it holds)."""
    return test_id if test_id.isprintable() and len(test_id) <= 64 else repr(test_id[:64])


def one_line(text: str) -> str:
    """``text`` on one line, each line break written as a backslash and an ``n``."""
    return text.replace("\n", "\\n")


def report_stage(out: StageOutcome, *, per_test: bool = True) -> int:
    """Print a stage's outcome, a line per test; the exit code (1 when a test failed)."""
    for tid, notes in out.warnings.items():
        for note in notes:
            typer.echo(f"warning {tid}: {note}", err=True)
    if per_test:
        for tid, path in out.written.items():
            typer.echo(f"ok      {label(tid):<24} {path}")
        for tid in out.skipped:
            typer.echo(f"skipped {label(tid):<24} (not a kind this stage handles)")
    for tid, err in out.failed.items():
        typer.echo(f"FAILED  {label(tid):<24} {one_line(err)}", err=True)
    return 1 if out.failed else 0

