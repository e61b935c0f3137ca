"""The ``benchcal`` application: its command groups, the options every command shares, and the error contract.

Every :class:`~pipeline.errors.BenchcalError` and every usage error becomes one line on stderr
(``error: ...``) and exit code 2; nothing prints a traceback for bad input.  The commands live one group to a
module (:mod:`pipeline.cli.data`, :mod:`~pipeline.cli.stages`, :mod:`~pipeline.cli.campaigns`,
:mod:`~pipeline.cli.tuning`, :mod:`~pipeline.cli.hil`, :mod:`~pipeline.cli.model`, :mod:`~pipeline.cli.bench`,
:mod:`~pipeline.cli.benchid`) as plain functions, and are registered here.
"""

from __future__ import annotations

import os
import sys
from typing import Annotated, Any

import typer

try:  # typer >= 0.20 vendors its own click
    from typer._click import exceptions as _cx
except ImportError:  # pragma: no cover - older typer on plain click
    from click import exceptions as _cx  # type: ignore[no-redef]

from pipeline.cli import bench, benchid, campaigns, data, hil, model, stages, tuning
from pipeline.cli.common import one_line
from pipeline.errors import BenchcalError, ConfigError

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
bench_app = typer.Typer(no_args_is_help=True, help="Bench descriptions: the shipped ones, a driveline's picture, its "
                        "modes (docs/bench-format.md).")
app.add_typer(bench_app, name="bench")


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


app.callback()(_root)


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


# the commands in the order --help lists them
app.command()(data.version)
app.command()(data.synth)
app.command("plan")(data.plan_cmd)
app.command()(data.inspect)
app.command()(data.ingest)
app.command()(stages.frf)
app.command()(stages.fit)
app.command()(stages.steps)
app.command()(stages.validate)
app.command()(stages.report)
app.command("run")(campaigns.run_cmd)
app.command("index")(campaigns.index_cmd)
app.command()(tuning.modal)
app.command()(tuning.sensitivity)
app.command("tune")(tuning.tune_cmd)
app.command()(tuning.reproduce)
hil_app.command("simulate")(hil.hil_simulate)
hil_app.command("preset")(hil.hil_preset)
hil_app.command("compare")(hil.hil_compare)
model_app.command("modes")(model.model_modes)
model_app.command("frf")(model.model_frf)
model_app.command("requirements")(model.model_requirements)
model_app.command("step")(model.model_step)
bench_app.command("list")(bench.bench_list)
bench_app.command("show")(bench.bench_show)
bench_app.command("modes")(bench.bench_modes)
bench_app.command("frf")(bench.bench_frf)
bench_app.command("requirements")(bench.bench_requirements)
bench_app.command("step")(bench.bench_step)
bench_app.command("identify")(benchid.bench_identify)
bench_app.command("tune")(benchid.bench_tune)
bench_app.command("synth")(benchid.bench_synth)


def main(argv: list[str] | None = None) -> int:
    """Run the ``benchcal`` command line on ``argv`` (default: ``sys.argv[1:]``); returns the exit code."""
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
        typer.echo(f"error: {one_line(str(err))}", err=True)
        return 2
    except OSError as err:       # the file system refused (read-only, not a folder, no space, name too long)
        where = f"{err.filename}: " if err.filename else ""
        typer.echo(f"error: {where}{err.strerror or err}", err=True)
        return 2
    except _cx.ClickException as err:
        typer.echo(f"error: {err.format_message()}", err=True)
        return err.exit_code
    return rc if isinstance(rc, int) else 0


