"""Everything that defines one bench: scene, tool, sensor pose, background field, safety margin. SI inside."""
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

    @property
    def rotation(self) -> np.ndarray:
        return rpy_to_matrix(self.rpy_rad)


@dataclass(frozen=True)
class Setup:
    scene: str | Path = "free"
    tool: ToolSpec = field(default_factory=ToolSpec)
    sensor: SensorPose | None = None  # None: where the scene puts its ``sensor`` site
    background_T: tuple[float, float, float] = (0.0, 0.0, 0.0)  # world frame
    margin_m: float = DEFAULT_MARGIN_M  # collision safety margin on every robot and tool geom
    calibration: str | None = None  # id of the calibration applied (calibration.calfile), recorded in plans

    def __post_init__(self) -> None:
        if not (math.isfinite(self.margin_m) and 0 <= self.margin_m <= 0.05):
            raise ConfigError(f"collision margin must be between 0 and 50 mm, got {self.margin_m * 1e3} mm")
        if len(self.background_T) != 3 or not all(math.isfinite(b) for b in self.background_T):
            raise ConfigError(f"background field needs 3 finite components, got {self.background_T}")
