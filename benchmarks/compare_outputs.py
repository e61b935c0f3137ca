"""Compare two processed campaigns numerically: every HDF5 dataset and attribute, every JSON, TOML and CSV value.

Used to show that a refactoring changed no result: run ``benchcal run`` on the same raw campaign with the old
and the new code, then::

    python -m benchmarks.compare_outputs OLD/processed/NAME NEW/processed/NAME [--rtol 1e-9]

Numbers agree when ``|a - b| <= atol + rtol * max(|a|, |b|)`` with ``atol`` a round-off floor scaled to each
array (1e-12 of its largest magnitude); strings must be equal except the keys that record when or with
which version a file was written.  Exit code 0 when everything agrees, 1 otherwise (a line per difference).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import tomllib
from pathlib import Path
from typing import Any

import h5py
import numpy as np

#: Keys whose values say when or by which run a file was made, not what it holds.
VOLATILE = {"tool_version", "finished", "generator", "created", "timestamp", "seconds"}
#: Files that describe a run, not its results.
SKIPPED = {"run.json", "state.json", "lock"}


def _close(a: Any, b: Any, rtol: float) -> bool:
    x, y = np.asarray(a), np.asarray(b)
    if x.shape != y.shape:
        return False
    if x.dtype.kind in "OUSb" or y.dtype.kind in "OUSb":
        return bool(np.array_equal(x.astype(str), y.astype(str)))
    if x.size == 0:
        return True
    scale = float(np.nanmax(np.abs(np.concatenate([x.ravel(), y.ravel()])))) if np.isfinite(x).any() else 0.0
    atol = 1e-12 * scale
    return bool(np.allclose(x, y, rtol=rtol, atol=atol, equal_nan=True))


def _walk(a: Any, b: Any, where: str, rtol: float, out: list[str]) -> None:
    """Compare two JSON-like values, recording each difference with its path."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k in VOLATILE:
                continue
            if k not in a or k not in b:
                out.append(f"{where}/{k}: only in {'new' if k not in a else 'old'}")
                continue
            _walk(a[k], b[k], f"{where}/{k}", rtol, out)
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            out.append(f"{where}: {len(a)} items against {len(b)}")
            return
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _walk(x, y, f"{where}[{i}]", rtol, out)
    elif isinstance(a, str) and isinstance(b, str):
        if a != b:
            try:
                _walk(json.loads(a), json.loads(b), where, rtol, out)
            except (json.JSONDecodeError, TypeError):
                out.append(f"{where}: {a[:60]!r} != {b[:60]!r}")
    elif isinstance(a, int | float) and isinstance(b, int | float) and not isinstance(a, bool):
        if not (math.isclose(a, b, rel_tol=rtol, abs_tol=1e-300) or (math.isnan(a) and math.isnan(b))):
            out.append(f"{where}: {a!r} != {b!r}")
    elif a != b:
        out.append(f"{where}: {a!r} != {b!r}")


def _h5(p: Path, q: Path, rtol: float, out: list[str]) -> None:
    with h5py.File(p, "r") as f, h5py.File(q, "r") as g:
        names_f: list[str] = []
        f.visit(names_f.append)
        names_g: list[str] = []
        g.visit(names_g.append)
        if sorted(names_f) != sorted(names_g):
            out.append(f"{p.name}: objects differ: {sorted(set(names_f) ^ set(names_g))[:5]}")
        for name in ["/", *names_f]:
            if name not in g:
                continue
            _walk({k: _py(v) for k, v in f[name].attrs.items()}, {k: _py(v) for k, v in g[name].attrs.items()},
                  f"{p.name}:{name}@", rtol, out)
            if isinstance(f[name], h5py.Dataset):
                x, y = f[name][...], g[name][...]
                if not _close(x, y, rtol):
                    same = x.shape == y.shape and x.dtype.kind in "fc"
                    worst = np.nanmax(np.abs(np.asarray(x, complex) - np.asarray(y, complex))) if same else "shape"
                    out.append(f"{p.name}:{name}: arrays differ (max |diff| {worst})")


def _py(v: Any) -> Any:
    if isinstance(v, bytes):
        return v.decode()
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    return v


def _csv(p: Path) -> list[dict[str, Any]]:
    with p.open(newline="") as f:
        rows = list(csv.DictReader(f))
    return [{k: _num(v) for k, v in r.items()} for r in rows]


def _num(v: str) -> Any:
    try:
        return float(v)
    except ValueError:
        return v


def compare(old: Path, new: Path, rtol: float = 1e-9) -> list[str]:
    """Every difference between the result files of two processed campaigns (empty: they agree)."""
    out: list[str] = []
    files = {p.relative_to(old) for p in old.rglob("*") if p.is_file() and p.name not in SKIPPED
             and ".benchcal" not in p.parts}
    files_new = {p.relative_to(new) for p in new.rglob("*") if p.is_file() and p.name not in SKIPPED
                 and ".benchcal" not in p.parts}
    for rel in sorted(files ^ files_new):
        out.append(f"{rel}: only in {'old' if rel in files else 'new'}")
    for rel in sorted(files & files_new):
        p, q = old / rel, new / rel
        if p.suffix == ".h5":
            _h5(p, q, rtol, out)
        elif p.suffix == ".json":
            _walk(json.loads(p.read_text()), json.loads(q.read_text()), str(rel), rtol, out)
        elif p.suffix == ".toml":
            _walk(tomllib.loads(p.read_text()), tomllib.loads(q.read_text()), str(rel), rtol, out)
        elif p.suffix == ".csv":
            _walk(_csv(p), _csv(q), str(rel), rtol, out)
    return out


def main(argv: list[str] | None = None) -> int:
    """Compare and print; exit code 1 on any difference."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("old", type=Path)
    ap.add_argument("new", type=Path)
    ap.add_argument("--rtol", type=float, default=1e-9)
    args = ap.parse_args(argv)
    diffs = compare(args.old, args.new, args.rtol)
    for d in diffs:
        print(d)
    print(f"{len(diffs)} differences" if diffs else "identical to round-off")
    return 1 if diffs else 0


if __name__ == "__main__":
    sys.exit(main())
