"""Bench descriptions: the ones shipped in ``pipeline/model/benches`` and the user's own TOML files.

``--bench`` takes a shipped bench's name or a file (``docs/bench-format.md``).
"""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING

from pipeline.errors import ConfigError
from pipeline.io.tomlfile import read_toml

if TYPE_CHECKING:                   # loaded with the first description: the names alone load nothing heavy
    from pipeline.model.bench import Bench

#: The bench a command (and a campaign whose manifest names none) takes when none is named.
DEFAULT_BENCH = "paper-dct-mt"


def shipped_benches() -> tuple[str, ...]:
    """The names of the shipped benches (the files ``pipeline/model/benches/NAME.toml``), sorted."""
    folder = resources.files("pipeline.model").joinpath("benches")
    return tuple(sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml")))


def shipped_text(name: str) -> str:
    """The text of the shipped bench ``name``."""
    return resources.files("pipeline.model").joinpath("benches", f"{name}.toml").read_text(encoding="utf-8")


def load_bench(spec: str | Path | None = None) -> Bench:
    """The bench ``spec`` names (a shipped bench or a TOML file; default :data:`DEFAULT_BENCH`), checked.

    Raises
    ------
    ConfigError
        No such bench or file, TOML that does not parse, or a description that breaks the schema (one line
        naming the file and the key).
    """
    from pipeline.model.benchdoc import parse_bench

    name = DEFAULT_BENCH if spec is None else str(spec)
    if name in shipped_benches():
        return parse_bench(tomllib.loads(shipped_text(name)), f"bench {name!r}")
    path = Path(name)
    if not path.is_file():
        msg = f"--bench: expected one of {', '.join(shipped_benches())} or a TOML file, got {name!r} (no such file)"
        raise ConfigError(msg)
    return parse_bench(read_toml(path), str(path))
