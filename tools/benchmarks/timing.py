"""Timing helpers every benchmark group uses: medians over repeats, side by side with a baseline."""
from __future__ import annotations

import statistics
import time
from typing import Callable


def median_time(fn: Callable[[], object], repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def side_by_side(n: int, twin_fn, bare_fn, repeats: int) -> dict:
    t_twin, t_bare = median_time(twin_fn, repeats), median_time(bare_fn, repeats)
    return {"n": n, "twin_per_s": n / t_twin, "bare_per_s": n / t_bare, "ratio": t_bare / t_twin,
            "repeats": repeats}
