"""One link used by two threads: the instrument's commands and a console's reads of where the arm is.

A link whose ``reads_while_moving`` is False (pyniryo's one socket answers one call at a time, and a second
connection waits behind the move on the Ned2's server too) has every call serialised by a lock here, and a reader
that must not wait behind a move asks ``joints_now``, which answers from the link when it is free and otherwise
with the last joints it reported (``fresh`` False). ``stop`` never waits for the lock: it must reach the arm
while a move holds it.
"""
from __future__ import annotations

import threading
import time

import numpy as np

from bridge.links.robot import RobotLink


class SharedLink(RobotLink):
    """``link`` with its calls serialised (when it needs it) and its last reported joints kept."""

    def __init__(self, link: RobotLink):
        self.link = link
        self.name = link.name
        self.supports_trajectories = link.supports_trajectories
        self.reads_while_moving, self.stops_mid_move = True, link.stops_mid_move
        self._lock = threading.RLock()
        self._serial = not link.reads_while_moving
        self._last: tuple[float, np.ndarray] | None = None

    def _locked(self, fn, *args):
        if not self._serial:
            return fn(*args)
        with self._lock:
            return fn(*args)

    def joints_now(self) -> tuple[np.ndarray, bool]:
        """(joints, fresh): read now when the link is free, else the last joints any call reported."""
        if not self._serial:
            return self.joints(), True
        if self._lock.acquire(blocking=False):
            try:
                return self.joints(), True
            finally:
                self._lock.release()
        if self._last is None:
            return self.joints(), True  # nothing known yet: wait for the link once
        return self._last[1].copy(), False

    def joints(self) -> np.ndarray:
        q = self._locked(self.link.joints)
        self._last = (time.monotonic(), np.asarray(q, float).copy())
        return q

    def true_joints(self) -> np.ndarray:  # the simulated arm's ground truth, for its simulated Hall sensor
        return getattr(self.link, "true_joints", self.joints)()

    def connect(self) -> None:
        self._locked(self.link.connect)

    def calibrate(self) -> None:
        self._locked(self.link.calibrate)

    def move_joints(self, q, speed: float = 1.0) -> None:
        self._locked(self.link.move_joints, q, speed)

    def execute_trajectory(self, trajectory, speed: float = 1.0) -> None:
        self._locked(self.link.execute_trajectory, trajectory, speed)

    def settle(self, seconds: float) -> None:
        self._locked(self.link.settle, seconds)

    def set_learning_mode(self, enabled: bool) -> None:
        self._locked(self.link.set_learning_mode, enabled)

    def learning_mode(self) -> bool:
        return self._locked(self.link.learning_mode)

    def stop(self) -> None:
        self.link.stop()

    def collision_detected(self) -> bool:
        return self._locked(self.link.collision_detected)

    def clear_collision(self) -> None:
        self._locked(self.link.clear_collision)

    def close(self) -> None:
        self.link.close()
