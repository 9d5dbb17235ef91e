"""The ``pyniryo2`` backend: the client the seed paper used, over rosbridge (port 9090). GPLv3, deprecated
upstream since June 2025, needs roslibpy < 2 (the optional ``niryo`` extra pins it).

Joints from ``/joint_states``; moves as RobotMove action goals; learning mode, speed and stop by services.
roslibpy runs a twisted reactor in a thread of this process: one connection per process is the safe use.
Every call, the connection included, runs under a watchdog, and every reply is checked.
"""
from __future__ import annotations

import warnings

import numpy as np

from bridge.links.robot import ConnectionLost, RobotError, RobotLink, checked_joints
from bridge.links.watchdog import Overrun, Watchdog

CONNECT_TIMEOUT_S = 12.0
CALL_TIMEOUT_S = 15.0


class PyNiryo2Link(RobotLink):
    name = "pyniryo2"
    reads_while_moving = True  # joints from the /joint_states subscription, a move is an action goal
    stops_mid_move = True  # stop_move cancels the goal

    def __init__(self, host: str = "127.0.0.1", port: int = 9090, call_timeout_s: float = CALL_TIMEOUT_S):
        self.host, self.port, self.call_timeout_s = host, port, call_timeout_s
        self._robot = None
        self._velocity = None
        self._watchdog = Watchdog("pyniryo2")

    def connect(self) -> None:
        try:
            self._robot = self._watchdog.call(_client_class(), self.host, self.port, timeout_s=CONNECT_TIMEOUT_S)
        except Overrun:
            raise ConnectionLost(f"rosbridge at {self.host}:{self.port} did not complete the connection within "
                                 f"{CONNECT_TIMEOUT_S:g} s: is it a Ned2 (or its emulator)?") from None
        except Exception as err:  # noqa: BLE001 - roslibpy raises bare exceptions on connection failures
            raise ConnectionLost(f"cannot reach rosbridge at {self.host}:{self.port} ({err}): is it a Ned2 (or its "
                                 f"emulator) serving rosbridge?") from None

    def _arm(self):
        if self._robot is None:
            raise ConnectionLost("not connected to the robot")
        return self._robot.arm

    def _call(self, fn, *args):
        from pyniryo2.exceptions import RobotCommandException

        try:
            return self._watchdog.call(fn, *args, timeout_s=self.call_timeout_s)
        except Overrun:
            raise RobotError(f"the robot did not answer within {self.call_timeout_s:g} s") from None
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
        return checked_joints(q, f"the robot at {self.host}:{self.port}")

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


def _client_class():
    """pyniryo2's NiryoRobot, quiet: its deprecation notice, autobahn's connection warnings (the bridge reports
    failures itself, in one line) and the AttributeError its __del__ raises when __init__ failed are silenced."""
    import txaio

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from pyniryo2 import NiryoRobot
    txaio.set_global_log_level("critical")

    class QuietNiryoRobot(NiryoRobot):
        def __del__(self):
            try:
                super().__del__()
            except Exception:  # noqa: BLE001 - a half-built client has nothing to release
                pass

    return QuietNiryoRobot
