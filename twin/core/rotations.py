"""Rotation helpers. Conventions: matrices act on column vectors (v_parent = R v_child); quaternions are
MuJoCo's (w, x, y, z) unless a name says ``xyzw``; rpy is URDF/ROS fixed-axis roll-pitch-yaw,
R = Rz(yaw) Ry(pitch) Rx(roll)."""
from __future__ import annotations

import numpy as np

from twin.core.lazy import lazy_module

transform = lazy_module("scipy.spatial.transform")  # scipy.spatial costs 0.3 s: imported on first use



def rpy_to_matrix(rpy) -> np.ndarray:
    return transform.Rotation.from_euler("xyz", rpy).as_matrix()  # scipy lower case = extrinsic = URDF rpy


def wxyz_from_matrix(R) -> np.ndarray:
    return np.roll(transform.Rotation.from_matrix(R).as_quat(), 1, axis=-1)


def angle_between(a, b) -> np.ndarray:
    """Angle (rad) between vectors along the last axis; robust near 0 and pi."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    cross = np.linalg.norm(np.cross(a, b), axis=-1)
    return np.arctan2(cross, np.sum(a * b, axis=-1))


def frames_with_x(axes: np.ndarray) -> np.ndarray:
    """Rotation matrices (N,3,3) whose x column is each axis and whose y column is horizontal (world z is the
    reference; world y for vertical axes). Any roll would do: this one is just deterministic."""
    x = np.asarray(axes, float).reshape(-1, 3)
    x = x / np.linalg.norm(x, axis=1, keepdims=True)
    ref = np.where(np.abs(x[:, 2:3]) > 0.999, [[0.0, 1.0, 0.0]], [[0.0, 0.0, 1.0]])
    y = np.cross(ref, x)
    y /= np.linalg.norm(y, axis=1, keepdims=True)
    return np.stack([x, y, np.cross(x, y)], axis=-1)


def perpendicular_basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors (..., 3) perpendicular to the unit vectors n (..., 3) and to each other (right-handed
    with n: e1 x e2 = n)."""
    n = np.asarray(n, float)
    helper = np.where(np.abs(n[..., 2:3]) < 0.9, [0.0, 0.0, 1.0], [1.0, 0.0, 0.0])
    e1 = np.cross(helper, n)
    e1 /= np.linalg.norm(e1, axis=-1, keepdims=True)
    return e1, np.cross(n, e1)


def cone_directions(axis, half_angle_rad: float, azimuths_rad) -> np.ndarray:
    """Unit vectors (K, 3) at ``half_angle_rad`` from the unit vector ``axis`` (3,), at the given azimuths about
    it (measured from ``perpendicular_basis``'s first vector)."""
    axis = np.asarray(axis, float)
    e1, e2 = perpendicular_basis(axis)
    phi = np.asarray(azimuths_rad, float)[:, None]
    return np.cos(half_angle_rad) * axis + np.sin(half_angle_rad) * (np.cos(phi) * e1 + np.sin(phi) * e2)


def fibonacci_sphere(n: int) -> np.ndarray:
    """n quasi-uniform unit vectors."""
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    phi = np.pi * (1 + 5**0.5) * i
    rho = np.sqrt(1 - z * z)
    return np.column_stack([rho * np.cos(phi), rho * np.sin(phi), z])
