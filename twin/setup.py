"""Everything that defines one bench: scene, robot base pose, tool, sensor pose, background field, safety margin.
SI inside.

Frames: **world** is the scene's (the table top at z = 0); the robot's ``base_link`` stands at ``base`` in it
(a position on the table and a yaw about world z; by default the origin, so world = base frame). Joint angles
and the Ned2's own Cartesian frame are relative to ``base_link``; fields, targets and the sensor are in world
(or sensor) coordinates whatever the base pose.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from twin.errors import ConfigError
from twin.magnet import ToolSpec
from twin.rotations import rpy_to_matrix

DEFAULT_SENSOR_POSITION_M = (0.38, 0.08, 0.10)  # the whole 5 mT octant is reachable from here
DEFAULT_MARGIN_M = 0.005


@dataclass(frozen=True)
class SensorPose:
    """Pose of the sensor frame (Hall chip axes) in the world frame (robot base)."""

    position_m: tuple[float, float, float] | None = DEFAULT_SENSOR_POSITION_M  # None: keep the scene's
    rpy_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        position = () if self.position_m is None else tuple(self.position_m)
        values = position + tuple(self.rpy_rad)
        if len(values) != len(position) + 3 or len(position) not in (0, 3) or not all(math.isfinite(v) for v in values):
            raise ConfigError(f"sensor pose needs 3 finite coordinates and 3 finite angles, got "
                              f"position {self.position_m}, rpy {self.rpy_rad}")
        if position and position[2] <= 0:
            raise ConfigError(f"sensor z must be above the table (z > 0 m), got {self.position_m[2]} m")
        if position and max(abs(v) for v in position) > 5.0:
            raise ConfigError(f"sensor position {tuple(round(v, 3) for v in position)} m is out of any lab "
                              f"(|x|, |y|, |z| <= 5 m)")

    @property
    def rotation(self) -> np.ndarray:
        return rpy_to_matrix(self.rpy_rad)


@dataclass(frozen=True)
class BasePose:
    """Where the robot base stands: (x, y) on the table (m, world frame) and its yaw about world z (rad)."""

    xy_m: tuple[float, float] = (0.0, 0.0)
    yaw_rad: float = 0.0

    def __post_init__(self) -> None:
        values = tuple(self.xy_m) + (self.yaw_rad,)
        if len(values) != 3 or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in values):
            raise ConfigError(f"robot base pose needs a finite x, y and yaw, got {self.xy_m}, {self.yaw_rad}")
        if max(abs(v) for v in self.xy_m) > 2.0:
            raise ConfigError(f"robot base at {tuple(round(v * 1e3) for v in self.xy_m)} mm is off any table "
                              f"(|x|, |y| <= 2000 mm)")

    @property
    def is_origin(self) -> bool:
        return self.xy_m == (0.0, 0.0) and self.yaw_rad == 0.0

    @property
    def rotation(self) -> np.ndarray:
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    @property
    def position(self) -> np.ndarray:
        return np.array([self.xy_m[0], self.xy_m[1], 0.0])

    def to_base(self, points_world) -> np.ndarray:
        """World points (..., 3) in the base frame."""
        return (np.asarray(points_world, float) - self.position) @ self.rotation

    def to_world(self, points_base) -> np.ndarray:
        return np.asarray(points_base, float) @ self.rotation.T + self.position


@dataclass(frozen=True)
class Setup:
    scene: str | Path = "free"
    tool: ToolSpec = field(default_factory=ToolSpec)
    sensor: SensorPose | None = None  # None: where the scene puts its ``sensor`` site
    background_T: tuple[float, float, float] = (0.0, 0.0, 0.0)  # world frame
    margin_m: float = DEFAULT_MARGIN_M  # collision safety margin on every robot and tool geom
    calibration: str | None = None  # id of the calibration applied (calibration.calfile), recorded in plans
    base: BasePose = field(default_factory=BasePose)
    hall_gain: tuple | None = None  # 3x3 Hall gain/cross-axis matrix of the calibration (sensor frame), if fitted

    def __post_init__(self) -> None:
        if not (math.isfinite(self.margin_m) and 0 <= self.margin_m <= 0.05):
            raise ConfigError(f"collision margin must be between 0 and 50 mm, got {self.margin_m * 1e3} mm")
        if len(self.background_T) != 3 or not all(math.isfinite(b) for b in self.background_T):
            raise ConfigError(f"background field needs 3 finite components, got {self.background_T}")
