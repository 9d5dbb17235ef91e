"""The robot interface every backend implements (sim, pyniryo, pyniryo2), and its errors. Joints in rad."""
from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from twin.errors import MagtwinError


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

    def __enter__(self):
        self.connect()
        return self

    def __exit__(self, *exc):
        self.close()


def parse_bool(value) -> bool:
    """The Ned2's TCP server answers booleans as the strings "True"/"False" (a non-empty string is always
    truthy in Python, so never use bool() on them)."""
    if isinstance(value, bool):
        return value
    if isinstance(value, str) and value.strip().lower() in ("true", "false"):
        return value.strip().lower() == "true"
    raise RobotError(f"expected a boolean from the robot, got {value!r}")
