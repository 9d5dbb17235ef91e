"""A tumbling NV: its axis under rotational diffusion with an optional steady drift (docs/nv.md section 7).

Rotational diffusion with coefficient D (rad^2/s): over a step dt the axis turns about a random axis
perpendicular to it by an angle whose two tangent components are independent N(0, 2 D dt), so that for small
times <theta^2> = 4 D t. A drift turns it steadily at ``drift_rad_per_s`` (a rotation vector per second, lab
frame). The path is drawn once on a fine grid from its seed; ``axis_at`` interpolates within a step, so every
strategy run against it sees the same NV.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from twin.core.rotations import perpendicular_basis

PATH_STEP_S = 0.05


def diffuse(n: np.ndarray, D_rad2_per_s: float, dt_s: float, rng: np.random.Generator) -> np.ndarray:
    """Unit vectors n (N,3) after rotational diffusion over dt: a tangent step of sd sqrt(2 D dt) per component,
    applied as a rotation (exact on the sphere for any step)."""
    e1, e2 = perpendicular_basis(n)
    s = math.sqrt(2 * D_rad2_per_s * dt_s)
    a, b = rng.normal(0, s, (2, len(n)))
    # turning n toward e1 by a is a rotation about n x e1 = e2; toward e2 by b, about n x e2 = -e1
    rotvec = a[:, None] * e2 - b[:, None] * e1
    return Rotation.from_rotvec(rotvec).apply(n)


class RotatingNV:
    """The hidden NV of the simulated bench, tumbling: a seeded path of its axis (lab frame) over ``duration_s``.

    Parameters
    ----------
    axis0 : array_like, shape (3,)
        The axis at the start.
    D_rad2_per_s : float
        Its rotational diffusion (rad^2/s).
    duration_s : float
        How long the path lasts (s).
    seed : int
        Of the path.
    drift_rad_per_s : array_like, shape (3,)
        A steady rotation on top (rad/s, lab frame).
    """

    def __init__(self, axis0, D_rad2_per_s: float, duration_s: float, seed: int = 0, drift_rad_per_s=(0, 0, 0)):
        if not (math.isfinite(D_rad2_per_s) and D_rad2_per_s >= 0):
            raise ValueError(f"the diffusion coefficient must be finite and >= 0, got {D_rad2_per_s!r}")
        rng = np.random.default_rng(seed)
        n = np.asarray(axis0, float) / np.linalg.norm(axis0)
        steps = int(math.ceil(duration_s / PATH_STEP_S)) + 1
        drift = Rotation.from_rotvec(np.asarray(drift_rad_per_s, float) * PATH_STEP_S)
        path = [n]
        for _ in range(steps):
            n = drift.apply(diffuse(n[None], D_rad2_per_s, PATH_STEP_S, rng)[0])
            path.append(n)
        self.path = np.array(path)
        self.D = D_rad2_per_s

    def axis_at(self, t_s: float) -> np.ndarray:
        """The axis at time t (s), interpolated on the path and normalised."""
        x = min(max(t_s, 0.0), (len(self.path) - 1) * PATH_STEP_S) / PATH_STEP_S
        k = min(int(x), len(self.path) - 2)
        v = self.path[k] + (x - k) * (self.path[k + 1] - self.path[k])
        return v / np.linalg.norm(v)
