"""The cross-campaign index: 20 processed campaigns to reports/index.html, .pdf, .csv, .json and drift.csv."""

from __future__ import annotations

import json
import shutil
import tempfile
import time
from contextlib import redirect_stderr, redirect_stdout
from io import StringIO
from pathlib import Path

from benchmarks.common import check
from pipeline.cli import main as cli
from pipeline.stages.index import build_index


def _campaigns(root: Path, n: int) -> Path:
    """Two short synthetic campaigns processed to validation, copied to ``n`` with their own names and dates."""
    quiet = StringIO()
    with redirect_stdout(quiet), redirect_stderr(quiet):
        for name, seed in (("a", 1), ("b", 2)):
            cli(["synth", str(root / "raw" / name), "--seed", str(seed), "--duration", "15"])
        cli(["run", str(root / "raw" / "a"), str(root / "raw" / "b"), "--processed", str(root / "processed"),
             "--reports", str(root / "reports"), "--only", "ingest,frf,fit,modal,validate", "--fit-starts", "2"])
    many = root / "many"
    for i in range(n):
        dst = many / f"c{i:02d}"
        shutil.copytree(root / "processed" / "ab"[i % 2], dst)
        info = json.loads((dst / "logger.json").read_text())
        info["campaign"].update(name=dst.name, date=f"2026-{i % 12 + 1:02d}-{i + 1:02d}")
        (dst / "logger.json").write_text(json.dumps(info))
    return many


def main() -> int:
    """Run; return the number of missed targets."""
    with tempfile.TemporaryDirectory() as tmp:
        many = _campaigns(Path(tmp), 20)
        t0 = time.perf_counter()
        res = build_index([many], Path(tmp) / "index")
        wall = time.perf_counter() - t0
        print(f"  20 campaigns: {len(res.drift)} drift rows, {len(res.files)} files in {wall:.2f} s")
    return check("index of 20 processed campaigns", wall, 5.0, higher_is_better=False, unit=" s")
