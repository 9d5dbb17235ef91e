"""The vector magnet of several arms: ``VectorMagnet(robots=[...], setup=...)`` (docs/two_arms.md section 6).

Each ``set_field`` designs both magnets' poses for the field at the sensor (``twin.design.two_arms``: uniform over
the sample, or a chosen gradient), plans the moves from where the arms are, one arm at a time with the others as
obstacles, checks them whole through each arm's gate, runs them, and reads every arm and the Hall sensor at rest.
A fault on any arm stops every arm. Requests block until the field is there.
"""
from __future__ import annotations

import os
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bridge.connect import calibrated_hall, connect_hall, connect_robot
from bridge.hall import ArmsSimHall
from bridge.runs.arms_run import check_arms_plan, run_arms_waypoint
from bridge.runs.log import LOG_NAME, RunLog, check_new_log
from bridge.runs.run import Tolerances
from twin.core.assets import magtwin_home
from twin.core.errors import ConfigError, MagtwinError
from twin.design.two_arms import GradientGoal, TwoArmDesigner
from twin.field.quality import sample_spread, sensor_gradient
from twin.model.arms import Arms
from twin.planning.arms_plans import arms_fingerprint
from twin.planning.arms_sequence import ArmsStop, plan_arms_sequence


class ArmsFieldUnreachable(MagtwinError):
    """No pair of free, apart poses within the payloads makes the requested field; nothing moved."""


@dataclass(frozen=True)
class ArmsFieldResult:
    """What a two-arm ``set_field`` achieved (sensor frame, SI).

    Attributes
    ----------
    B_target_T, B_predicted_T : ndarray, shape (3,)
        The field asked for, and the twin's at the arms' measured joints (the sum of the magnets).
    B_measured_T : ndarray, shape (3,), or None
        The Hall reading.
    q_rad : list of ndarray, shape (6,)
        Each arm's measured joints.
    gradient_T_per_m : ndarray, shape (3, 3)
        The summed field's gradient at the sensor, G[i, j] = dB_i / dx_j (T/m = mT/mm).
    spread : SampleSpread
        How the field strays over the sample.
    loads : list of HoldingLoad
        What the magnets ask of each arm.
    seconds : float
    """

    B_target_T: np.ndarray
    B_predicted_T: np.ndarray
    B_measured_T: np.ndarray | None
    q_rad: list
    gradient_T_per_m: np.ndarray
    spread: object
    loads: list
    seconds: float


class ArmsVectorMagnet:
    """Several arms as one vector magnet (``VectorMagnet(robots=[...], setup=...)`` makes one).

    Parameters
    ----------
    robots : list
        One per arm, in the setup's order: "sim", "HOST[:PORT]" or a ``RobotLink``.
    setup : Setup or str
        A setup of several arms, or its setup file.
    hall : {"sim"}, str, HallSensor or None
        The Hall sensor at the sample ("sim": every magnet's field through the Hall model).
    client : str
        Niryo's client for the arms given by address.
    speed : float
        Fraction of the maximum joint velocity (at most the gate's cap).
    sample_size_m : float
        The sample's edge (m): designs minimise the spread over it, results report it.
    log_dir : str or Path, optional
        The session log's folder (new; default a fresh one under magtwin's home).
    """

    def __init__(self, robots, setup=None, *, hall="sim", client: str = "pyniryo", speed: float = 0.3,
                 sample_size_m: float = 1e-3, log_dir=None):
        self.arms = Arms(_arms_setup(setup))
        if not isinstance(robots, (list, tuple)) or len(robots) != len(self.arms):
            raise ConfigError(f"robots: one per arm of the setup ({', '.join(self.arms.names)}), in that order, got "
                              f"{robots!r:.80}")
        if not (isinstance(speed, (int, float)) and 0 < speed <= 0.5):
            raise ConfigError(f"speed must be in (0, 0.5] of the arms' maximum, got {speed!r}")
        self.designer = TwoArmDesigner(self.arms, sample_size_m)
        self.speed, self.sample_size_m, self.tolerances = speed, sample_size_m, Tolerances()
        self.links, self._owned = [], []
        for spec, twin in zip(robots, self.arms.twins):
            link = connect_robot(spec, client, twin.setup) if isinstance(spec, str) else spec
            self.links.append(link)
            self._owned.append(isinstance(spec, str))
        self.hall = self._hall(hall)
        self.log = self._log(log_dir)
        self._requests, self._closed = 0, False

    def _hall(self, hall):
        if hall is None:
            return None
        if hall == "sim":
            return ArmsSimHall(self.arms, self.links)
        twin = self.arms.twins[0]
        sensor = connect_hall(hall, twin, self.links[0]) if isinstance(hall, (str, Path)) else hall
        return calibrated_hall(sensor, twin)

    def _log(self, log_dir) -> RunLog:
        if log_dir is None:
            log_dir = magtwin_home() / "sessions" / f"{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}-{uuid.uuid4().hex[:8]}"
        path = Path(log_dir) / LOG_NAME
        check_new_log(path)
        log = RunLog(path)
        log.append({"type": "start", "session": "vector_magnet_arms", "plan_sha256": None,
                    "robots": [link.name for link in self.links], "setup": arms_fingerprint(self.arms)})
        return log

    def set_field(self, B_T, *, gradient_T_per_m: float | None = None, gradient_direction=None) -> ArmsFieldResult:
        """Put ``B_T`` (T, sensor frame) on the sensor, uniform over the sample, or with d|B|/ds =
        ``gradient_T_per_m`` along ``gradient_direction`` (sensor frame). Refused before any motion
        (``ConfigError``, ``ArmsFieldUnreachable``) when no design or motion makes it."""
        self._check_open()
        t0 = time.perf_counter()
        B = np.asarray(B_T, float)
        goal = None if gradient_T_per_m is None else GradientGoal(gradient_T_per_m, np.asarray(gradient_direction,
                                                                                                float))
        design = self.designer.design(B, goal)
        if not design.within_tolerance:
            raise ArmsFieldUnreachable(f"{np.round(B * 1e3, 3).tolist()} mT: {design.reason}")
        q_now = [link.joints() for link in self.links]
        target = {"B_target_mT": (B * 1e3).round(6).tolist()}
        plan = plan_arms_sequence(self.arms, [ArmsStop("field", design.q, target, B)], q_home=q_now)
        if plan.skipped:
            raise ArmsFieldUnreachable(f"{np.round(B * 1e3, 3).tolist()} mT: {plan.skipped[0]['reason']}")
        check_arms_plan(plan, self.arms, self.speed)
        self._requests += 1
        self.log.append({"type": "field_request", "index": self._requests, "B_target_mT": target["B_target_mT"],
                         "q_design": [q.tolist() for q in design.q]})
        try:
            record = run_arms_waypoint(self.arms, self.links, self.hall, plan.waypoints[1], self.speed,
                                       self.tolerances, self.log)
        except BaseException:
            self.stop()
            raise
        return self._result(B, record, design.loads, time.perf_counter() - t0)

    def _result(self, B, record, loads, seconds) -> ArmsFieldResult:
        q = [np.array(x) for x in record["q_meas"]]
        poses = self.arms.magnet_poses([x[None] for x in q])
        pos, rot = self.arms.sensor_pos, self.arms.sensor_rot
        measured = None if "B_meas_mT" not in record else np.array(record["B_meas_mT"]) * 1e-3
        return ArmsFieldResult(B, self.arms.field_sensor(q), measured, q, sensor_gradient(poses, pos, rot)[0],
                               sample_spread(poses, pos, rot, self.sample_size_m), loads, seconds)

    def stop(self) -> None:
        """Stop every arm where it is."""
        for link in self.links:
            try:
                link.stop()
            except Exception:  # noqa: BLE001 - a link may be what failed
                pass

    def close(self) -> None:
        """End the session log and close the links this instrument opened; a second call does nothing."""
        if self._closed:
            return
        self._closed = True
        self.log.append({"type": "close", "requests": self._requests})
        self.log.close()
        for link, owned in zip(self.links, self._owned):
            if owned:
                link.close()

    def _check_open(self) -> None:
        if self._closed:
            raise ConfigError("this vector magnet is closed; make a new one")

    def __enter__(self) -> "ArmsVectorMagnet":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _arms_setup(setup):
    from twin.bench.setup import Setup

    if isinstance(setup, (str, Path)):
        from twin.bench.setup_file import SetupOptions, build_setup

        setup = build_setup(SetupOptions(setup_file=str(setup)))[0]
    if not isinstance(setup, Setup) or len(setup.arms) < 2:
        raise ConfigError("VectorMagnet(robots=[...]) needs setup= a setup of several arms ([[arm]] tables, or its "
                          "Setup)")
    return setup
