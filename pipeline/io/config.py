"""TOML files: bench parameters (Table 1 keys) and requirements (Table 2 keys)."""

from __future__ import annotations

from pathlib import Path

from pipeline.errors import ConfigError, ParameterError
from pipeline.io.tomlfile import read_toml
from pipeline.model.drive import IDEAL, Drive
from pipeline.model.params import TABLE1, BenchParameters
from pipeline.model.requirements import TABLE2, Requirements


def load_params(path: Path | None) -> BenchParameters:
    """Bench parameters from a TOML file of Table 1 symbols (omitted keys: Table 1); ``None``: Table 1."""
    if path is None:
        return TABLE1
    data = read_toml(path)
    table = data.get("bench", data)   # a [bench] table, or the keys at top level
    if not isinstance(table, dict):
        msg = f"{path}: key 'bench' must be a table of Table 1 parameters"
        raise ParameterError(msg)
    table = {k: v for k, v in table.items() if k != "drive"}      # the drive's own section (load_drive)
    return BenchParameters.from_mapping(table, source=str(path))


def load_drive(path: Path | None, bench: Path | None = None) -> Drive:
    """The M2 drive around the PID (:mod:`pipeline.model.drive`).

    From ``path`` (a drive file: a ``[drive]`` table or its keys at top level), else from the ``[drive]``
    section of the bench file ``bench``, else the ideal drive of Eq. 6.
    """
    if path is not None:
        data = read_toml(path)
        return Drive.from_mapping(data.get("drive", data), source=str(path))
    if bench is not None:
        data = read_toml(bench)
        if "drive" in data:
            return Drive.from_mapping(data["drive"], source=f"{bench} [drive]")
    return IDEAL


def load_requirements(path: Path | None) -> Requirements:
    """Requirements from a TOML file of Table 2 keys (omitted keys: Table 2); ``None``: Table 2."""
    if path is None:
        return TABLE2
    data = read_toml(path)
    table = data.get("requirements", data)
    if not isinstance(table, dict):
        msg = f"{path}: key 'requirements' must be a table"
        raise ParameterError(msg)
    return Requirements.from_mapping(table, source=str(path))


def drive_to_toml(drive: Drive, comments: dict[str, str] | None = None) -> str:
    """A ``[drive]`` section holding the keys that differ from Eq. 6 (nothing for the ideal drive).

    ``comments``: a line of comment above a key (how its value was found).
    """
    keys = drive.to_mapping()
    if not keys:
        return ""
    lines = ["", "# the M2 drive around the PID (docs/model.md)", "[drive]"]
    for k, v in keys.items():
        if comments and k in comments:
            lines.append(f"# {k}: {comments[k]}")
        lines.append(f"{k} = {v!r}" if isinstance(v, float) else f'{k} = "{v}"')
    return "\n".join(lines) + "\n"


def bench_values_to_toml(bench_model: str, values: dict[str, float], comments: dict[str, str] | None = None) -> str:
    """A described bench's identified values as TOML: the bench's name and a ``[values]`` table.

    ``values``: parameter name (``C1.damping``) -> its value [SI]; ``comments``: a line above a key.
    """
    import tomli_w

    lines = ["# benchcal: a described bench's parameters identified by its campaign (docs/bench-format.md)",
             tomli_w.dumps({"bench_model": bench_model}).strip(), "", "[values]"]
    for key, value in values.items():
        if comments and key in comments:
            lines.append(f"# {key}: {comments[key]}")
        lines.append(tomli_w.dumps({key: float(value)}).strip())
    return "\n".join(lines) + "\n"


def identified_values(path: Path) -> dict[str, float]:
    """The ``[values]`` of a described bench's ``model/identified.toml`` (:func:`bench_values_to_toml`) [SI].

    Raises
    ------
    ConfigError
        Not such a file, or a value that is not a finite number >= 0.
    """
    import math

    values = read_toml(path).get("values")
    if not isinstance(values, dict):
        msg = f"{path}: expected a [values] table of a described bench's identified parameters"
        raise ConfigError(msg)
    out = {}
    for k, v in values.items():
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v < 0:
            msg = f"{path}: values.{k}: expected a finite number >= 0, got {v!r}"
            raise ConfigError(msg)
        out[str(k)] = float(v)
    return out


def params_to_toml(params: BenchParameters, comments: dict[str, str] | None = None) -> str:
    """Serialise parameters as a complete bench parameter TOML file (round-trips exactly).

    ``comments``: a line of comment above a key (why its value is what it is).
    """
    lines = ["# benchcal bench parameters (Table 1 symbols, SI units)"]
    for key, value in params.to_mapping().items():
        if comments and key in comments:
            lines.append(f"# {key}: {comments[key]}")
        if isinstance(value, list):
            lines.append(f"{key} = [{', '.join(repr(float(v)) for v in value)}]")
        else:
            lines.append(f"{key} = {float(value)!r}")
    return "\n".join(lines) + "\n"
