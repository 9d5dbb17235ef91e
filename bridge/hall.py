"""Hall sensors: the interface, the simulated TLE493D, and the serial reader for the 2GO kit.

Readings are in the sensor frame, tesla. ``read(n)`` averages n samples; a saturated sample (|B| component at
the +-160 mT linear limit) is reported, not averaged away.
"""
from __future__ import annotations

import re
import termios
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from bridge.links.robot import ConnectionLost
from twin.bench.hall_model import LSB_T, SATURATION_T, HallModel
from twin.core.errors import MagtwinError


class HallError(MagtwinError):
    """The sensor gave no usable reading."""


@dataclass(frozen=True)
class HallReading:
    B_T: np.ndarray  # mean, sensor frame
    std_T: np.ndarray
    n: int
    saturated: bool
    garbage_lines: int = 0


class HallSensor(ABC):
    @abstractmethod
    def read(self, n: int = 8) -> HallReading: ...

    def close(self) -> None:
        pass


@dataclass(frozen=True)
class TemperatureDrift:
    """A simulated lab warming by ``K_per_s`` from the start: each axis's offset drifts by ``offset_T_per_K``
    (3,) and the magnet's polarization by ``polarization_per_K`` (docs/budget.md section 2.6)."""

    K_per_s: float
    offset_T_per_K: tuple
    polarization_per_K: float


class SimHall(HallSensor):
    """The twin's field at the sensor for the robot's current joints (its true ones when the robot knows them,
    ``SimRobot.true_joints``), read through the Hall model (the chip's gains, noise, LSB quantisation,
    saturation at +-160 mT, the TLE493D's linear range), drifting with the lab's temperature when ``drift``."""

    def __init__(self, twin, robot, model: HallModel = HallModel(), seed: int = 0,
                 drift: TemperatureDrift | None = None):
        self.twin, self.robot, self.model, self.drift = twin, robot, model, drift
        self.rng = np.random.default_rng(seed)

    def true_field(self) -> np.ndarray:
        """The field at the chip (T, sensor frame) before its gains: what an NV at the sample would see."""
        q = getattr(self.robot, "true_joints", self.robot.joints)()
        B = self.twin.state(q).B_sensor
        if self.drift is None:
            return B
        dT = self.drift.K_per_s * getattr(self.robot, "sim_time_s", 0.0)
        background = self.twin.sensor_rot.T @ self.twin.field.background_T
        return (B - background) * (1 + self.drift.polarization_per_K * dT) + background

    def _offset(self) -> np.ndarray:
        if self.drift is None:
            return np.zeros(3)
        return np.asarray(self.drift.offset_T_per_K) * self.drift.K_per_s * getattr(self.robot, "sim_time_s", 0.0)

    def read(self, n: int = 8) -> HallReading:
        samples = self.model.samples(self.true_field(), n, self.rng, self._offset())
        return HallReading(samples.mean(0), samples.std(0), n, self.model.saturated(samples))


class ArmsSimHall(SimHall):
    """``SimHall`` for several arms: the sum of every arm's magnet at the sensor (``twin.model.arms.Arms``) for the
    arms' current joints (their true ones when the links know them), through the same Hall model."""

    def __init__(self, arms, robots, model: HallModel = HallModel(), seed: int = 0):
        super().__init__(arms.twins[0], robots[0], model, seed)
        self.arms, self.robots = arms, list(robots)

    def true_field(self) -> np.ndarray:
        return self.arms.field_sensor([getattr(r, "true_joints", r.joints)() for r in self.robots])


# --- serial -------------------------------------------------------------------------------------------------

_VALUE = re.compile(r"Value\s+([XYZ])\s+is:\s*([-+]?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?)\s*mT", re.I)
_NUM = r"[-+]?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?"
_SEMI = re.compile(rf"^\s*({_NUM})\s*;\s*({_NUM})\s*;\s*({_NUM})\s*$")
_CSV = re.compile(rf"^\s*(\d+)\s*,\s*({_NUM})\s*,\s*({_NUM})\s*,\s*({_NUM})\s*(?:,\s*({_NUM}))?\s*$")


class LineParser:
    """Samples (mT) from the text lines of the three firmwares:

    * Infineon XENSIV TLx493D library example: ``Value X is: -0.65 mT``, ``Value Y is: ...``, ``Value Z is: ...``
      (with ``Temperature is: ...`` lines between samples);
    * the old TLE493D ``Cartesian`` example: ``x ; y ; z`` in mT;
    * magtwin's firmware (``tools/tle493d_2go.ino``): ``t_ms,bx,by,bz,T`` CSV, mT and deg C.

    Anything else is counted as garbage and skipped."""

    def __init__(self):
        self._partial: dict[str, float] = {}
        self.garbage = 0

    def feed(self, line: str):
        m = _VALUE.search(line)
        if m:
            self._partial[m.group(1).upper()] = float(m.group(2))
            if len(self._partial) == 3:
                sample = np.array([self._partial["X"], self._partial["Y"], self._partial["Z"]])
                self._partial = {}
                return sample
            return None
        for pattern, cols in ((_CSV, slice(1, 4)), (_SEMI, slice(0, 3))):
            m = pattern.match(line)
            if m:
                return np.array([float(g) for g in m.groups()[cols]])
        if line.strip() and not line.strip().lower().startswith("temperature"):
            self.garbage += 1
        return None


STEADY_SIGMAS = 5.0  # a sample this many of the chip's sigmas (plus one LSB) from the others is not the same field


def steady(samples: np.ndarray, sigma_T: float, lsb_T: float = LSB_T) -> bool:
    """Whether ``samples`` (n, 3; T) are all one field seen through the chip's noise: every sample within
    STEADY_SIGMAS sigma plus one LSB of their median on every axis. Samples that disagree (some taken at another
    pose: a device's buffer that survived the flush, a magnet still moving) are not averaged into a reading."""
    return bool(np.all(np.abs(samples - np.median(samples, axis=0)) <= STEADY_SIGMAS * sigma_T + lsb_T))


class SerialHall(HallSensor):
    """A 2GO kit (or any of the firmwares above) on a serial port, read with pyserial. Reconnects when the
    device disappears and comes back; raises ConnectionLost after ``reconnect_s`` without it.

    A reading is the mean of the last ``n`` samples once they agree (``steady``, with the chip's per-sample
    ``sigma_T``): samples read before them, from another pose, are dropped; HallError when no ``n`` agree within
    ``timeout_s``."""

    def __init__(self, device: str, baud: int = 115200, timeout_s: float = 2.0, reconnect_s: float = 3.0,
                 sigma_T: float = HallModel().sample_sigma_T):
        self.device, self.baud, self.timeout_s, self.reconnect_s = device, baud, timeout_s, reconnect_s
        self.sigma_T = sigma_T
        self._port = None
        self.parser = LineParser()
        self.dropped = 0  # samples read but left out of a reading because the later ones disagreed with them

    def _open(self):
        import serial

        deadline = time.monotonic() + self.reconnect_s
        while True:
            try:
                self._port = serial.Serial(self.device, self.baud, timeout=0.2)
                self._port.reset_input_buffer()
                return
            except (serial.SerialException, OSError) as err:
                if time.monotonic() > deadline:
                    raise ConnectionLost(f"Hall sensor {self.device}: {err}") from None
                time.sleep(0.1)

    def read(self, n: int = 8) -> HallReading:
        import serial

        if self._port is None:
            self._open()
        else:
            try:  # lines queued while the arm moved belong to earlier poses: read fresh samples only
                self._port.reset_input_buffer()
            except (serial.SerialException, OSError, termios.error):  # termios: the tty went away
                self._port = None
                self._open()
        self.parser = LineParser()  # a partial 'Value X/Y/Z' block from before the flush is dropped
        samples = []
        deadline = time.monotonic() + self.timeout_s
        while len(samples) < n or not steady(np.array(samples[-n:]) * 1e-3, self.sigma_T):
            if time.monotonic() > deadline:
                raise self._timeout(samples, n)
            try:
                raw = self._port.readline()
            except (serial.SerialException, OSError, termios.error):
                self._port = None
                self._open()  # raises ConnectionLost when it does not come back
                continue
            if not raw:
                continue
            sample = self.parser.feed(raw.decode("utf-8", "replace"))
            if sample is not None and np.all(np.isfinite(sample)) and np.all(np.abs(sample) < 1e4):
                samples.append(sample)
            elif sample is not None:
                self.parser.garbage += 1  # "1e999 ; 0 ; 0" parses but is no field
        self.dropped += len(samples) - n
        s = np.array(samples[-n:]) * 1e-3
        return HallReading(s.mean(0), s.std(0), n, bool(np.any(np.abs(s) >= SATURATION_T)), self.parser.garbage)

    def _timeout(self, samples: list, n: int) -> HallError:
        if len(samples) < n:
            return HallError(f"Hall sensor {self.device}: {len(samples)} of {n} samples in {self.timeout_s:g} s "
                             f"({self.parser.garbage} unreadable lines)")
        spread = np.ptp(np.array(samples[-n:]), axis=0)
        return HallError(f"Hall sensor {self.device}: no {n} samples in a row agree within {self.timeout_s:g} s "
                         f"(the last {n} spread by {np.round(spread, 3).tolist()} mT, the chip's noise "
                         f"{self.sigma_T * 1e3:.2f} mT): is the magnet, the arm or the sensor moving?")

    def close(self) -> None:
        if self._port is not None:
            self._port.close()
            self._port = None
