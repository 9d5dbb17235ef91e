"""The ``pyniryo2`` backend: the client the seed paper used, over rosbridge (port 9090). GPLv3, deprecated
upstream since June 2025, needs roslibpy < 2 (the optional ``niryo`` extra pins it).

Joints from ``/joint_states``; moves as RobotMove action goals; learning mode, speed and stop by services.
roslibpy runs a twisted reactor in a thread of this process: one connection per process is the safe use.
"""
from __future__ import annotations

import warnings

import numpy as np

from bridge.robot import ConnectionLost, RobotError, RobotLink


class PyNiryo2Link(RobotLink):
    name = "pyniryo2"

    def __init__(self, host: str = "127.0.0.1", port: int = 9090):
        self.host, self.port = host, port
        self._robot = None
        self._velocity = None

    def connect(self) -> None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # its deprecation notice
            from pyniryo2 import NiryoRobot
        try:
            self._robot = NiryoRobot(self.host, self.port)
        except Exception as err:  # noqa: BLE001 - roslibpy raises bare exceptions on connection failures
            raise ConnectionLost(f"cannot reach rosbridge at {self.host}:{self.port}: {err}") from None

    def _arm(self):
        if self._robot is None:
            raise ConnectionLost("not connected to the robot")
        return self._robot.arm

    def _call(self, fn, *args):
        from pyniryo2.exceptions import RobotCommandException

        try:
            return fn(*args)
        except RobotCommandException as err:
            raise RobotError(str(err)) from None
        except Exception as err:  # noqa: BLE001 - roslibpy timeouts and dropped sockets
            raise ConnectionLost(f"pyniryo2: {type(err).__name__}: {err}") from None

    def calibrate(self) -> None:
        self._call(self._arm().calibrate_auto)

    def joints(self) -> np.ndarray:
        q = self._call(self._arm().get_joints)
        if q is None:
            raise ConnectionLost("no /joint_states message from the robot")
        return np.array(q, float)

    def move_joints(self, q, speed: float = 1.0) -> None:
        percent = int(np.clip(round(speed * 100), 1, 100))
        if percent != self._velocity:
            self._call(self._arm().set_arm_max_velocity, percent)
            self._velocity = percent
        self._call(self._arm().move_joints, [float(v) for v in q])

    def set_learning_mode(self, enabled: bool) -> None:
        self._call(self._arm().set_learning_mode, bool(enabled))

    def learning_mode(self) -> bool:
        return bool(self._call(self._arm().get_learning_mode))

    def stop(self) -> None:
        if self._robot is not None:
            try:
                self._arm().stop_move()
            except Exception:  # noqa: BLE001 - stopping must not raise
                pass

    def collision_detected(self) -> bool:
        return False  # pyniryo2 exposes no collision flag; the twin's checks and the tracking error stand in

    def clear_collision(self) -> None:
        pass

    def close(self) -> None:
        if self._robot is not None:
            try:
                client = self._robot._NiryoRobot__client
                client.should_run = False  # stop pyniryo2's 10 Hz ping thread before the socket closes
                import time

                time.sleep(0.15)
                self._robot.end()
            except Exception:  # noqa: BLE001
                pass
            self._robot = None
