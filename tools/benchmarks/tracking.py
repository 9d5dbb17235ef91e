"""Tracking a tumbling NV: ``magtwin track`` against hold and re-fit."""
from __future__ import annotations

import math
import time
from pathlib import Path


def track(duration_s: float = 600.0) -> dict:
    """``magtwin track`` on the confocal bench (seed 0, ODMR 2 s, 0.2 MHz, 5-20 mT) at D = 0.1 and 0.42 deg^2/s:
    the tracker beside its two baselines, align-once-and-hold and re-fit-from-scratch, against the same NV in
    the same run (ratios to hold), and the same at D = 0.1 in the free scene, where the arm has room at 20 mT."""
    import tempfile

    from magtwin.jobs.rehearse import track as track_job
    from magtwin.workflows.track_bench import TrackBench

    out = {}
    for scene, D in (("confocal", 0.1), ("confocal", 0.42), ("free", 0.1)):
        bench = TrackBench(scene, math.radians(math.radians(D)), duration_s)
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            s = track_job(bench, Path(tmp) / "track").summary
        keys = ("mean_angle_deg", "p95_angle_deg", "hold_mean_angle_deg", "refit_mean_angle_deg",
                "cone_coverage_2sigma", "improvement_over_hold", "n_steps", "field_mT_median", "move_s_median")
        out[f"{scene}_D{D:g}"] = {k: s[k] for k in keys} | {"wall_s": time.perf_counter() - t0}
    return out
