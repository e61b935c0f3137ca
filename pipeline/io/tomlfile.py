"""Reading a TOML file with benchcal's limits: a regular file, at most :data:`MAX_TOML_BYTES`, UTF-8.

A module of its own, with nothing heavy imported, so that a run that finds every stage up to date can read
a manifest without loading the model (:func:`pipeline.io.config.read_toml` is this one).
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from pipeline.errors import BenchcalError, ConfigError

#: The largest TOML file read (a manifest of thousands of tests is a few MB).
MAX_TOML_BYTES = 64 << 20


def read_toml(path: Path) -> dict[str, Any]:
    """Read a TOML file into a dict.

    Raises
    ------
    ConfigError
        If the file does not exist, is not a regular file (a FIFO, a device), cannot be read, or is not valid
        TOML (the message names the file).
    """
    from pipeline.io.guard import regular_file

    p = Path(path)
    try:
        size = regular_file(p).stat().st_size
    except BenchcalError as err:
        raise ConfigError(str(err)) from None
    if size > MAX_TOML_BYTES:
        msg = f"{p}: {size:,} bytes, more than a TOML file of benchcal may hold ({MAX_TOML_BYTES:,})"
        raise ConfigError(msg)
    try:
        text = p.read_bytes().decode("utf-8")
    except (OSError, UnicodeDecodeError) as err:      # a missing file is said by regular_file
        msg = f"{p}: cannot read: {err}"
        raise ConfigError(msg) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        msg = f"{p}: invalid TOML: {err}"
        raise ConfigError(msg) from None
