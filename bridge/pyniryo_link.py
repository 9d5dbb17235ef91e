"""The ``pyniryo`` backend: Niryo's maintained TCP client (pyniryo 1.2.x, GPLv3, the optional ``niryo`` extra).

Traps handled (niryo-protocols.md): booleans arrive as the strings "True"/"False"; joints travel as
joint_0..joint_5 (JointsPosition does that); the port is a fixed constant (overridden on the instance before
connecting); the velocity percentage is clamped to 1..100; the socket has no timeout once connected, so every
call runs under a watchdog, and a move that does not finish in time ends the link with RobotError.
pyniryo has no stop command: the bridge keeps each move short (one via-point) and stops by not sending more.
"""
from __future__ import annotations

import concurrent.futures as cf

import numpy as np

from bridge.robot import ConnectionLost, RobotError, RobotLink, parse_bool
from twin.planning import VELOCITY_LIMITS


class PyNiryoLink(RobotLink):
    name = "pyniryo"

    def __init__(self, host: str = "127.0.0.1", port: int = 40001, call_timeout_s: float = 10.0):
        self.host, self.port, self.call_timeout_s = host, port, call_timeout_s
        self._robot = None
        self._pool = cf.ThreadPoolExecutor(max_workers=1, thread_name_prefix="pyniryo")
        self._velocity = None
        self._q_last = None

    def _call(self, fn, *args, timeout_s: float | None = None):
        from pyniryo import NiryoRobotException
        from pyniryo.api.exceptions import ClientNotConnectedException, HostNotReachableException

        if self._robot is None:
            raise ConnectionLost("not connected to the robot")
        future = self._pool.submit(fn, *args)
        try:
            return future.result(timeout=timeout_s or self.call_timeout_s)
        except cf.TimeoutError:
            self._abandon()
            raise RobotError(f"the robot did not answer within {timeout_s or self.call_timeout_s:.1f} s") from None
        except (HostNotReachableException, ClientNotConnectedException, ConnectionError, OSError) as err:
            self._abandon()
            raise ConnectionLost(f"lost the robot at {self.host}:{self.port}: {err}") from None
        except NiryoRobotException as err:
            raise RobotError(str(err)) from None

    def _abandon(self) -> None:
        """Drop a connection whose call hangs or failed: a new connect() is needed."""
        robot, self._robot = self._robot, None
        try:
            robot.close_connection()
        except Exception:  # noqa: BLE001
            pass
        self._pool.shutdown(wait=False, cancel_futures=True)
        self._pool = cf.ThreadPoolExecutor(max_workers=1, thread_name_prefix="pyniryo")

    def connect(self) -> None:
        from pyniryo import NiryoRobot
        from pyniryo.api.exceptions import ClientNotConnectedException

        robot = NiryoRobot(verbose=False)
        robot._NiryoRobot__port = self.port  # TCP_PORT is a fixed constant in pyniryo
        try:
            robot.connect(self.host)
        except ClientNotConnectedException as err:
            raise ConnectionLost(f"cannot connect to the robot at {self.host}:{self.port}: {err}") from None
        self._robot = robot

    def calibrate(self) -> None:
        self._call(self._robot.calibrate_auto, timeout_s=120)

    def joints(self) -> np.ndarray:
        return np.array(list(self._call(self._robot.get_joints)), float)

    def move_joints(self, q, speed: float = 1.0) -> None:
        from pyniryo import JointsPosition

        q = np.asarray(q, float)
        percent = int(np.clip(round(speed * 100), 1, 100))
        if percent != self._velocity:
            self._call(self._robot.set_arm_max_velocity, percent)
            self._velocity = percent
        start = self._q_last if self._q_last is not None else self.joints()
        expected = float(np.max(np.abs(q - start) / (VELOCITY_LIMITS * speed)))
        self._call(self._robot.move, JointsPosition(*q.tolist()), timeout_s=5 + 4 * expected)
        self._q_last = q

    def set_learning_mode(self, enabled: bool) -> None:
        self._call(self._robot.set_learning_mode, bool(enabled))
        self._q_last = None

    def learning_mode(self) -> bool:
        return parse_bool(self._call(self._robot.get_learning_mode))

    def stop(self) -> None:
        self._q_last = None  # nothing to send: pyniryo 1.2 has no stop command; moves are one via-point long

    def collision_detected(self) -> bool:
        return parse_bool(self._call(lambda: self._robot.collision_detected))

    def clear_collision(self) -> None:
        self._call(self._robot.clear_collision_detected)

    def close(self) -> None:
        if self._robot is not None:
            try:
                self._robot.close_connection()
            finally:
                self._robot = None
        self._pool.shutdown(wait=False, cancel_futures=True)
