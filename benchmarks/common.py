"""Timing helpers shared by the benchmarks."""

from __future__ import annotations

import time
from collections.abc import Callable


def best_time(fn: Callable[[], object], *, repeat: int = 7, min_time: float = 0.2) -> float:
    """Best wall time [s] of one call of ``fn``: each of ``repeat`` rounds runs it for at least ``min_time``."""
    fn()
    best = float("inf")
    for _ in range(repeat):
        n = 0
        t0 = time.perf_counter()
        while True:
            fn()
            n += 1
            dt = time.perf_counter() - t0
            if dt >= min_time:
                break
        best = min(best, dt / n)
    return best


def check(label: str, value: float, target: float, *, higher_is_better: bool = True, unit: str = "") -> int:
    """Print one measured value against its target; return 1 if missed."""
    ok = value >= target if higher_is_better else value <= target
    sign = ">=" if higher_is_better else "<="
    print(f"  {label:<58} {value:12.4g}{unit}   target {sign} {target:g}{unit}   {'ok' if ok else 'MISSED'}")
    return 0 if ok else 1
