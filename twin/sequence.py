"""Plan a whole sequence of field targets: from home through every reachable, free target in order."""
from __future__ import annotations

import numpy as np

from twin.ik import HOME, PoseIK
from twin.planning import ACCELERATION_LIMITS, VELOCITY_LIMITS, plan_path, time_parameterize
from twin.plans import Plan, setup_fingerprint
from twin.scan import ScanResult


def plan_sequence(twin, scan: ScanResult, *, planner: str = "RRTConnect", timeout_s: float = 1.0,
                  q_home=HOME, calibration: str | None = None, checker=None, progress=None) -> Plan:
    """Chain collision-free motions through the reachable points of ``scan`` (its IK solutions), in scan order.
    A target whose motion cannot be planned is skipped with its reason; the next starts from the last reached."""
    checker = checker or PoseIK(twin).checker
    plan = Plan(setup=setup_fingerprint(twin, calibration),
                limits={"velocity_rad_s": VELOCITY_LIMITS.tolist(), "acceleration_rad_s2": ACCELERATION_LIMITS.tolist()})
    q_home = np.asarray(q_home, float)
    home_B = twin.state(q_home).B_sensor
    plan.waypoints.append({"index": 0, "label": "home", "q_rad": q_home.tolist(), "t_s": 0.0, "target": None,
                           "B_pred_mT": (home_B * 1e3).round(6).tolist()})
    q_prev, t_prev = q_home, 0.0
    for k, p in enumerate(scan.points):
        label = f"ay={np.degrees(p.alpha_y):g} az={np.degrees(p.alpha_z):g}"
        if not p.reachable:
            plan.skipped.append({"label": label, "reason": p.reason})
            continue
        result = plan_path(checker, twin.joint_range, q_prev, p.q, planner, timeout_s)
        if not result.ok:
            plan.skipped.append({"label": label, "reason": f"motion: {result.reason}"})
            continue
        trajectory = time_parameterize(result.path)
        index = len(plan.waypoints)
        times = (t_prev + trajectory.times).round(6)
        plan.segments.append({"from": index - 1, "to": index, "q_rad": result.path.round(9).tolist(),
                              "t_s": times.tolist()})
        t_prev = float(times[-1])
        plan.waypoints.append({
            "index": index, "label": label, "q_rad": np.asarray(p.q).round(9).tolist(), "t_s": t_prev,
            "target": {"alpha_y_deg": float(np.degrees(p.alpha_y)), "alpha_z_deg": float(np.degrees(p.alpha_z)),
                       "distance_mm": p.distance_m * 1e3, "B_target_mT": (p.B_design * 1e3).round(6).tolist()},
            "B_pred_mT": (p.B_achieved * 1e3).round(6).tolist()})
        q_prev = np.asarray(p.q)
        if progress:
            progress(k + 1, len(scan.points))
    return plan
