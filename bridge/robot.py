"""The robot interface every backend implements (sim, pyniryo, pyniryo2), and its errors. Joints in rad."""
from __future__ import annotations

import time
from abc import ABC, abstractmethod

import numpy as np

from twin.core.errors import MagtwinError


class RobotError(MagtwinError):
    """The robot refused, failed or misbehaved."""


class ConnectionLost(RobotError):
    """The link to the robot (or the sensor) is gone."""


class RobotLink(ABC):
    name = "robot"

    @abstractmethod
    def connect(self) -> None: ...

    @abstractmethod
    def calibrate(self) -> None: ...

    @abstractmethod
    def joints(self) -> np.ndarray: ...

    @abstractmethod
    def move_joints(self, q, speed: float = 1.0) -> None:
        """Move to q (blocking) at ``speed`` (0 < speed <= 1) of the arm's maximum velocity."""

    @abstractmethod
    def set_learning_mode(self, enabled: bool) -> None: ...

    @abstractmethod
    def learning_mode(self) -> bool: ...

    @abstractmethod
    def stop(self) -> None:
        """Stop any motion and hold where the arm is."""

    @abstractmethod
    def collision_detected(self) -> bool: ...

    @abstractmethod
    def clear_collision(self) -> None: ...

    @abstractmethod
    def close(self) -> None: ...

    supports_trajectories = False  # True where execute_trajectory follows a timed trajectory as one motion

    def execute_trajectory(self, trajectory, speed: float = 1.0) -> None:
        """Follow a validated, timed trajectory as one motion (backends that can; the bridge asks
        ``supports_trajectories`` first and otherwise sends the via points one by one). An arm whose own planner
        times the motion gets the trajectory's validated via points and ``speed``."""
        raise RobotError(f"the {self.name} link does not execute trajectories")

    def settle(self, seconds: float) -> None:
        """Wait for the arm to come to rest after a move (the bridge reads the Hall sensor after it)."""
        time.sleep(seconds)

    def __enter__(self):
        self.connect()
        return self

    def __exit__(self, *exc):
        self.close()


def checked_joints(values, source: str = "the robot") -> np.ndarray:
    """Six finite joint angles (rad) from an arm's reply, or RobotError: an arm that reports NaN, a wrong count
    or text is not trusted with the next command."""
    try:
        q = np.array(values, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise RobotError(f"{source} reported joints that are not numbers: {values!r:.120}") from None
    if q.shape != (6,) or not np.all(np.isfinite(q)) or np.any(np.abs(q) > 2 * np.pi):
        raise RobotError(f"{source} reported invalid joints {np.round(q, 4).tolist()!r:.160} (six finite angles "
                         f"in rad expected)")
    return q


def parse_bool(value) -> bool:
    """The Ned2's TCP server answers booleans as the strings "True"/"False" (a non-empty string is always
    truthy in Python, so never use bool() on them)."""
    if isinstance(value, bool):
        return value
    if isinstance(value, str) and value.strip().lower() in ("true", "false"):
        return value.strip().lower() == "true"
    raise RobotError(f"expected a boolean from the robot, got {value!r}")
