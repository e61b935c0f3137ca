"""The HiL models' parameter files: the presets shipped in ``pipeline/hil/presets`` and the user's own TOML.

``--engine``, ``--vehicle`` and ``--losses`` each take a preset name or a TOML file; a file may start from a
preset with ``preset = "NAME"`` and override some keys.
"""

from __future__ import annotations

import tomllib
from collections.abc import Callable
from importlib import resources
from pathlib import Path
from typing import Any, TypeVar

from pipeline.errors import ConfigError
from pipeline.hil.models import EngineParams, VehicleParams
from pipeline.hil.plant import LossParams
from pipeline.io.config import read_toml

#: Preset names per kind of parameter file (the files ``pipeline/hil/presets/NAME.toml``).
PRESETS: dict[str, tuple[str, ...]] = {"engine": ("gasoline", "diesel"), "vehicle": ("midsize",),
                                       "losses": ("wet-dct", "none")}
#: The preset each kind takes when nothing is given.
DEFAULTS: dict[str, str] = {"engine": "gasoline", "vehicle": "midsize", "losses": "wet-dct"}

T = TypeVar("T")


def preset_text(name: str) -> str:
    """The text of the shipped preset file ``NAME.toml``."""
    return resources.files("pipeline.hil").joinpath("presets", f"{name}.toml").read_text(encoding="utf-8")


def _load(kind: str, spec: str | Path | None, build: Callable[[dict[str, Any], str, T | None], T]) -> T:
    name = DEFAULTS[kind] if spec is None else str(spec)
    if name in PRESETS[kind]:
        return build(tomllib.loads(preset_text(name)), f"{kind} preset {name!r}", None)
    path = Path(name)
    if not path.exists():
        msg = f"--{kind}: expected {', '.join(PRESETS[kind])} or a TOML file, got {name!r} (no such file)"
        raise ConfigError(msg)
    data = read_toml(path)
    base = data.pop("preset", None)
    if base is not None and base not in PRESETS[kind]:
        msg = f"{path}: key 'preset': expected one of {', '.join(PRESETS[kind])}, got {base!r}"
        raise ConfigError(msg)
    return build(data, str(path), None if base is None else _load(kind, base, build))


def load_engine(spec: str | Path | None = None) -> EngineParams:
    """The engine: ``gasoline`` (default), ``diesel`` or a TOML file of :class:`EngineParams` keys."""
    return _load("engine", spec, lambda d, src, base: EngineParams.from_mapping(d, source=src, base=base))


def load_vehicle(spec: str | Path | None = None) -> VehicleParams:
    """The vehicle: ``midsize`` (default) or a TOML file of :class:`VehicleParams` keys."""
    def build(d: dict[str, Any], src: str, base: VehicleParams | None) -> VehicleParams:
        start = {k: getattr(base, k) for k in VehicleParams.__dataclass_fields__} if base else {}
        return VehicleParams.from_mapping({**start, **d}, source=src)
    return _load("vehicle", spec, build)


def load_losses(spec: str | Path | None = None) -> LossParams:
    """The driveline losses: ``wet-dct`` (default), ``none`` or a TOML file of :class:`LossParams` keys."""
    def build(d: dict[str, Any], src: str, base: LossParams | None) -> LossParams:
        start = {k: getattr(base, k) for k in LossParams.__dataclass_fields__} if base else {}
        return LossParams.from_mapping({**start, **d}, source=src)
    return _load("losses", spec, build)
