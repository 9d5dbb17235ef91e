"""Target lists people write: a CSV of (alpha_y_deg, alpha_z_deg) pose targets, or of field vectors."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from twin.core.errors import ConfigError
from twin.core.textfiles import read_csv_columns

MAX_TARGETS = 20_000


def read_angle_targets(path: Path | str) -> list[tuple[float, float]]:
    """(alpha_y_deg, alpha_z_deg) per row, in file order; each inside its allowed range."""
    if not Path(path).suffix and not Path(path).exists():
        raise ConfigError(f"--targets must be octant, full or a CSV file; {path} is neither")
    cols = read_csv_columns(path, ["alpha_y_deg", "alpha_z_deg"], "targets file")
    ay, az = cols["alpha_y_deg"], cols["alpha_z_deg"]
    if len(ay) > MAX_TARGETS:
        raise ConfigError(f"{path}: {len(ay)} targets, more than the {MAX_TARGETS} one plan takes")
    for name, values, lo, hi in (("alpha_y_deg", ay, -90, 90), ("alpha_z_deg", az, -180, 180)):
        bad = np.flatnonzero((values < lo) | (values > hi))
        if len(bad):
            raise ConfigError(f"{path}: row {bad[0] + 2}: {name} = {values[bad[0]]:g} is outside [{lo}, {hi}]")
    return list(zip(ay.tolist(), az.tolist()))


def read_magnet_targets(path: Path | str) -> tuple[np.ndarray, np.ndarray]:
    """Magnet centres (N, 3) in m and axes (N, 3), unit, world frame, from a CSV with x_mm, y_mm, z_mm, ax, ay,
    az (one target per row)."""
    cols = read_csv_columns(path, ["x_mm", "y_mm", "z_mm", "ax", "ay", "az"], "targets file")
    centres = np.column_stack([cols["x_mm"], cols["y_mm"], cols["z_mm"]]) * 1e-3
    axes = np.column_stack([cols["ax"], cols["ay"], cols["az"]])
    if len(centres) > MAX_TARGETS:
        raise ConfigError(f"{path}: {len(centres)} targets, more than the {MAX_TARGETS} one command takes")
    norm = np.linalg.norm(axes, axis=1)
    bad = np.flatnonzero(norm < 1e-9)
    if len(bad):
        raise ConfigError(f"{path}: row {bad[0] + 2}: the axis (ax, ay, az) is zero; give a direction")
    far = np.flatnonzero(np.abs(centres).max(axis=1) > 5.0)
    if len(far):
        raise ConfigError(f"{path}: row {far[0] + 2}: the centre is more than 5 m from the origin (units are mm)")
    if np.all(np.abs(centres) < 1e-3):  # every centre within 1 mm of the base: metres typed where mm belong
        raise ConfigError(f"{path}: every centre is within 1 mm of the robot base ({np.abs(centres).max() * 1e3:.3g} mm "
                          f"at most): the columns x_mm, y_mm, z_mm are millimetres (metres written?)")
    return centres, axes / norm[:, None]
