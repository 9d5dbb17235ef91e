"""Field quality at the sample for one magnet or several: the field, its gradient tensor and its spread.

The field of several magnets is the sum of theirs (superposition is exact for rigid, uniformly magnetised
magnets) plus the one background. ``MagnetPoses`` holds N configurations of every magnet of a bench; the
functions here take it and the sensor pose, and answer in the sensor frame (docs/field.md section 10).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twin.field.gradient import field_gradient, in_frame
from twin.field.sample import SampleSpread, sample_points, spread_of
from twin.field.sources import FieldModel, ToolField


@dataclass(frozen=True)
class MagnetPoses:
    """N configurations of M magnets: each magnet's field (its tool, no background) and its poses.

    Attributes
    ----------
    fields : tuple of M ToolField
        Each magnet's field.
    positions : tuple of M ndarray, shape (N, 3)
        Magnet centres in the world (m).
    rotations : tuple of M ndarray, shape (N, 3, 3)
        Magnet frames (magnet -> world).
    background_T : ndarray, shape (3,)
        The constant background, world frame (T), counted once.
    """

    fields: tuple[ToolField, ...]
    positions: tuple[np.ndarray, ...]
    rotations: tuple[np.ndarray, ...]
    background_T: np.ndarray

    def __len__(self) -> int:
        return len(self.positions[0])

    @classmethod
    def of(cls, fields, positions, rotations, background_T=(0.0, 0.0, 0.0)) -> "MagnetPoses":
        pos = tuple(np.atleast_2d(np.asarray(p, float)) for p in positions)
        rot = tuple(np.asarray(r, float).reshape(-1, 3, 3) for r in rotations)
        return cls(tuple(fields), pos, rot, np.asarray(background_T, float))

    def world(self, observers: np.ndarray, model: FieldModel = "exact") -> np.ndarray:
        """B (T, world) at observers (N, K, 3): K points for each of the N configurations."""
        n, k = observers.shape[:2]
        total = np.broadcast_to(self.background_T, (n * k, 3)).copy()
        flat = observers.reshape(-1, 3)
        for field, pos, rot in zip(self.fields, self.positions, self.rotations):
            total += field.world(flat, np.repeat(pos, k, 0), np.repeat(rot, k, 0), model) - field.background_T
        return total.reshape(n, k, 3)

    def gradient_world(self, observer, model: FieldModel = "exact") -> np.ndarray:
        """G (N, 3, 3) (T/m, world) at one observer (3,): the sum of each magnet's."""
        return sum(field_gradient(f, observer, p, r, model)
                   for f, p, r in zip(self.fields, self.positions, self.rotations))


def sensor_field(poses: MagnetPoses, sensor_pos, sensor_rot, model: FieldModel = "exact") -> np.ndarray:
    """B (N, 3) at the sensor point, sensor frame (T)."""
    Bw = poses.world(np.broadcast_to(np.asarray(sensor_pos, float), (len(poses), 1, 3)), model)[:, 0]
    return Bw @ np.asarray(sensor_rot, float)


def sensor_gradient(poses: MagnetPoses, sensor_pos, sensor_rot, model: FieldModel = "exact") -> np.ndarray:
    """G (N, 3, 3) at the sensor, B and x both in the sensor frame (T/m): G[n, i, j] = dB_i / dx_j."""
    return in_frame(poses.gradient_world(np.asarray(sensor_pos, float), model), sensor_rot)


def sample_spread(poses: MagnetPoses, sensor_pos, sensor_rot, size_m: float, nv_axis=None,
                  model: FieldModel = "exact") -> SampleSpread:
    """The spread over a cube of edge ``size_m`` on the sensor (``twin.field.sample``), N configurations."""
    points = sample_points(sensor_pos, sensor_rot, size_m)
    Bw = poses.world(np.broadcast_to(points, (len(poses), *points.shape)), model)
    return spread_of(Bw @ np.asarray(sensor_rot, float), size_m, nv_axis)


def quality_summary(poses: MagnetPoses, sensor_pos, sensor_rot, *, gradient: bool = False,
                    sample_size_m: float | None = None, nv_axis=None, model: FieldModel = "exact") -> dict:
    """People's units of one configuration's field quality: ``gradient_mT_per_mm`` (3 x 3, sensor frame, row i
    column j = dB_i / dx_j) when asked, and the spread over a sample (``SampleSpread.as_dict``) for a size."""
    out: dict = {}
    if gradient:
        G = sensor_gradient(poses, sensor_pos, sensor_rot, model)[0]  # T/m = mT/mm
        # not rounded: a far magnet's gradient is ~1e-4 mT/mm, and its trace and asymmetry are checked at 1e-6 of it
        out["gradient_mT_per_mm"] = G.tolist()
        out["gradient_norm_mT_per_mm"] = float(np.linalg.norm(G))
    if sample_size_m is not None:
        out.update(sample_spread(poses, sensor_pos, sensor_rot, sample_size_m, nv_axis, model).as_dict())
    return out
