"""The homogeneity objective for one arm: among a target's candidate designs, the one whose field strays least
over the sample (docs/field.md section 10).

A single dipole cannot cancel its own gradient (its Frobenius norm is 3 mu0 |m| sqrt(2 + 4 cos^2 theta) /
(4 pi r^4), never zero), so the choice only moves along what the candidates offer: the distance (fixed by |B|
for a given direction), the direction of the magnet from the sensor (on the axis, where G/|B| is lowest), the
roll and the arm's branch.
"""
from __future__ import annotations

import numpy as np

from twin.design.base import Candidates, Design, choose
from twin.field.quality import MagnetPoses, sample_spread


def design_spreads(twin, designs: list[Design], size_m: float, nv_axis=None) -> np.ndarray:
    """The spread (T) over a cube of edge ``size_m`` on the sensor of each design's configuration, (len,); NaN
    for a failed design."""
    ok = [d.ok and d.q is not None for d in designs]
    out = np.full(len(designs), np.nan)
    if any(ok):
        Q = np.array([d.q for d, good in zip(designs, ok) if good])
        _, _, pos, rot = twin.magnet_poses(Q)
        poses = MagnetPoses.of([twin.field], [pos], [rot], twin.field.background_T)
        out[np.flatnonzero(ok)] = sample_spread(poses, twin.sensor_pos, twin.sensor_rot, size_m, nv_axis).spread_T
    return out


def most_uniform(twin, c: Candidates, size_m: float, q_prev=None) -> tuple[Design, float]:
    """The candidate of ``c`` with the least spread over the sample (the default choice's rule among equals),
    and that spread (T); a failed Design and NaN when there is none."""
    if not c.designs:
        return choose(c, q_prev), float("nan")
    spreads = design_spreads(twin, c.designs, size_m)
    best = float(np.nanmin(spreads))
    equal = [d for d, s in zip(c.designs, spreads) if s <= best * (1 + 1e-9)]
    return choose(Candidates(c.method, c.B_target, equal), q_prev), best
