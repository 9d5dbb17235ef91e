"""The field across a sample: how far it strays over a cube centred on the sensor (docs/field.md section 10).

The sample is a cube of edge ``size_m`` centred on the sensor point, its edges along the sensor's axes. Its field
is evaluated on an n x n x n lattice over the cube (corners, edge and face points and the centre; n = 5 by
default), and the spread is the largest of, over the lattice,

* ``spread_T``: |B(x) - B(centre)|,
* ``angle_rad``: the angle between B(x) and B(centre),
* ``broadening_Hz``: gamma (max - min) of B(x) . n, n the NV axis (sensor frame): how far an ensemble's ODMR line
  of that axis broadens (its shift is gamma B_par to first order; gamma = 28.03 GHz/T).

A field linear across the cube (a gradient and nothing more) strays most at the corners, which the lattice holds;
the lattice's inner points catch curvature.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

GAMMA_NV_HZ_PER_T = 28.03e9  # the NV's electron gyromagnetic ratio, as calibration.nv.spin uses it
SAMPLE_LATTICE = 5  # points per edge of the lattice over the sample
MAX_SAMPLE_SIZE_M = 0.02  # a sample wider than 20 mm is not "at the sensor" any more


def cube_offsets(size_m: float, n: int = SAMPLE_LATTICE) -> np.ndarray:
    """Points of an n x n x n lattice over a cube of edge ``size_m`` centred on the origin, (n^3, 3) (m); the
    centre is row 0."""
    t = np.linspace(-size_m / 2, size_m / 2, n)
    grid = np.stack(np.meshgrid(t, t, t, indexing="ij"), -1).reshape(-1, 3)
    centre = np.argmin(np.linalg.norm(grid, axis=1))
    return np.concatenate([grid[centre:centre + 1], np.delete(grid, centre, 0)])


def sample_points(sensor_pos, sensor_rot, size_m: float, n: int = SAMPLE_LATTICE) -> np.ndarray:
    """The lattice of ``cube_offsets`` in the world (K, 3): sensor point + R_s offset."""
    return np.asarray(sensor_pos, float) + cube_offsets(size_m, n) @ np.asarray(sensor_rot, float).T


@dataclass(frozen=True)
class SampleSpread:
    """How the field strays over a sample (arrays of shape (N,) for N configurations, or floats).

    Attributes
    ----------
    size_m : float
        The cube's edge (m).
    spread_T : ndarray
        The largest |B(x) - B(centre)| (T).
    angle_rad : ndarray
        The largest angle between B(x) and B(centre) (rad).
    broadening_Hz : ndarray
        gamma (max - min) of B(x) . n over the sample (Hz), n the NV axis.
    nv_axis : ndarray, shape (N, 3)
        The NV axis used (sensor frame, unit): the one given, else the centre field's direction.
    """

    size_m: float
    spread_T: np.ndarray
    angle_rad: np.ndarray
    broadening_Hz: np.ndarray
    nv_axis: np.ndarray

    def as_dict(self, i: int | None = None) -> dict:
        """People's units (mT, deg, MHz) of configuration ``i`` (or of the only one)."""
        k = 0 if i is None else i
        return {"sample_size_mm": round(self.size_m * 1e3, 6), "spread_mT": round(float(self.spread_T[k]) * 1e3, 6),
                "spread_angle_deg": round(float(np.degrees(self.angle_rad[k])), 6),
                "odmr_broadening_MHz": round(float(self.broadening_Hz[k]) * 1e-6, 6),
                "nv_axis_sensor": [round(float(v), 9) for v in self.nv_axis[k]]}


def spread_of(B_sample: np.ndarray, size_m: float, nv_axis=None) -> SampleSpread:
    """The spread of fields B_sample (N, K, 3) (T, sensor frame; column 0 the centre's) over K lattice points.

    ``nv_axis`` (3,) in the sensor frame, or None for each configuration's centre field direction."""
    B = np.asarray(B_sample, float)
    centre = B[:, :1]
    spread = np.max(np.linalg.norm(B - centre, axis=2), axis=1)
    norms = np.linalg.norm(B, axis=2)
    cos = np.sum(B * centre, axis=2) / np.maximum(norms * norms[:, :1], 1e-300)
    angle = np.max(np.arccos(np.clip(cos, -1.0, 1.0)), axis=1)
    if nv_axis is None:
        axis = centre[:, 0] / np.maximum(norms[:, :1], 1e-300)
    else:
        axis = np.broadcast_to(np.asarray(nv_axis, float) / np.linalg.norm(nv_axis), centre[:, 0].shape)
    along = np.einsum("nkc,nc->nk", B, axis)
    broadening = GAMMA_NV_HZ_PER_T * (along.max(1) - along.min(1))
    return SampleSpread(size_m, spread, angle, broadening, np.array(axis))
