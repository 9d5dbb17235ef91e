"""Rotation helpers. Conventions: matrices act on column vectors (v_parent = R v_child); quaternions are
MuJoCo's (w, x, y, z) unless a name says ``xyzw``; rpy is URDF/ROS fixed-axis roll-pitch-yaw,
R = Rz(yaw) Ry(pitch) Rx(roll)."""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def rpy_to_matrix(rpy) -> np.ndarray:
    return Rotation.from_euler("xyz", rpy).as_matrix()  # scipy lower case = extrinsic = URDF rpy


def wxyz_from_matrix(R) -> np.ndarray:
    return np.roll(Rotation.from_matrix(R).as_quat(), 1, axis=-1)


def angle_between(a, b) -> np.ndarray:
    """Angle (rad) between vectors along the last axis; robust near 0 and pi."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    cross = np.linalg.norm(np.cross(a, b), axis=-1)
    return np.arctan2(cross, np.sum(a * b, axis=-1))
