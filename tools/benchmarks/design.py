"""Field design: seconds per target per method, the design grid, coverage, the wrist-roll sweep."""
from __future__ import annotations

import json
import os
import sys
import time

import numpy as np


def _straight_down_sensor(twin) -> np.ndarray:
    """5 mT along world -z, in the sensor frame the designer takes."""
    return twin.sensor_rot.T @ np.array([0.0, 0.0, -5e-3])


def design_time(n: int = 12) -> dict:
    """Seconds per target for each design method on n random octant targets and the field straight down in the
    confocal scene (the axis method, the plain axis-aligned pose IK, is the baseline), and ``full_20mT``: the
    whole confocal sphere at 20 mT on a 30-degree grid, designed end to end, with a reason for every miss."""
    from twin import Setup, Twin
    from twin.design import FieldDesigner
    from twin.design.methods import METHODS
    from twin.field.targets import direction
    from twin.studies.design_grid import run_design
    from twin.studies.scan import grid

    twin = Twin(Setup(scene="confocal"))
    fd = FieldDesigner(twin)
    rng = np.random.default_rng(3)
    targets = [5e-3 * direction(*rng.uniform(0, np.pi / 2, 2)) for _ in range(n)] + [_straight_down_sensor(twin)]
    out = {"n": len(targets), "scene": "confocal"}
    for method in METHODS:
        times, ok = [], 0
        for B in targets:
            t0 = time.perf_counter()
            ok += fd.design(method, B).within_tolerance
            times.append(time.perf_counter() - t0)
        out[method] = {"median_s": float(np.median(times)), "max_s": float(np.max(times)),
                       "straight_down_s": times[-1], "within_tolerance": ok / len(targets)}
    ay, az = grid(-90, 90, 30, "alpha_y"), grid(-180, 150, 30, "alpha_z")
    seconds = {}
    for workers in (None, 1):  # all cores, then one
        t0 = time.perf_counter()
        res = run_design(twin, 20e-3, ay, az, workers=workers)
        seconds[workers] = time.perf_counter() - t0
    misses = [p.chosen.reason for p in res.points if not p.covered(p.chosen)]
    kinds = [_reason_kind(r) for r in misses]
    out["full_20mT"] = {"n": len(res.points), "seconds": seconds[None], "workers": os.cpu_count(),
                        "seconds_1_worker": seconds[1], "coverage": res.summary()["coverage"]["auto"],
                        "misses": len(misses), "misses_without_a_reason": sum(not r for r in misses),
                        "reasons": {k: kinds.count(k) for k in sorted(set(kinds))}}
    return out


def _reason_kind(reason: str | None) -> str:
    """'axis: axis pose: joint_limits; field-ik: no free solution: 660 placements ...; replace: no free displaced
    pose among 43 tried' -> 'axis pose joint_limits; no free solution; no free displaced pose among N tried'."""
    import re

    if not reason:
        return "none"
    parts = [p.split(":", 1)[-1].strip() for p in reason.split("; ") if ":" in p]
    return "; ".join(re.sub(r"\d+", "N", re.sub(r":.*", "", re.sub(r"^axis pose: ", "axis pose ", p))) for p in parts)


def _design_cli_seconds(workers: int, out_dir: str) -> tuple[float, dict]:
    import subprocess

    cmd = [sys.executable, "-m", "magtwin", "design", "--scene", "confocal", "--sphere", "octant", "--step-deg", "10",
           "--workers", str(workers), "--json", "--out", out_dir]
    t0 = time.perf_counter()
    done = subprocess.run(cmd, capture_output=True, text=True, check=True)
    return time.perf_counter() - t0, json.loads(done.stdout)


def design_grid() -> dict:
    """The 10-degree confocal octant designed end to end (targets, design, plan, files) by ``magtwin design`` in
    a fresh process, on every core and on one (the same roadmap cache for both, built by a first run)."""
    import tempfile

    workers = os.cpu_count() or 1
    with tempfile.TemporaryDirectory() as tmp:
        cold, _ = _design_cli_seconds(workers, f"{tmp}/cold")
        seconds, summary = _design_cli_seconds(workers, f"{tmp}/many")
        one, summary_one = _design_cli_seconds(1, f"{tmp}/one")
    same = summary["coverage"] == summary_one["coverage"]
    return {"seconds": seconds, "workers": workers, "seconds_1_worker": one, "seconds_first_run": cold,
            "coverage": summary["coverage"]["auto"], "same_result_on_1_worker": same,
            "n_targets": summary.get("n_targets"), "plan_waypoints": summary.get("plan_waypoints")}


def coverage(step_deg: float = 15.0) -> dict:
    """Octant coverage (S >= 0.95, <= 1 deg) per method and for auto, in both lab scenes (the cryostat in its
    free top/back octant and in the +x +y -z one)."""
    from twin import Setup, Twin
    from twin.studies.design_grid import run_design
    from twin.studies.scan import grid

    out = {"step_deg": step_deg, "field_mT": 5.0}
    for scene, az in (("confocal", (0, 90)), ("cryostat", (90, 180)), ("cryostat", (0, 90))):
        twin = Twin(Setup(scene=scene))
        t0 = time.perf_counter()
        res = run_design(twin, 5e-3, grid(0, 90, step_deg, "alpha_y"), grid(*az, step_deg, "alpha_z"))
        s = res.summary()
        s["seconds"] = time.perf_counter() - t0
        out[f"{scene} az {az[0]}-{az[1]}"] = s
    # The acceptance grid of the field-IK alone: the paper's 10 deg octant in the confocal scene.
    twin = Twin(Setup(scene="confocal"))
    t0 = time.perf_counter()
    res = run_design(twin, 5e-3, grid(0, 90, 10, "alpha_y"), grid(0, 90, 10, "alpha_z"), methods=("field-ik",))
    s = res.summary()
    s["within_0.5deg_0.05mT"] = float(np.mean([p.designs["field-ik"].within_tolerance for p in res.points]))
    s["seconds"] = time.perf_counter() - t0
    out["confocal field-ik 10 deg"] = s
    return out


def sweep() -> dict:
    """``magtwin sweep`` on the free bench at 5 mT: 270 deg in 10-degree steps with joint 6 alone (the transverse
    bar of assets/tools/transverse_bar.toml) beside the same sweep by whole-arm motion with the default cylinder,
    and a full turn; arm seconds are the plans' motion time, seconds the computation."""
    from magtwin.jobs.sweep import sweep as sweep_job
    from twin.bench.config import load_tool
    from twin.bench.setup import Setup
    from twin.core.assets import asset

    setup = Setup(tool=load_tool(asset("tools", "transverse_bar.toml")))
    keys = ("n_steps", "n_reached", "n_segments", "n_designed_steps", "max_angle_error_deg", "max_amplitude_error_mT",
            "seconds", "arm_seconds")
    out = {}
    for name, span in (("270deg", (-220.0, 50.0)), ("full_turn", (-180.0, 170.0))):
        s = sweep_job(setup, field_T=5e-3, plane="xy", range_deg=span, step_deg=10.0).summary
        out[name] = {k: s[k] for k in keys} | {"cylinder": {k: s["cylinder"][k] for k in keys[:2] + keys[4:]},
                                             "arm_speedup": s.get("arm_speedup")}
    return out
