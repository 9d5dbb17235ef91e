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

from twin.bench.magnet import ToolSpec
from twin.bench.ned2 import ROBOT_BODIES
from twin.core.errors import ConfigError
from twin.core.rotations import rpy_to_matrix

MAX_BACKGROUND_T = 0.1  # per component, as the command line's --background-mT
DEFAULT_SENSOR_POSITION_M = (0.38, 0.08, 0.10)  # the whole 5 mT octant is reachable from here
DEFAULT_MARGIN_M = 0.005


@dataclass(frozen=True)
class SensorPose:
    """Pose of the sensor frame (the Hall chip's axes) in the world frame.

    Attributes
    ----------
    position_m : tuple of 3 float or None
        The sensor point, world frame (m), above the table and within 5 m; None keeps the scene's ``sensor`` site.
    rpy_rad : tuple of 3 float
        Extrinsic x-y-z (roll, pitch, yaw) of the sensor axes relative to the world (rad).
    """

    position_m: tuple[float, float, float] | None = DEFAULT_SENSOR_POSITION_M  # None: keep the scene's
    rpy_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        position = () if self.position_m is None else tuple(self.position_m)
        values = position + tuple(self.rpy_rad)
        if len(values) != len(position) + 3 or len(position) not in (0, 3) or not all(math.isfinite(v) for v in values):
            raise ConfigError(f"sensor pose needs 3 finite coordinates and 3 finite angles, got "
                              f"position {self.position_m}, rpy {self.rpy_rad}")
        if max(abs(a) for a in self.rpy_rad) > 2 * math.pi + 1e-9:
            raise ConfigError(f"sensor angles {[round(math.degrees(a), 1) for a in self.rpy_rad]} deg: each within "
                              f"[-360, 360] deg")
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
    """Where the robot base stands on the table.

    Attributes
    ----------
    xy_m : tuple of 2 float
        Position of ``base_link`` on the table, world frame (m); at most 2 m from the origin.
    yaw_rad : float
        Its turn about world z (rad).
    """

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


MAX_JOINT_ZERO_RAD = math.radians(2.0)  # a joint homed further off than this needs the arm's own calibration
MAX_BODY_OFFSET_M = 0.005  # a link longer or shorter than its drawing by more is another arm


@dataclass(frozen=True)
class ArmCorrection:
    """The arm as it really is, where it differs from Niryo's drawing.

    Attributes
    ----------
    joint_zero_rad : tuple of 6 float
        How far each joint really is from the angle the arm reports (rad): the twin turns joint i by
        q_i + joint_zero_rad[i] (MuJoCo's joint ``ref`` is set to minus it), so commands and readings stay in the
        arm's own angles.
    body_offsets_m : tuple of (str, (float, float, float))
        Offsets (m, parent frame) added to the named robot bodies' positions: link-length errors, fitted by a
        calibration or drawn for a simulated bench (docs/budget.md section 2.3). The tool's own seat on the
        flange is the magnet's seat (``twin.bench.magnet.MagnetSeat``).
    """

    joint_zero_rad: tuple[float, float, float, float, float, float] = (0.0,) * 6
    body_offsets_m: tuple = ()

    def __post_init__(self) -> None:
        bodies = ROBOT_BODIES[1:]
        z = tuple(self.joint_zero_rad)
        if len(z) != 6 or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in z):
            raise ConfigError(f"joint zero offsets need 6 finite angles, got {self.joint_zero_rad!r}")
        if max(abs(v) for v in z) > MAX_JOINT_ZERO_RAD:
            raise ConfigError(f"a joint zero offset of {math.degrees(max(abs(v) for v in z)):.2f} deg: the Ned2 homes "
                              f"its joints to within {math.degrees(MAX_JOINT_ZERO_RAD):g} deg (run its calibration)")
        for item in self.body_offsets_m:
            name, offset = item
            if name not in bodies:
                raise ConfigError(f"body offset for {name!r}: not one of the arm's bodies {', '.join(bodies)}")
            if len(offset) != 3 or not all(math.isfinite(v) for v in offset) or math.hypot(*offset) > MAX_BODY_OFFSET_M:
                raise ConfigError(f"body offset of {name} must be 3 finite numbers within "
                                  f"{MAX_BODY_OFFSET_M * 1e3:g} mm, got {offset!r}")

    @property
    def is_nominal(self) -> bool:
        return not any(self.joint_zero_rad) and not self.body_offsets_m


@dataclass(frozen=True)
class Setup:
    """Everything that defines one bench, SI inside: what every ``Twin`` is built from.

    Attributes
    ----------
    scene : str or Path
        A built-in or imported scene name, or a path to a scene ``.xml`` (MJCF including the Ned2).
    tool : ToolSpec
        The magnet tool (holder, magnets, their seat).
    sensor : SensorPose or None
        The sensor pose; None keeps the scene's ``sensor`` site.
    background_T : tuple of 3 float
        Constant background field, world frame (T); a calibration puts its Hall offset here.
    margin_m : float
        Collision safety margin on every robot and tool geom (m), 0-50 mm.
    calibration : str or None
        Id of the calibration applied (``calibration.calfile``), recorded in plans.
    base : BasePose
        Where the robot base stands.
    hall_gain : tuple or None
        3x3 Hall gain and cross-axis matrix of the calibration (sensor frame), applied to readings by the bridge.
    arm : ArmCorrection
        The arm's joint zeros and link offsets (a calibration's, or a simulated bench's).
    calibration_rms_T : float or None
        The calibration's residual RMS after its fit (T, per component): how far a reading scatters about the
        calibrated prediction, which the bridge's field check scales by (None: no calibration).
    recipe : dict or None
        The setup options it was built from, files as absolute paths (``twin.bench.setup_file.SetupOptions``):
        a plan keeps them, so that ``magtwin run`` rebuilds the setup the plan was made for.

    Examples
    --------
    >>> from twin.bench.setup import Setup
    >>> Setup(scene="confocal").margin_m
    0.005
    """
    scene: str | Path = "free"
    tool: ToolSpec = field(default_factory=ToolSpec)
    sensor: SensorPose | None = None  # None: where the scene puts its ``sensor`` site
    background_T: tuple[float, float, float] = (0.0, 0.0, 0.0)  # world frame
    margin_m: float = DEFAULT_MARGIN_M  # collision safety margin on every robot and tool geom
    calibration: str | None = None  # id of the calibration applied (calibration.calfile), recorded in plans
    base: BasePose = field(default_factory=BasePose)
    hall_gain: tuple | None = None  # 3x3 Hall gain/cross-axis matrix of the calibration (sensor frame), if fitted
    arm: ArmCorrection = field(default_factory=ArmCorrection)  # joint zeros (a calibration's), link errors
    calibration_rms_T: float | None = None  # the calibration's residual RMS (T, per component), for the field check
    recipe: dict | None = field(default=None, compare=False)  # the options it was built from (plans keep them)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.margin_m) and 0 <= self.margin_m <= 0.05):
            raise ConfigError(f"collision margin must be between 0 and 50 mm, got {self.margin_m * 1e3} mm")
        if len(self.background_T) != 3 or not all(math.isfinite(b) for b in self.background_T):
            raise ConfigError(f"background field needs 3 finite components, got {self.background_T}")
        if max(abs(b) for b in self.background_T) > MAX_BACKGROUND_T:
            raise ConfigError(f"a background field of {max(abs(b) for b in self.background_T) * 1e3:.3g} mT: at most "
                              f"{MAX_BACKGROUND_T * 1e3:g} mT per component (the Earth's is 0.05 mT; a lab magnet "
                              f"nearby, a few mT)")
