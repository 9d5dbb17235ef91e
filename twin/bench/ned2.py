"""Facts about the Niryo Ned2 that more than one module needs: joints, limits, speeds and the safety margins.

Sources are in ``docs/ned2.md`` (numbers taken from Niryo's URDF and robot configuration, never its files).
The margins form one chain, checked by ``tests/test_ned2.py``: everything IK and planning produce (inside
``PLANNING_LIMIT_MARGIN_RAD`` of the limits, via-points at most ``PLAN_STEP_RAD`` apart) passes the bridge's
safety gate (``GATE_LIMIT_MARGIN_RAD``, ``GATE_MAX_STEP_RAD``), and the gate re-checks collisions at
``DENSE_STEP_RAD``.
"""
from __future__ import annotations

import functools
import xml.etree.ElementTree as ET

import numpy as np

JOINTS = tuple(f"joint_{i}" for i in range(1, 7))
ROBOT_BODIES = ("base_link", "shoulder_link", "arm_link", "elbow_link", "forearm_link", "wrist_link", "hand_link")

# MoveIt joint_limits.yaml for the real robot (docs/ned2.md section 3): rad/s and rad/s^2.
VELOCITY_LIMITS = np.array([1.57, 1.047, 1.57, 3.14, 3.14, 3.14])
ACCELERATION_LIMITS = np.array([2.0, 0.8, 2.0, 3.0, 3.0, 3.0])

PLANNING_LIMIT_MARGIN_RAD = 0.012  # IK and plans stay this far inside the joint limits
GATE_LIMIT_MARGIN_RAD = 0.010  # the safety gate refuses anything closer to a limit than this
PLAN_STEP_RAD = 0.25  # no joint moves more than this between two via-points of a plan (one command each)
GATE_MAX_STEP_RAD = 0.30  # the gate refuses longer commands
DENSE_STEP_RAD = 0.01  # paths are re-checked for collisions at this resolution
SPEED_CAP = 0.5  # fraction of the maximum joint velocity the bridge ever commands
NED2_REPEATABILITY_M = 0.5e-3  # docs/ned2.md: +-0.5 mm (ISO 9283 RP)
REPEATABILITY_TO_SIGMA = 3.6  # ISO 9283 RP = mean + 3 sd of the distance from the barycentre: 3.6 sigma in 3-D
ARM_LEVER_M = 0.35  # shoulder to magnet at the octant poses, to turn a position repeatability into joint noise
JOINT_REPEATABILITY_RAD = NED2_REPEATABILITY_M / REPEATABILITY_TO_SIGMA / ARM_LEVER_M  # docs/budget.md 2.3

WRIST_REACH_M = 0.4586  # max distance of the joint-5 anchor (wrist centre) from the joint-2 anchor
SHOULDER_M = np.array([0.0, 0.0, 0.1663])  # joint-2 anchor in the base frame


@functools.cache
def _keyframe(name: str) -> tuple[float, ...]:
    from twin.core.assets import asset

    root = ET.parse(asset("mjcf", "ned2.xml")).getroot()
    for key in root.iter("key"):
        if key.get("name") == name:
            return tuple(float(v) for v in key.get("qpos", "").split())
    raise KeyError(f"ned2.xml has no keyframe {name!r}")


def home() -> np.ndarray:
    """The Ned2's home pose (rad), read from the ``home`` keyframe of ``assets/mjcf/ned2.xml``."""
    return np.array(_keyframe("home"))


HOME = home()
HOME.flags.writeable = False  # shared: copy before changing
