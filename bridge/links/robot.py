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
    # True where joints() may be called from another thread while a move blocks (the sim's lock, pyniryo2's topic);
    # pyniryo's one socket answers one call at a time (``bridge.links.shared.SharedLink`` serialises them)
    reads_while_moving = False
    stops_mid_move = False  # True where stop() cuts a move short (pyniryo 1.2 has no stop: the move finishes)

    def execute_trajectory(self, trajectory, speed: float = 1.0) -> None:
        """Follow a validated, timed trajectory as one motion (backends that can; the bridge asks
        ``supports_trajectories`` first and otherwise sends the via points one by one). An arm whose own planner
        times the motion gets the trajectory's validated via points and ``speed``."""
        raise RobotError(f"the {self.name} link does not execute trajectories")

    def settle(self, seconds: float) -> None:
        """Wait until the arm is at rest after a move, by its state, not a timer (the bridge reads the Hall sensor
        after it): at least ``seconds``, and until the joints it reports have stayed within ``REST_RAD`` of each
        other for ``REST_WINDOW_S``; RobotError when it is still moving after ``REST_TIMEOUT_S``
        (``docs/bridge.md`` section 2)."""
        start = time.monotonic()
        readings: list[tuple[float, np.ndarray]] = []
        while True:
            now = time.monotonic()
            readings.append((now, np.asarray(self.joints(), float)))
            if now - start >= seconds and at_rest(readings, now):
                return
            if now - start > seconds + REST_TIMEOUT_S:
                spread = np.ptp(np.array([q for t, q in readings if t >= now - REST_WINDOW_S]), axis=0)
                raise RobotError(f"the arm is still moving {REST_TIMEOUT_S:g} s after its move ended (joints "
                                 f"changing by up to {np.degrees(spread.max()):.3f} deg over {REST_WINDOW_S:g} s)")
            time.sleep(REST_POLL_S)

    def __enter__(self):
        self.connect()
        return self

    def __exit__(self, *exc):
        self.close()


REST_RAD = 3e-3  # two ticks of the wrist's Dynamixel encoders (4096 per turn, 1.5 mrad each): still, as read
REST_WINDOW_S = 0.2  # ... over this long (an arm creeping 15 mrad/s or faster is seen moving)
REST_POLL_S = 0.04
REST_TIMEOUT_S = 10.0


def at_rest(readings, now: float) -> bool:
    """Whether ``readings`` ((time s, joints) in order, the last taken at ``now``) show the arm still: watched for
    at least REST_WINDOW_S, and every reading of the last REST_WINDOW_S, with the one just before it, within
    REST_RAD of the others on every joint."""
    if now - readings[0][0] < REST_WINDOW_S:
        return False
    first = max(k for k, (t, _) in enumerate(readings) if t <= now - REST_WINDOW_S)
    window = np.array([q for _, q in readings[first:]])
    return bool(np.all(np.ptp(window, axis=0) <= REST_RAD))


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
