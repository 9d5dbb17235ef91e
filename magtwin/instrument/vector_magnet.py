"""``VectorMagnet``: the robot, its magnet and the calibrated twin, seen as a three-axis vector magnet.

A measurement script says ``magnet.set_field([0, 0, 5e-3])`` between two ODMR sweeps and waits for it, as it
would with a coil supply. Each request is designed (a free pose making the field, ``twin.design``), planned from
where the arm is, validated whole by the safety gate, executed one gated via-point at a time, and checked: the
field the calibrated twin predicts at the arm's **measured** configuration, corrected for the servos' sag under
the tool's weight, and the Hall sensor's reading when one is connected. Every request and stop is logged like
``magtwin run`` (JSON Lines, fsynced; ``magtwin runlog csv`` reads it).

Units: tesla and radians (mT and degrees are for people, at the command line). Frames: ``sensor`` (the sensor
site's frame, what the Hall chip measures), ``world`` (the table), ``nv`` (z along the NV axis set by
``set_nv_axis``, x towards the strain reference, ``calibration.nv.spin.nv_frame``). The requested field is the total
field at the sensor, background included.

Examples
--------
>>> import magtwin
>>> with magtwin.VectorMagnet(robot="sim", scene="confocal", hall="sim") as magnet:  # doctest: +SKIP
...     result = magnet.set_field([0.0, 3e-3, -4e-3])
...     print(f"{result.angle_error_deg:.2f} deg, {result.magnitude_error_T * 1e3:.3f} mT")
"""
from __future__ import annotations

import math
import os
import threading
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bridge.connect import calibrated_hall, connect_hall, connect_robot
from bridge.motion import MotionStopped, correct_sag, gated_path, send, send_smooth
from bridge.refine import refine_with_hall
from bridge.runs.log import LOG_NAME, RunLog, check_new_log
from bridge.runs.run import Tolerances, checked_stop, stop_record
from bridge.safety import SafetyGate
from calibration.calfile import apply_calibration, load_calibration
from calibration.nv.spin import nv_frame
from twin.bench.setup import Setup
from twin.core.assets import magtwin_home
from twin.core.errors import ConfigError, MagtwinError
from twin.design import FieldDesigner
from twin.design.base import FieldMatch
from twin.field.quality import MagnetPoses, sample_spread, sensor_gradient
from twin.field.sample import MAX_SAMPLE_SIZE_M
from twin.field.targets import direction
from twin.model.twin import Twin
from twin.planning.plans import setup_fingerprint

FRAMES = ("sensor", "world", "nv")
ANGLE_TOL_DEG = 0.5  # what set_field promises at the measured configuration (the design tolerance)
MAGNITUDE_TOL_T = 0.05e-3
FEED_FORWARD_RANGE_RAD = 0.3  # the last pose's sag predicts a pose this near (per joint) well enough
SAG_ROOM_M = 2e-3  # clearance beyond the margin a pose needs for the sag correction (~1 mrad over ~0.5 m)
HALL_SAMPLES = 8
MAX_HALL_SAMPLES = 4096  # a minute of the kit's stream: more is a mistake, not a measurement


@dataclass(frozen=True)
class FieldResult(FieldMatch):
    """What a ``set_field`` achieved (sensor frame, tesla): a ``FieldMatch`` of the calibrated twin's prediction
    at the measured joints against the target.

    Attributes
    ----------
    B_target_T : ndarray, shape (3,)
        The field asked for.
    B_predicted_T : ndarray, shape (3,)
        The calibrated twin's field at the arm's measured joints.
    B_measured_T : ndarray, shape (3,), or None
        The Hall reading (None without a sensor).
    q_rad : ndarray, shape (6,)
        The measured joints.
    method : str
        The design method that made the pose.
    seconds : float
        How long the request took.
    refine : RefineResult or None
        With ``refine=True``, the closed-loop finish: the reading's errors before and after (``bridge.refine``).
    gradient_T_per_m : ndarray, shape (3, 3)
        The field's gradient at the sensor at the measured joints, G[i, j] = dB_i / dx_j, sensor frame (T/m, the
        same number as mT/mm).
    spread : SampleSpread or None
        How the field strays over the sample (``twin.field.sample``), when the magnet was given a
        ``sample_size_m``.
    """

    B_target_T: np.ndarray
    B_predicted_T: np.ndarray
    B_measured_T: np.ndarray | None
    q_rad: np.ndarray
    method: str
    seconds: float
    refine: object = None
    gradient_T_per_m: np.ndarray | None = None
    spread: object = None

    ok = True  # a result is always of a reached pose (FieldMatch's errors are nan otherwise)

    @property
    def B_target(self) -> np.ndarray:  # FieldMatch's names
        return self.B_target_T

    @property
    def B_achieved(self) -> np.ndarray:
        return self.B_predicted_T

    @property
    def angle_error_deg(self) -> float:
        return math.degrees(self.angle_error_rad)

    @property
    def magnitude_error_T(self) -> float:
        return self.amplitude_error_T

    @property
    def within_tolerance(self) -> bool:
        return self.angle_error_deg <= ANGLE_TOL_DEG and self.magnitude_error_T <= MAGNITUDE_TOL_T


@dataclass(frozen=True)
class FieldReading:
    """The field now.

    Attributes
    ----------
    q_rad : ndarray, shape (6,)
        The arm's measured joints.
    B_predicted_T : ndarray, shape (3,)
        The calibrated twin's field there, sensor frame (T).
    B_measured_T : ndarray, shape (3,), or None
        The Hall reading, when a sensor is connected (T).
    """

    q_rad: np.ndarray
    B_predicted_T: np.ndarray
    B_measured_T: np.ndarray | None


@dataclass(frozen=True)
class FieldLimits:
    """|B| the magnet makes at the sensor with its face clear of it, within the arm's reach.

    Attributes
    ----------
    min_T, max_T : float
        The range (T).
    """

    min_T: float
    max_T: float


class VectorMagnet:
    """The robot as a three-axis vector magnet: ``set_field(B_T)`` designs, plans, gates, moves and checks.

    Parameters
    ----------
    robot : str or RobotLink
        ``"sim"``, ``"HOST[:PORT]"`` (a Ned2 or ``magtwin emulate ned2``), or a connected ``RobotLink``.
    scene : str, optional
        A built-in or imported scene (or give a whole ``setup``).
    calibration : str or Path, optional
        A ``cal.toml`` from ``magtwin calibrate fit``.
    hall : None, str or HallSensor
        ``"sim"``, a serial device, or a sensor (its readings corrected by the calibration's gains).
    client : {"pyniryo", "pyniryo2"}
        Niryo's client for a ``HOST[:PORT]`` robot.
    setup : Setup, optional
        Instead of ``scene``.
    speed : float
        Fraction of the maximum joint velocity (at most the gate's cap, 0.5).
    log_dir : str or Path, optional
        Where the session log goes (default ``$MAGTWIN_HOME/sessions/<time>``).
    method : str
        The design method (default ``auto``).
    prefer : {"clearance", "travel"}
        Among free poses with room for the sag correction: the design's balance of clearance and joint travel, or
        the least travel (small, fast moves when following a moving target).
    motion : {"smooth", "stops"}
        Each move as one time-optimal motion where the arm executes trajectories (``docs/planning.md`` section
        8), with the last pose's sag fed forward into the command; or a rest-to-rest move per via point.
    sample_size_m : float, optional
        The edge of the sample (m, a cube on the sensor): each ``set_field`` result then says how the field strays
        over it (``FieldResult.spread``). The gradient at the sensor is in every result.

    Attributes
    ----------
    twin : Twin
        The calibrated twin.
    robot : RobotLink
        The arm.
    hall : HallSensor or None
        The sensor.
    field_limits : FieldLimits
        What the magnet can make at the sensor.

    Examples
    --------
    >>> import magtwin
    >>> with magtwin.VectorMagnet(robot="sim", scene="confocal", hall="sim") as magnet:  # doctest: +SKIP
    ...     result = magnet.set_field([0.0, 3e-3, -4e-3])
    """

    def __new__(cls, *args, robots=None, **kwargs):
        """``VectorMagnet(robots=[...], setup=...)``: several arms as one vector magnet
        (``magtwin.instrument.arms_magnet.ArmsVectorMagnet``); otherwise the one-arm instrument."""
        if robots is None:
            return super().__new__(cls)
        from magtwin.instrument.arms_magnet import ArmsVectorMagnet

        if args:
            raise ConfigError("VectorMagnet(robots=[...]) takes its other arguments by name (setup=, hall=, ...)")
        return ArmsVectorMagnet(robots, **kwargs)

    def __init__(self, robot="sim", scene: str | None = None, calibration=None, hall=None, *, client: str = "pyniryo",
                 setup=None, speed: float = 0.3, log_dir=None, method: str = "auto", prefer: str = "clearance",
                 motion: str = "smooth", sample_size_m: float | None = None):
        _check_kinds(robot=robot, scene=scene, calibration=calibration, hall=hall, setup=setup, log_dir=log_dir)
        if sample_size_m is not None and not (isinstance(sample_size_m, (int, float)) and not isinstance(
                sample_size_m, bool) and 0 < sample_size_m <= MAX_SAMPLE_SIZE_M):
            raise ConfigError(f"sample_size_m must be None or within (0, {MAX_SAMPLE_SIZE_M:g}] m, got {sample_size_m!r}")
        self.sample_size_m = sample_size_m
        self.setup = _setup(scene, setup, calibration)
        self.twin = Twin(self.setup)
        self.designer = FieldDesigner(self.twin)
        self.gate = SafetyGate(self.twin, self.designer.checker)
        if not (isinstance(speed, (int, float)) and 0 < speed <= self.gate.speed_cap):
            raise ConfigError(f"speed must be in (0, {self.gate.speed_cap:g}] of the arm's maximum, got {speed!r}")
        if prefer not in ("clearance", "travel"):
            raise ConfigError(f"prefer must be 'clearance' or 'travel', got {prefer!r}")
        if motion not in ("smooth", "stops"):
            raise ConfigError(f"motion must be 'smooth' or 'stops', got {motion!r}")
        self.speed, self.method, self.prefer = speed, method, prefer
        self.tolerances = Tolerances(motion=motion)
        self._sag = np.zeros(6)  # what the servos fell short of the last command by, at rest (rad)
        self._lock, self._stop = threading.Lock(), threading.Event()
        self._worker: _Worker | None = None
        self._nv_rotation: np.ndarray | None = None
        self._requests = 0
        self.robot, self.hall = _connect(robot, client, hall, self.twin)
        self._owns_robot, self._owns_hall = isinstance(robot, str), isinstance(hall, (str, Path))
        self._q = self.robot.joints()
        try:
            self.log = _open_log(log_dir, self.twin, self.robot.name, calibration)
        except OSError as err:  # an unwritable or impossible folder: one line, and nothing left connected
            self._close_links()
            raise ConfigError(f"log_dir {log_dir}: the session log cannot be written there "
                              f"({err.strerror or err}); give a folder you can write") from None

    # --- frames ---------------------------------------------------------------------------------------------
    def set_nv_axis(self, axis=None, *, alpha_y_deg: float | None = None, alpha_z_deg: float | None = None,
                    fit=None, strain_azimuth_rad: float = 0.0) -> np.ndarray:
        """The NV axis (sensor frame) for ``frame="nv"``: a vector, the paper's angles (deg) or an ``NVFit``.
        Returns the unit axis."""
        given = [axis is not None, alpha_y_deg is not None or alpha_z_deg is not None, fit is not None]
        if sum(given) != 1:
            raise ConfigError("give the NV axis one way: axis=, alpha_y_deg= and alpha_z_deg=, or fit=")
        if fit is not None:
            axis = fit.axis
        elif axis is None:
            axis = direction(np.radians(alpha_y_deg or 0.0), np.radians(alpha_z_deg or 0.0))
        a = _vector(axis, "the NV axis")
        if not np.any(a):
            raise ConfigError(f"the NV axis must be 3 finite components, not all zero; got {a.tolist()}")
        a = a / np.max(np.abs(a))  # a direction: scaled first, so that [1e308, 1e308, 0] does not overflow its norm
        self._nv_rotation = nv_frame(a, strain_azimuth_rad)
        return self._nv_rotation[:, 2].copy()

    def to_sensor(self, B_T, frame: str = "sensor") -> np.ndarray:
        """A field given in ``frame`` as sensor-frame components (T); ConfigError for a bad field or frame."""

        B = _vector(B_T)
        if frame == "sensor":
            return B
        if frame == "world":
            return self.twin.sensor_rot.T @ B
        if frame == "nv":
            if self._nv_rotation is None:
                raise ConfigError('frame="nv" needs the NV axis first: set_nv_axis(...)')
            return self._nv_rotation @ B
        raise ConfigError(f"frame must be one of {', '.join(FRAMES)}, got {frame!r}")

    # --- the field ------------------------------------------------------------------------------------------
    @property
    def field_limits(self) -> FieldLimits:
        lo, hi = self.designer.limits.field_range_T(self.twin.field)
        return FieldLimits(lo, hi)

    def set_field(self, B_T, frame: str = "sensor", wait: bool = True, refine: bool = False) -> FieldResult | None:
        """Put the field ``B_T`` (T, in ``frame``) on the sensor. Refused before any motion (``ConfigError``,
        ``FieldUnreachable``) when it is beyond the magnet or has no free pose in this scene. Blocks until the
        field is there and returns what was achieved; with ``wait=False`` returns at once (``is_ramping``,
        ``wait``). ``refine=True`` (needs a Hall sensor at the sample) finishes in closed loop: small gated
        corrections from the reading and the twin's field Jacobian until the reading is within tolerance
        (``bridge.refine``)."""
        self._check_open("set_field")
        if refine and self.hall is None:
            raise ConfigError("refine=True corrects the pose from the Hall reading: connect a Hall sensor (hall=...)")
        B_sensor = self.to_sensor(B_T, frame)
        self._lock.acquire()
        try:
            self._stop.clear()
            design = self._design(B_sensor)
        except BaseException:
            self._lock.release()
            raise
        if wait:
            try:
                return self._go(design, B_sensor, frame, refine)
            finally:
                self._lock.release()
        self._worker = _Worker(lambda: self._go(design, B_sensor, frame, refine), self._lock.release)
        return None

    def is_ramping(self) -> bool:
        """True while a ``set_field(..., wait=False)`` is moving the arm."""
        return self._worker is not None and self._worker.is_alive()

    def wait(self, timeout_s: float | None = None) -> FieldResult | None:
        """Wait for the last non-blocking ``set_field``: its result, or the error that ended it (``TimeoutError``
        when it is still moving after ``timeout_s``; None waits as long as the move takes)."""
        if timeout_s is not None and not (isinstance(timeout_s, (int, float)) and 0 <= timeout_s < math.inf):
            raise ConfigError(f"wait(timeout_s) takes None or a finite number of seconds >= 0, got {timeout_s!r}")
        return None if self._worker is None else self._worker.result(timeout_s)

    def get_field(self, hall_samples: int = HALL_SAMPLES) -> FieldReading:
        """The field now: the twin's at the arm's measured joints, and the Hall reading of ``hall_samples``
        samples (a whole number 1..MAX_HALL_SAMPLES) when a sensor is connected."""
        self._check_open("get_field")
        if isinstance(hall_samples, bool) or not isinstance(hall_samples, (int, np.integer)) \
                or not 1 <= hall_samples <= MAX_HALL_SAMPLES:
            raise ConfigError(f"get_field(hall_samples) takes a whole number of samples 1..{MAX_HALL_SAMPLES}, got "
                              f"{hall_samples!r:.40}")
        with self._lock:
            return self._read(hall_samples)

    def _read(self, hall_samples: int) -> FieldReading:
        self._q = self.robot.joints()
        reading = self.hall.read(hall_samples) if self.hall is not None else None
        return FieldReading(self._q.copy(), self.twin.state(self._q).B_sensor, None if reading is None else reading.B_T)

    def read_if_idle(self, hall_samples: int = 4) -> FieldReading | None:
        """``get_field(hall_samples)`` when no request holds the arm, else None at once (a display polls this;
        it never waits behind a move)."""
        self._check_open("read_if_idle")
        if not self._lock.acquire(blocking=False):
            return None
        try:
            return self._read(hall_samples)
        finally:
            self._lock.release()

    def joints(self) -> np.ndarray:
        """The arm's measured configuration (rad) after the last move."""
        self._check_open("joints")
        return self._q.copy()

    def park(self) -> None:
        """Move (planned, gated) to the Ned2's home pose."""
        self._check_open("park")
        with self._lock:
            self._stop.clear()
            self._move(self.twin.robot.home_rad, "park")

    def stop(self) -> None:
        """Stop the arm where it is, from any thread; a move in progress ends with ``MotionStopped``."""
        self._stop.set()
        try:
            self.robot.stop()
        except Exception:  # noqa: BLE001 - the link may be what failed; the event stops the next command
            pass

    def close(self) -> None:
        """Stop a move in progress, end the session log and close the links this instrument opened; a second
        call does nothing, and every other method then raises ``ConfigError``. A ``set_field`` in another thread
        is stopped and finished (its caller gets ``MotionStopped``) before anything is closed."""
        if getattr(self, "_closed", False):
            return
        self._closed = True
        self.stop()
        with self._lock:  # whatever request holds the arm ends (stopped) before its links and log go
            pass
        if self._worker is not None:
            self._worker.join()
        self.log.append({"type": "close", "requests": self._requests})
        self.log.close()
        self._close_links()

    def _close_links(self) -> None:
        for part, owned in ((self.hall, self._owns_hall), (self.robot, self._owns_robot)):
            if part is not None and owned:  # a link the caller connected stays the caller's to close
                part.close()

    def _check_open(self, what: str) -> None:
        if getattr(self, "_closed", False):
            raise ConfigError(f"VectorMagnet.{what}: this instrument is closed; make a new VectorMagnet")

    def __enter__(self) -> "VectorMagnet":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # --- the steps of a request ----------------------------------------------------------------------------
    def _design(self, B_sensor):
        design = self._choose(self.designer.validate_target(B_sensor))
        if not design.within_tolerance:
            raise FieldUnreachable(f"{np.round(B_sensor * 1e3, 3).tolist()} mT (sensor frame) has no free pose in "
                                   f"scene {self.setup.scene}: {design.reason}")
        return design

    def _choose(self, B_sensor):
        """A design with room beyond the margin for the sag correction (a pose right at the margin could not take
        the correcting command): the design's own choice (clearance and joint travel) from the first method that
        has such poses, or with ``prefer="travel"`` the nearest of any method's; failing that, the first
        method's choice."""
        room = self.setup.margin_m + SAG_ROOM_M  # clearance_m is the distance to the nearest obstacle
        return self.designer.design(self.method, B_sensor, self._q, min_clearance_m=room, prefer=self.prefer)

    def _go(self, design, B_sensor, frame, refine: bool = False) -> FieldResult:
        t0 = time.perf_counter()
        self._requests += 1
        index = self._requests
        self.log.append({"type": "field_request", "index": index, "frame": frame, "method": design.method,
                         "B_target_mT": (B_sensor * 1e3).round(6).tolist(), "q_design": design.q.tolist()})
        finish = None
        try:
            q_sent = self._move(design.q, f"field {index}", feed_forward=True)
            q_cmd = self._correct_sag(design.q, B_sensor, q_commanded=q_sent)
            if refine:
                finish = refine_with_hall(self.twin, self.robot, self.hall, self.gate, q_cmd, B_sensor, self.speed,
                                          stop=self._stop, settle_s=self.tolerances.settle_s, log=self.log)
                q_cmd, self._q = finish.q_cmd, self.robot.joints()
            reading = self._check_stop(index, q_cmd, B_sensor)
        except BaseException as err:
            self._stopped(err)
            raise
        B_meas = None if reading is None else (reading.B_T if finish is None else finish.B_measured_T)
        gradient, spread = self._quality(self._q)
        return FieldResult(B_sensor, self.twin.state(self._q).B_sensor, B_meas, self._q.copy(), design.method,
                           time.perf_counter() - t0, finish, gradient, spread)

    def _quality(self, q) -> tuple[np.ndarray, object]:
        """The gradient at the sensor (T/m, sensor frame) and the spread over the sample (or None) at q."""
        _, _, pos, rot = self.twin.magnet_poses(q[None])
        poses = MagnetPoses.of([self.twin.field], [pos], [rot], self.twin.field.background_T)
        gradient = sensor_gradient(poses, self.twin.sensor_pos, self.twin.sensor_rot)[0]
        if self.sample_size_m is None:
            return gradient, None
        return gradient, sample_spread(poses, self.twin.sensor_pos, self.twin.sensor_rot, self.sample_size_m)

    def _move(self, q_target, label: str, feed_forward: bool = False) -> np.ndarray:
        """Move to ``q_target`` through the gate, as one smooth motion where the arm executes trajectories;
        with ``feed_forward``, commanding the target plus the sag the servos showed at the last pose (a nearby
        pose sags alike, so the arm lands on the target without a second move; ``docs/bridge.md`` section 7).
        Returns what was commanded."""
        where = f"to {label}"
        q_now = self.robot.joints()
        q_goal = np.asarray(q_target, float)
        q_ff = q_goal + self._sag
        near = np.max(np.abs(q_goal - q_now)) < FEED_FORWARD_RANGE_RAD
        if feed_forward and near and self.gate.allows(q_now, q_ff[None], self.speed):
            q_goal, via = q_ff, self.gate.check(q_now, q_ff[None], self.speed, where=where)  # straight, gated
        else:
            via = gated_path(self.twin, self.gate, q_now, q_goal, self.speed, where=where)
        self.log.append({"type": "move", "label": label, "from": q_now.tolist(), "to": q_goal.tolist(),
                         "n_via": len(via)})
        if self.tolerances.motion == "smooth" and self.robot.supports_trajectories and len(via):
            if self._stop.is_set():
                raise MotionStopped(f"stopped on request {where}")
            send_smooth(self.robot, self.gate, np.vstack([q_now, via]), self.speed, where=where)
        else:
            send(self.robot, via, self.speed, stop=self._stop, where=where)
        self.robot.settle(self.tolerances.settle_s)
        self._q = self.robot.joints()
        return q_goal

    def _correct_sag(self, q_target, B_target, q_commanded=None) -> np.ndarray:
        """The servos' sag under the tool's weight corrected (``bridge.motion.correct_sag``); the command. What
        the servos fell short by is kept for the next move's feed-forward."""
        q_cmd = correct_sag(self.twin, self.robot, self.gate, q_target, B_target, self.speed, stop=self._stop,
                            settle_s=self.tolerances.settle_s, log=self.log, q_commanded=q_commanded)
        self._q = self.robot.joints()
        self._sag = q_cmd - self._q
        return q_cmd

    def _check_stop(self, index, q_cmd, B_target):
        """The arm at rest, the sensor read and the field checked (``bridge.runs.run.checked_stop``), logged; the
        reading (None without a sensor), or FieldCheckFailed."""
        check = checked_stop(self.twin, self.robot, self.hall, q_cmd, self.tolerances, f"field {index}", self.log)
        self._q = check.q_meas
        target = {"B_target_mT": (B_target * 1e3).round(6).tolist()}
        record = stop_record(index, f"field {index}", q_cmd, self._q, check.B_expected_T, check.reading, target)
        if check.failure:
            self.log.append({"type": "waypoint_failed", "reason": check.failure, **record})
            raise FieldCheckFailed(check.failure)
        self.log.append({"type": "waypoint", **record})
        return check.reading

    def _stopped(self, err: BaseException) -> None:
        """The arm held where it is and the log told why, whatever ended the request."""
        try:
            self.robot.stop()
        except Exception:  # noqa: BLE001 - the link may be what failed
            pass
        try:
            self._q = self.robot.joints()
        except Exception:  # noqa: BLE001
            pass
        reason = "interrupted (Ctrl-C)" if isinstance(err, KeyboardInterrupt) else str(err) or type(err).__name__
        self.log.append({"type": "stop", "reason": reason, "kind": type(err).__name__})


class FieldUnreachable(MagtwinError):
    """No free pose makes the requested field in this scene; nothing moved."""


class FieldCheckFailed(MagtwinError):
    """The arm reached the pose but a check (tracking, Hall saturation, measured field) failed; it was stopped."""


class _Worker(threading.Thread):
    """A move in the background: its result or error kept for ``wait``; ``done`` runs when it ends."""

    def __init__(self, fn, done):
        super().__init__(daemon=True, name="magtwin-vector-magnet")
        self._fn, self._done, self._result, self._error = fn, done, None, None
        self.start()

    def run(self) -> None:
        try:
            self._result = self._fn()
        except BaseException as err:  # noqa: BLE001 - handed to whoever waits
            self._error = err
        finally:
            self._done()

    def result(self, timeout_s: float | None):
        self.join(timeout_s)
        if self.is_alive():
            raise TimeoutError(f"the move is still going after {timeout_s:g} s")
        if self._error is not None:
            raise self._error
        return self._result


def _vector(B_T, what: str = "a field") -> np.ndarray:
    """A request's vector as a (3,) float array (a field in tesla, an axis); a string, even a numeric one, is
    refused (it is a unit mix-up waiting to happen: "5" read as 5 T)."""
    text = (str, bytes)
    unit = " in tesla" if what == "a field" else ""
    if isinstance(B_T, text) or (isinstance(B_T, np.ndarray) and B_T.dtype.kind in "USO" and
                                 any(isinstance(b, text) for b in B_T.ravel().tolist())) or (
            isinstance(B_T, (list, tuple)) and any(isinstance(b, text) for b in B_T)):
        raise ConfigError(f"{what} is three numbers{unit}, not text: got {B_T!r:.80}")
    try:
        B = np.asarray(B_T, dtype=float).reshape(-1)
    except (TypeError, ValueError, OverflowError):
        raise ConfigError(f"{what} is three numbers{unit}, got {B_T!r:.80}") from None
    if B.shape != (3,) or not np.all(np.isfinite(B)):
        raise ConfigError(f"{what} is three finite numbers{unit}, got {B.tolist()!r:.80}")
    return B


def _check_kinds(**given) -> None:
    """ConfigError naming the first argument of the wrong kind (``robot=None``, ``scene=123``): one line, not an
    AttributeError from deep inside."""
    from bridge.hall import HallSensor
    from bridge.links.robot import RobotLink

    path = (str, os.PathLike)
    kinds = {"robot": ((str, RobotLink), '"sim", "HOST[:PORT]" or a RobotLink'),
             "scene": ((str, os.PathLike, type(None)), "a scene name or a path to a scene .xml"),
             "calibration": ((*path, type(None)), "a path to a cal.toml"),
             "hall": ((*path, HallSensor, type(None)), 'None, "sim", a serial device or a HallSensor'),
             "setup": ((Setup, type(None)), "a twin Setup"),
             "log_dir": ((*path, type(None)), "a folder")}
    for name, value in given.items():
        allowed, says = kinds[name]
        if not isinstance(value, allowed) or (isinstance(value, str) and not value.strip()):
            raise ConfigError(f"VectorMagnet({name}=...) takes {says}, got {value!r:.60}")


def _setup(scene, setup, calibration):
    if setup is not None and scene is not None:
        raise ConfigError("give a scene or a whole setup, not both")
    setup = setup or Setup(scene=scene or "free")
    if calibration is None:
        return setup

    return apply_calibration(setup, load_calibration(calibration))


def _connect(robot, client, hall, twin):
    link = connect_robot(robot, client, twin.setup) if isinstance(robot, str) else robot
    try:
        sensor = connect_hall(hall, twin, link) if isinstance(hall, (str, Path)) else hall
        sensor = None if sensor is None else calibrated_hall(sensor, twin)
    except BaseException:
        if isinstance(robot, str):
            link.close()
        raise
    return link, sensor


def _open_log(log_dir, twin, robot_name: str, calibration):
    if log_dir is None:
        # time, process and a random part: two instruments opened in one second (or one thread) never share a log
        log_dir = magtwin_home() / "sessions" / f"{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    path = Path(log_dir) / LOG_NAME
    check_new_log(path)
    log = RunLog(path)
    log.append({"type": "start", "session": "vector_magnet", "plan_sha256": None, "robot": robot_name,
                "setup": setup_fingerprint(twin, None if calibration is None else str(calibration))})
    return log
