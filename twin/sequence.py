"""Plan a whole sequence of targets: from home through every reachable, free stop in order."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twin.ik import HOME, PoseIK
from twin.planning import ACCELERATION_LIMITS, VELOCITY_LIMITS, densify, plan_path, time_parameterize

# No joint moves more than this between two via-points of a plan. Each via-point is one command to the arm,
# and the arm's own controller interpolates a command as it likes (MoveIt on the Ned2): short commands keep
# the executed path next to the polyline the twin validated. The bridge's safety gate refuses longer steps.
PLAN_STEP_RAD = 0.25
from twin.plans import Plan, setup_fingerprint


@dataclass
class Stop:
    """One place the arm should stop: its joints (None if no free pose was found) and what it is for."""

    label: str
    q: np.ndarray | None
    target: dict | None  # e.g. alpha_y_deg, alpha_z_deg, distance_mm, method, B_target_mT
    B_target: np.ndarray | None  # sensor frame, T
    reason: str | None = None


def stops_from_scan(scan) -> list[Stop]:
    stops = []
    for p in scan.points:
        label = f"ay={np.degrees(p.alpha_y):g} az={np.degrees(p.alpha_z):g}"
        target = {"alpha_y_deg": float(np.degrees(p.alpha_y)), "alpha_z_deg": float(np.degrees(p.alpha_z)),
                  "distance_mm": p.distance_m * 1e3, "B_target_mT": (p.B_design * 1e3).round(6).tolist()}
        stops.append(Stop(label, p.q if p.reachable else None, target, p.B_design, p.reason))
    return stops


def plan_sequence(twin, stops, *, planner: str = "RRTConnect", timeout_s: float = 1.0, q_home=HOME,
                  calibration: str | None = None, checker=None, progress=None) -> Plan:
    """Chain collision-free motions through the stops that have joints, in order. A stop whose motion cannot
    be planned is skipped with its reason; the next starts from the last one reached. Accepts a ScanResult."""
    if hasattr(stops, "points"):
        stops = stops_from_scan(stops)
    checker = checker or PoseIK(twin).checker
    plan = Plan(setup=setup_fingerprint(twin, calibration),
                limits={"velocity_rad_s": VELOCITY_LIMITS.tolist(), "acceleration_rad_s2": ACCELERATION_LIMITS.tolist()})
    q_home = np.asarray(q_home, float)
    plan.waypoints.append({"index": 0, "label": "home", "q_rad": q_home.tolist(), "t_s": 0.0, "target": None,
                           "B_pred_mT": (twin.state(q_home).B_sensor * 1e3).round(6).tolist()})
    q_prev, t_prev = q_home, 0.0
    for k, stop in enumerate(stops):
        if stop.q is None:
            plan.skipped.append({"label": stop.label, "reason": stop.reason})
            continue
        result = plan_path(checker, twin.planning_range, q_prev, stop.q, planner, timeout_s)
        if not result.ok:
            plan.skipped.append({"label": stop.label, "reason": f"motion: {result.reason}"})
            continue
        path = densify(result.path, PLAN_STEP_RAD)
        trajectory = time_parameterize(path)
        index = len(plan.waypoints)
        times = (t_prev + trajectory.times).round(6)
        plan.segments.append({"from": index - 1, "to": index, "q_rad": path.round(9).tolist(),
                              "t_s": times.tolist()})
        t_prev = float(times[-1])
        q = np.asarray(stop.q, float)
        plan.waypoints.append({"index": index, "label": stop.label, "q_rad": q.round(9).tolist(), "t_s": t_prev,
                               "target": stop.target,
                               "B_pred_mT": (twin.state(q).B_sensor * 1e3).round(6).tolist()})
        q_prev = q
        if progress:
            progress(k + 1, len(stops))
    return plan
