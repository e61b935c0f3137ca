"""Where a Dask scheduler is: an address, or a scheduler file on disk."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def scheduler_kwargs(scheduler: str) -> dict[str, Any]:
    """``distributed.Client`` keywords for ``scheduler``: ``scheduler_file`` for an existing file, else ``address``."""
    return {"scheduler_file": scheduler} if Path(scheduler).is_file() else {"address": scheduler}
