"""What the console does, without the web: a ``VectorMagnet`` with a live view of the arm, Go, Stop and Park.

Threads: a request (Go, Park) runs in the web server's worker thread and holds the instrument; Stop comes from any
thread at any time and reaches the arm at once (``VectorMagnet.stop``); a watcher thread reads the arm every
``PERIOD_S`` and keeps the state the page draws. The watcher never touches the instrument's twin or link while a
request holds them: it has its own twin (for the predicted field and the links' poses), reads the joints through
``bridge.links.shared.SharedLink`` (from the link itself where it can be read during a move, as the simulated arm's
and pyniryo2's can; the last reported joints otherwise) and the Hall sensor only when the arm is idle.
"""
from __future__ import annotations

import math
import threading
import time
from collections import deque
from dataclasses import dataclass

import numpy as np

from bridge.links.robot import REST_WINDOW_S, at_rest
from bridge.links.shared import SharedLink
from bridge.motion import MotionStopped
from magtwin.console.direction_map import DirectionMap
from magtwin.console.scene_json import BodyPoses, scene_description
from magtwin.instrument.vector_magnet import FRAMES, VectorMagnet
from twin.core.errors import ConfigError, MagtwinError
from twin.model.twin import Twin

PERIOD_S = 0.05  # the watcher's period: 20 state updates a second
HALL_EVERY = 4  # the Hall sensor is read every 4th period (5 Hz) while the arm is idle
HALL_SAMPLES = 4
MOVING_RAD = 2e-4  # joints changing by more than this between two periods: the arm is moving
HISTORY = 12  # moves and refusals the page lists
FIRST_MAP_MT = 5.0  # the field entry's first |B|


class Busy(MagtwinError):
    """A request already holds the arm."""


@dataclass
class Activity:
    """What the console is doing: ``idle``, ``moving`` (a request), ``stopping`` (Stop pressed, the arm not yet
    still), ``stopped`` (at rest after a Stop), ``error`` (the last request failed)."""

    status: str = "idle"
    message: str = "ready"
    request: str | None = None
    stop_clicked_at: float | None = None  # monotonic s
    rest_after_stop_s: float | None = None


class Console:
    """The instrument behind the page.

    Parameters
    ----------
    setup : Setup
        The bench (its calibration applied).
    robot : str
        ``"sim"`` (the simulated arm, in real time) or ``"HOST[:PORT]"``.
    client : str
        Niryo's client for a ``HOST[:PORT]`` robot.
    hall : str or None
        ``"sim"`` or a serial device.
    calibration : str or Path, optional
        The calibration file in use (shown on the page).
    speed : float
        Fraction of the arm's maximum joint velocity.
    nv_axis : array_like, optional
        The NV axis (sensor frame) for the ``nv`` frame.
    log_dir : path, optional
        The session log's folder (``VectorMagnet``'s default otherwise).
    """

    def __init__(self, setup, robot: str = "sim", client: str = "pyniryo", hall: str | None = "sim", *,
                 calibration=None, speed: float = 0.3, nv_axis=None, log_dir=None, sim_time_scale: float = 1.0):
        self.link = SharedLink(_link(robot, client, setup, sim_time_scale))
        motion = "smooth" if self.link.stops_mid_move else "stops"  # a move that cannot be cut short is kept short
        try:
            self.magnet = VectorMagnet(robot=self.link, setup=setup, hall=hall, speed=speed, motion=motion,
                                       log_dir=log_dir)
        except BaseException:
            self.link.close()
            raise
        self.calibration = calibration
        if nv_axis is not None:
            try:
                self.magnet.set_nv_axis(nv_axis)
            except BaseException:  # a refused axis: one line, and the log and links closed, not left open
                self.magnet.close()
                self.link.close()
                raise
        self.view = Twin(self.magnet.setup)  # the watcher's own: the instrument's twin is busy during a move
        self._poses = BodyPoses(self.view)
        self.scene = scene_description(self.view)
        self.map = DirectionMap(self.magnet.setup, self.magnet.setup.margin_m)
        self.activity = Activity()
        self.moves: deque = deque(maxlen=HISTORY)
        self.refusals: deque = deque(maxlen=HISTORY)
        self.controller: str | None = None  # the page that may press Go and Park; others watch
        self._busy = threading.Lock()
        self._state: dict = {}
        self._seq = 0
        self._readings: list[tuple[float, np.ndarray]] = []
        self._measured: tuple[float, np.ndarray] | None = None
        self._target_T: np.ndarray | None = None
        self._closing = threading.Event()
        self._tick()
        threading.Thread(target=self._first_map, daemon=True, name="magtwin-console-map").start()
        self._watcher = threading.Thread(target=self._watch, daemon=True, name="magtwin-console-watch")
        self._watcher.start()

    # --- what the page reads ----------------------------------------------------------------------------------
    def info(self) -> dict:
        """What does not change while the console runs: the scene's shapes, the frames, the field range, the
        calibration in use."""
        limits = self.magnet.field_limits
        nv = self.magnet._nv_rotation
        return {"scene": self.scene, "scene_name": str(self.magnet.setup.scene), "robot": self.link.name,
                "frames": [f for f in FRAMES if f != "nv" or nv is not None],
                "world_from_sensor": np.round(self.view.sensor_rot, 9).tolist(),
                "nv_from_sensor": None if nv is None else np.round(nv.T, 9).tolist(),
                "field_range_mT": [limits.min_T * 1e3, limits.max_T * 1e3], "calibration": self._calibration(),
                "hall": self.magnet.hall is not None, "stops_mid_move": self.link.stops_mid_move,
                "state_period_s": PERIOD_S}

    def _calibration(self) -> dict | None:
        if self.calibration is None:
            return None
        from calibration.calfile import load_calibration

        meta = load_calibration(self.calibration).calibration
        return {"file": str(self.calibration), "id": meta.id, "created_utc": meta.created_utc,
                "residual_rms_mT": meta.residual_rms_after_mT}

    def state(self) -> dict:
        """The latest state (``/api/state``): joints, fields (sensor frame, mT), the links' poses, activity."""
        return self._state

    # --- what the page asks -----------------------------------------------------------------------------------
    def go(self, B_mT, frame: str = "sensor", refine: bool = False) -> dict:
        """Design, plan, gate, move and check (``VectorMagnet.set_field``); the result in people's units. Busy
        when a request holds the arm; the instrument's own errors (a field beyond the magnet, no free pose, a
        refused path, a stop) as they are raised, each recorded as a refusal line."""
        try:
            B_T = _field_T(B_mT)
            if frame not in FRAMES:
                raise ConfigError(f"frame must be one of {', '.join(FRAMES)}, got {frame!r:.40}")
            if not isinstance(refine, bool):
                raise ConfigError(f"refine is true or false, got {refine!r:.40}")
        except ConfigError as err:
            raise self._refused(err) from None
        with self._request(f"field {np.round(B_T * 1e3, 3).tolist()} mT ({frame})"):
            self._target_T = self.magnet.to_sensor(B_T, frame)
            result = self.magnet.set_field(B_T, frame=frame, refine=refine)
        summary = _result_json(result, frame)
        self.moves.appendleft({"time": time.strftime("%H:%M:%S"), **summary})
        return summary

    def park(self) -> dict:
        with self._request("park"):
            self.magnet.park()
        return {"parked": True, "joints_rad": self.magnet.joints().tolist()}

    def stop(self) -> dict:
        """Stop the arm now, from any thread (answered at once; the page then sees it come to rest)."""
        clicked = time.monotonic()
        self.magnet.stop()
        self.activity.stop_clicked_at, self.activity.rest_after_stop_s = clicked, None
        if self.activity.status in ("moving", "stopping"):
            self.activity.status, self.activity.message = "stopping", "Stop pressed: bringing the arm to rest"
        return {"stopped": True, "was_moving": self._busy.locked()}

    def field_map(self, magnitude_mT) -> dict:
        """The directions this setup reaches at |B| (``magtwin.console.direction_map``)."""
        try:
            return self.map.at(_positive_mT(magnitude_mT), self.magnet.joints())
        except MagtwinError as err:
            raise self._refused(err) from None

    # --- control of the page ----------------------------------------------------------------------------------
    def claim(self, page: str) -> bool:
        """``page`` controls the arm when no other page does; True when it does."""
        if self.controller is None:
            self.controller = page
        return self.controller == page

    def release(self, page: str) -> None:
        if self.controller == page:
            self.controller = None

    def close(self) -> None:
        self._closing.set()
        self._watcher.join(timeout=2)
        try:
            self.magnet.close()
        finally:
            self.link.close()

    # --- inside -------------------------------------------------------------------------------------------
    def _first_map(self) -> None:
        """The map at the page's first |B| (FIRST_MAP_MT, within the magnet's range), ready before it is asked."""
        limits = self.magnet.field_limits
        try:
            self.map.at(min(max(FIRST_MAP_MT * 1e-3, limits.min_T), limits.max_T), self.magnet.joints())
        except MagtwinError:
            pass  # asked again by the page, which then shows why

    def _refused(self, err: Exception) -> Exception:
        self.refusals.appendleft({"time": time.strftime("%H:%M:%S"), "line": " ".join(str(err).split())[:400]})
        return err

    def _request(self, what: str):
        console = self

        class Holding:
            def __enter__(self):
                if not console._busy.acquire(blocking=False):
                    raise console._refused(Busy(f"{console.activity.request} is still under way: wait for it "
                                                f"or press Stop"))
                console.activity = Activity("moving", f"{what}: designing, planning and moving", what)

            def __exit__(self, kind, err, tb):
                stopped = console.activity.stop_clicked_at is not None
                if err is None:
                    console.activity.status, console.activity.message = "idle", f"{what}: done"
                elif stopped:  # whatever the link said of the move it cut short (the sim: "stopped before ...")
                    console.activity.status = "stopping"
                    console.activity.message = f"{what}: stopped on request ({' '.join(str(err).split())[:200]})"
                    console._busy.release()
                    raise console._refused(MotionStopped(console.activity.message)) from None
                else:
                    console.activity.status, console.activity.message = "error", " ".join(str(err).split())[:400]
                    console._refused(err)
                console._busy.release()
                return False

        return Holding()

    def _watch(self) -> None:
        while not self._closing.wait(PERIOD_S):
            try:
                self._tick()
            except Exception as err:  # noqa: BLE001 - a link that failed: said on the page, the watcher goes on
                self.activity.message = f"cannot read the arm: {' '.join(str(err).split())[:200]}"

    def _tick(self) -> None:
        now = time.monotonic()
        q, fresh = self.link.joints_now()
        self._readings = [r for r in self._readings if r[0] > now - 2 * REST_WINDOW_S] + [(now, np.asarray(q), fresh)]
        moving = len(self._readings) > 1 and float(np.max(np.abs(self._readings[-1][1] - self._readings[-2][1]))) \
            > MOVING_RAD
        self._seq += 1
        if self._seq % HALL_EVERY == 1 and not self._busy.locked():
            reading = self.magnet.read_if_idle(HALL_SAMPLES)
            if reading is not None and reading.B_measured_T is not None:
                self._measured = (now, reading.B_measured_T)
        self._note_rest(now)
        bodies, magnet_pos = self._poses(q)
        measured = self._measured if self._measured is not None and now - self._measured[0] < 1.0 else None
        self._state = {
            "seq": self._seq, "time_s": now, "joints_rad": np.round(q, 6).tolist(), "joints_fresh": fresh,
            "moving": bool(moving or self._busy.locked() and self.activity.status != "stopping"),
            "B_predicted_mT": np.round(self.view.state(q).B_sensor * 1e3, 4).tolist(),
            "B_measured_mT": None if measured is None else np.round(measured[1] * 1e3, 4).tolist(),
            "B_target_mT": None if self._target_T is None else np.round(self._target_T * 1e3, 4).tolist(),
            "bodies": bodies, "magnet_pos_m": magnet_pos, "status": self.activity.status, "message": self.activity.message,
            "rest_after_stop_s": self.activity.rest_after_stop_s, "controller": self.controller is not None,
            "moves": list(self.moves), "refusals": list(self.refusals)}

    def _note_rest(self, now: float) -> None:
        """After a Stop: when the joints, read from the arm (not the last reply kept while a move holds the link),
        have been still for REST_WINDOW_S, the arm is at rest (and how long after the click it came to rest, from
        the first reading of that window); ``stopped`` once the request has ended too."""
        activity = self.activity
        if activity.stop_clicked_at is None:
            return
        if activity.rest_after_stop_s is None and now - activity.stop_clicked_at >= REST_WINDOW_S:
            readings = [(t, q) for t, q, fresh in self._readings if t >= activity.stop_clicked_at and fresh]
            if readings and at_rest(readings, now):
                window_start = min(t for t, _ in readings if t >= now - REST_WINDOW_S)
                activity.rest_after_stop_s = round(max(0.0, window_start - activity.stop_clicked_at), 3)
        if activity.rest_after_stop_s is not None and activity.status == "stopping" and not self._busy.locked():
            activity.status = "stopped"
            activity.message = f"stopped: the arm came to rest {activity.rest_after_stop_s:.2f} s after Stop"


def _link(robot: str, client: str, setup, sim_time_scale: float):
    if robot == "sim":  # in real time, so that a person sees it move and Stop has something to stop
        from bridge.links.sim import SimRobot

        return SimRobot(setup, time_scale=sim_time_scale)
    from bridge.connect import connect_robot

    return connect_robot(robot, client, setup)


def _field_T(B_mT) -> np.ndarray:
    if not isinstance(B_mT, (list, tuple)) or len(B_mT) != 3 or not all(
            isinstance(b, (int, float)) and not isinstance(b, bool) and math.isfinite(b) for b in B_mT):
        raise ConfigError(f"B_mT is three finite numbers (mT), got {B_mT!r:.80}")
    return np.asarray(B_mT, float) * 1e-3


def _positive_mT(value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (0 < value <= 1000):
        raise ConfigError(f"|B| for the direction map is a number of mT in (0, 1000], got {value!r:.40}")
    return float(value) * 1e-3


def _result_json(result, frame: str) -> dict:
    mT = 1e3
    return {"frame": frame, "B_target_mT": (result.B_target_T * mT).round(4).tolist(),
            "B_predicted_mT": (result.B_predicted_T * mT).round(4).tolist(),
            "B_measured_mT": None if result.B_measured_T is None else (result.B_measured_T * mT).round(4).tolist(),
            "angle_error_deg": round(result.angle_error_deg, 4), "magnitude_error_mT": round(
                result.magnitude_error_T * mT, 5), "within_tolerance": bool(result.within_tolerance),
            "q_rad": result.q_rad.round(6).tolist(), "method": result.method, "seconds": round(result.seconds, 2),
            "refine": None if result.refine is None else result.refine.to_json()}
