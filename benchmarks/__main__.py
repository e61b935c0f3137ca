"""Run every benchmark: ``python -m benchmarks [NAME ...]`` (names: the ``bench_*.py`` modules)."""

from __future__ import annotations

import importlib
import pkgutil
import sys

import benchmarks

# before numpy is imported anywhere (benchmarks/__init__.py imports nothing): the command's process defaults
# (pipeline/process.py), one BLAS thread as the targets are stated, no madvised huge pages and freed memory
# kept, as the benchcal command runs
from pipeline.process import apply_process_defaults

apply_process_defaults()


def main() -> int:
    """Run the selected (default: all) benchmarks; exit 1 if any target is missed."""
    names = sorted(m.name for m in pkgutil.iter_modules(benchmarks.__path__) if m.name.startswith("bench_"))
    wanted = sys.argv[1:] or names
    missed = 0
    for name in wanted:
        mod = importlib.import_module(f"benchmarks.{name}")
        print(f"== {name}: {mod.__doc__.strip().splitlines()[0]}")
        missed += mod.main()
    print(f"\n{'all targets met' if not missed else f'{missed} target(s) missed'}")
    return 1 if missed else 0


if __name__ == "__main__":
    sys.exit(main())
