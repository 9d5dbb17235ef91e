"""Calibration trajectories: the seed paper's alpha_y 0 -> 90 deg arc plus what it lacks.

The arc alone (one alpha_z, one distance) leaves the sensor position along the arc's normal and the
polarization scale against the distance poorly separated, and fields from one octant leave the rotation about
their mean direction weak: the arc is repeated around the sensor (alpha_z from -90 to 180 deg, wherever
reachable) and at a second distance (10 mT), all collision-free (pose IK with the collision check). A
transverse magnet makes the same field directions from across them (``twin.field.targets.field_pose_target``)."""
from __future__ import annotations

import numpy as np

from twin.field.targets import distance_for_field, distance_limits, field_pose_target
from twin.kinematics.pose_ik import PoseIK
from twin.planning.sequence import Stop

ARC_ALPHA_Y_DEG = (0, 15, 30, 45, 60, 75, 90)
ALPHA_Z_DEG = (-90, -45, 0, 45, 90, 135, 180)
FIELDS_T = (5e-3, 10e-3)


def calibration_trajectory(twin, alpha_z_deg=ALPHA_Z_DEG, fields_T=FIELDS_T, ik: PoseIK | None = None) -> list[Stop]:
    ik = ik or PoseIK(twin)
    limits = distance_limits(twin.setup.tool)
    approach = (twin.sensor_pos - twin.shoulder_pos) / np.linalg.norm(twin.sensor_pos - twin.shoulder_pos)
    stops, q_prev = [], None
    for b in fields_T:
        r = distance_for_field(twin.field, b, limits)
        for k, az in enumerate(alpha_z_deg):
            arc = ARC_ALPHA_Y_DEG if k % 2 == 0 else ARC_ALPHA_Y_DEG[::-1]  # sweep back and forth
            for ay in arc:
                t = field_pose_target(twin.field, twin.sensor_pos, np.radians(ay), np.radians(az), r, approach)
                sol = ik.solve(t.magnet_position, t.axis, q_start=q_prev, moment=t.moment)
                q_prev = sol.q if sol.ok else q_prev
                stops.append(Stop(f"cal ay={ay} az={az} B={b * 1e3:g}mT", sol.q if sol.ok else None,
                                  {"alpha_y_deg": ay, "alpha_z_deg": az, "distance_mm": r * 1e3}, None, sol.reason))
    return stops
