"""Opening the hardware: a robot link from ``"sim"`` or ``"HOST[:PORT]"``, a Hall sensor from ``"sim"`` or a
serial device. What a user calls (``magtwin.connect_robot``, ``magtwin.connect_hall``) and what the commands
use, so every caller gets the same checks."""
from __future__ import annotations

import os
import stat
from pathlib import Path

import numpy as np

from bridge.hall import HallReading, HallSensor
from bridge.links.clients import CLIENTS, DEFAULT_CLIENT, DEFAULT_PORTS
from twin.bench.hall_model import HallModel
from twin.core.errors import ConfigError


def host_port(spec: str, default_port: int) -> tuple[str, int]:
    """(host, port) from ``HOST[:PORT]``, the port in 1..65535."""
    host, sep, port = spec.rpartition(":")
    if not sep:
        host, port = spec, ""
    if not host or any(c.isspace() for c in host):
        raise ConfigError(f"{spec!r} is not HOST[:PORT]")
    try:
        value = int(port) if port else default_port
    except ValueError:
        raise ConfigError(f"{spec!r} is not HOST[:PORT]: the port must be a whole number") from None
    if not 1 <= value <= 65535:
        raise ConfigError(f"{spec!r}: port {value} is outside 1..65535")
    return host, value


def connect_robot(spec: str = "sim", client: str = DEFAULT_CLIENT, setup=None, *, connect: bool = True,
                  joint_noise_rad: float = 0.0, seed: int = 0):
    """A robot link from its name.

    Parameters
    ----------
    spec : str
        ``"sim"`` (the twin stepped as physics) or ``"HOST[:PORT]"`` of a Ned2 or its emulator.
    client : {"pyniryo", "pyniryo2"}
        Niryo's client to talk through (port 40001, or 9090 over rosbridge).
    setup : Setup, optional
        The simulated arm's setup.
    connect : bool
        Connect before returning.
    joint_noise_rad : float
        The simulated arm's repeatability per move (sd per joint, rad).
    seed : int
        Of that noise.

    Returns
    -------
    RobotLink
        The link.

    Examples
    --------
    >>> from bridge.connect import connect_robot
    >>> robot = connect_robot("sim")
    >>> robot.joints().shape
    (6,)
    """
    if client not in CLIENTS:
        raise ConfigError(f"client must be one of {', '.join(CLIENTS)}, got {client!r}")
    if spec == "sim":
        from bridge.links.sim import SimRobot

        robot = SimRobot(setup, joint_noise_rad=joint_noise_rad, seed=seed)
    else:
        host, port = host_port(spec, DEFAULT_PORTS[client])
        if client == "pyniryo2":
            from bridge.links.pyniryo2_link import PyNiryo2Link

            robot = PyNiryo2Link(host, port)
        else:
            from bridge.links.pyniryo_link import PyNiryoLink

            robot = PyNiryoLink(host, port)
    if connect:
        robot.connect()
    return robot


def connect_hall(spec: str, twin, robot, model: HallModel = HallModel(), seed: int = 0) -> HallSensor:
    """A Hall sensor from its name, its readings corrected by the twin's calibrated gain matrix when one was fitted.

    Parameters
    ----------
    spec : str
        ``"sim"`` (the twin's field for the robot's joints through the Hall model) or a serial device (the 2GO kit).
    twin : Twin
        The (calibrated) twin.
    robot : RobotLink
        The arm, whose joints the simulated sensor follows.
    model : HallModel
        The simulated sensor's reading model.
    seed : int
        Of its noise.

    Returns
    -------
    HallSensor
        The sensor.
    """
    if spec == "sim":
        from bridge.hall import SimHall

        hall = SimHall(twin, robot, model, seed=seed)
    else:
        from bridge.hall import SerialHall

        path = Path(spec)
        if not path.exists():
            raise ConfigError(f"Hall device {spec} does not exist (give sim or a serial device, e.g. /dev/ttyACM0)")
        if not stat.S_ISCHR(os.stat(path).st_mode):
            raise ConfigError(f"Hall device {spec} is not a serial device (a character device such as /dev/ttyACM0)")
        hall = SerialHall(spec)
    return calibrated_hall(hall, twin)


def calibrated_hall(hall: HallSensor, twin) -> HallSensor:
    """``hall`` with its readings corrected by the twin's calibrated gain matrix (as is when none was fitted, or
    when it is corrected already)."""
    gain = twin.setup.hall_gain
    if isinstance(hall, CalibratedHall) or gain is None or np.allclose(gain, np.eye(3)):
        return hall
    return CalibratedHall(hall, np.asarray(gain, float), twin.sensor_rot.T @ twin.field.background_T)


class CalibratedHall(HallSensor):
    """Readings corrected by a fitted gain matrix K (sensor frame): the calibration model is b = K B + o, so
    what the twin predicts (B + o, the offset being in its background) is K^-1 (b - o) + o."""

    def __init__(self, inner: HallSensor, gain: np.ndarray, offset_T: np.ndarray):
        self.inner, self.offset_T = inner, np.asarray(offset_T, float)
        self.inverse = np.linalg.inv(np.asarray(gain, float))

    def read(self, n: int = 8) -> HallReading:
        r = self.inner.read(n)
        B = self.inverse @ (r.B_T - self.offset_T) + self.offset_T
        std = np.sqrt(np.diag(self.inverse @ np.diag(r.std_T**2) @ self.inverse.T))
        return HallReading(B, std, r.n, r.saturated, r.garbage_lines)

    def close(self) -> None:
        self.inner.close()
