"""``magtwin sweep``: the field turned through a plane at the sensor with joint 6 alone (a transverse magnet),
beside the same sweep by whole-arm motion with a cylinder magnet (``twin.studies.sweep``).

Writes sweep.csv (every step of both sweeps: target and achieved field, errors, joints), sweep.png, plan.json
(the roll sweep, for ``magtwin run``) and summary.json. ``seconds`` is the computation (design and planning),
``arm_seconds`` the arm's motion from the first step to the last, both for each sweep.
"""
from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np

from magtwin.jobs import JobResult
from twin.bench.config import load_tool
from twin.core.errors import ConfigError
from twin.core.io import OutputFolder, write_csv, write_json
from twin.design import FieldDesigner
from twin.kinematics.pose_ik import PoseIK
from twin.model.twin import Twin
from twin.planning.sequence import Stop, plan_sequence
from twin.studies.sweep import arm_sweep, roll_sweep

MAX_STEPS = 3600
SWEEP_HEADER = ["sweep", "angle_deg", "segment", "ok", "bx_target_mT", "by_target_mT", "bz_target_mT", "bx_mT",
                "by_mT", "bz_mT", "angle_error_deg", "amplitude_error_mT", *[f"q{i}_rad" for i in range(1, 7)],
                "reason"]


def sweep_angles(range_deg, step_deg: float) -> np.ndarray:
    a0, a1 = (float(v) for v in range_deg)
    if not (math.isfinite(a0) and math.isfinite(a1) and a1 > a0 and a1 - a0 <= 360):
        raise ConfigError(f"--range-deg needs A0 < A1 at most 360 deg apart, got {a0:g} {a1:g}")
    if not (math.isfinite(step_deg) and step_deg > 0):
        raise ConfigError(f"--step-deg must be positive, got {step_deg:g}")
    if step_deg > a1 - a0:
        raise ConfigError(f"--step-deg {step_deg:g} is larger than the range {a0:g}..{a1:g} deg: the sweep would be "
                          f"one field, not a sweep (a step of at most {a1 - a0:g} deg)")
    n = int(math.floor((a1 - a0) / step_deg + 1e-9)) + 1
    if n > MAX_STEPS:
        raise ConfigError(f"{n} steps; a sweep takes at most {MAX_STEPS}: a larger --step-deg")
    return np.radians(a0 + step_deg * np.arange(n))


def _stops(sweep):
    return [Stop(f"theta={math.degrees(s.angle_rad):g}", s.q, {"angle_deg": math.degrees(s.angle_rad),
                                                                  "B_target_mT": (s.B_target * 1e3).round(6).tolist()},
                 s.B_target, s.reason) for s in sweep.steps]


def _timed(twin, make_sweep, planner):
    """(sweep, plan, computation seconds, arm seconds from the first step to the last)."""
    t0 = time.perf_counter()
    sweep = make_sweep()
    plan = plan_sequence(twin, _stops(sweep), planner=planner)
    seconds = time.perf_counter() - t0
    times = [w.t_s for w in plan.waypoints[1:]]
    return sweep, plan, seconds, (times[-1] - times[0]) if times else 0.0


def _report(sweep, plan, seconds, arm_seconds) -> dict:
    ok = [s for s in sweep.steps if s.ok]
    return {"n_steps": len(sweep.steps), "n_reached": len(ok), "n_planned": plan.n_targets,
            "max_angle_error_deg": float(np.degrees(max(s.angle_error_rad for s in ok))) if ok else None,
            "max_amplitude_error_mT": float(max(s.amplitude_error_T for s in ok) * 1e3) if ok else None,
            "seconds": round(seconds, 4), "arm_seconds": round(arm_seconds, 4), "n_segments": sweep.n_segments,
            "n_designed_steps": sweep.n_designed}


def _joint6_only(sweep) -> bool:
    """Within each segment, consecutive steps differ in joint 6 alone."""
    steps = [s for s in sweep.steps if s.ok]
    return all(np.allclose(a.q[:5], b.q[:5], atol=1e-9) for a, b in zip(steps, steps[1:]) if a.segment == b.segment)


def sweep(setup, *, field_T=5e-3, plane="xy", range_deg=(0.0, 270.0), step_deg=10.0, compare_tool=None,
          planner="roadmap", out=None) -> JobResult:
    """The roll sweep of the setup's transverse magnet and the whole-arm sweep of ``compare_tool`` (default: the
    default cylinder tool) on the same bench."""
    angles = sweep_angles(range_deg, step_deg)
    folder = OutputFolder(out, "sweep") if out else None
    twin = Twin(setup)
    ik = PoseIK(twin)
    roll = _timed(twin, lambda: roll_sweep(twin, ik, field_T, plane, angles, FieldDesigner(twin, ik)), planner)
    cyl_twin = Twin(replace(setup, tool=compare_tool or load_tool()))
    designer = FieldDesigner(cyl_twin)
    arm = _timed(cyl_twin, lambda: arm_sweep(designer, field_T, plane, angles), planner)
    summary = _report(*roll) | {"joint6_only_within_segments": _joint6_only(roll[0]), "plane": plane,
                                "range_deg": [float(v) for v in range_deg], "field_mT": field_T * 1e3,
                                "cylinder": _report(*arm)}
    if roll[3] > 0:
        summary["arm_speedup"] = round(arm[3] / roll[3], 3)
    if folder:
        with folder as tmp:
            _write(tmp, roll, arm, summary)
    line = (f"{summary['n_reached']} of {summary['n_steps']} steps, {summary['n_reached'] - summary['n_designed_steps']}"
            f" with joint 6 in {summary['n_segments']} configuration(s): max {_num(summary['max_angle_error_deg'], 3)} deg, "
            f"{_num(summary['max_amplitude_error_mT'], 4)} mT; "
            f"arm {summary['arm_seconds']:.1f} s against {summary['cylinder']['arm_seconds']:.1f} s by whole-arm "
            f"motion with the cylinder")
    return JobResult(summary, line, out)


def _num(x, digits: int) -> str:
    """A number for people: fixed decimals (a numerical zero of 5e-12 deg reads 0.000), n/a for none."""
    return "n/a" if x is None else f"{x:.{digits}f}"


def _rows(name, sweep) -> list[list]:
    rows = []
    for s in sweep.steps:
        q = s.q if s.ok else np.full(6, np.nan)
        rows.append([name, round(math.degrees(s.angle_rad), 6), s.segment, int(s.ok), *np.round(s.B_target * 1e3, 6),
                     *np.round(s.B_achieved * 1e3, 6), round(math.degrees(s.angle_error_rad), 6),
                     round(s.amplitude_error_T * 1e3, 6), *np.round(q, 8), s.reason or ""])
    return rows


def _write(tmp, roll, arm, summary) -> None:
    from twin.studies.figures import sweep_figure

    write_csv(tmp / "sweep.csv", SWEEP_HEADER, _rows("roll", roll[0]) + _rows("whole-arm", arm[0]))
    roll[1].save(tmp / "plan.json")
    sweep_figure(roll, arm, tmp / "sweep.png")
    write_json(tmp / "summary.json", summary)
