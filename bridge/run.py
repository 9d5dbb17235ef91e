"""Mirrored run: a plan executed waypoint by waypoint on a robot, with the Hall sensor read at each stop.

Every motion passes the safety gate first. After each waypoint: wait to settle, read the joints (tracking
error), the collision flag, the Hall sensor (averaged), and append q_cmd, q_meas, B_pred, B_meas and times to
the run log (fsynced). The measured joints are mirrored into the twin (``on_state`` callback, e.g. a viewer).
Stops safely (stop command, arm left where it is, log closed with the reason) on: tracking error over
tolerance, the collision flag, |B_meas - B_pred| over tolerance (a misplaced sample or magnet), sensor
saturation, a lost connection, a refused motion, Ctrl-C. A run starts by moving (planned, gated) to the
plan's first waypoint; ``resume`` continues after the last completed waypoint, moving there first.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bridge.hall import HallError
from bridge.robot import ConnectionLost, RobotError
from bridge.runlog import RunLog, completed_waypoints, read_records
from bridge.safety import SafetyGate, UnsafeMotion
from twin.errors import MagtwinError
from twin.planning import densify, plan_path
from twin.sequence import PLAN_STEP_RAD
from twin.plans import check_setup, setup_fingerprint

LOG_NAME = "run.jsonl"


class RunStopped(MagtwinError):
    """The run stopped safely before the end; the log says where and why."""


@dataclass(frozen=True)
class Tolerances:
    tracking_rad: float = 0.02
    field_mT: float = 1.0  # |B_meas - B_pred| allowed: 1 mT + field_fraction * |B_pred|
    field_fraction: float = 0.2
    settle_s: float = 0.2
    hall_samples: int = 8


@dataclass
class RunResult:
    completed: int
    total: int
    log: Path
    stopped: str | None = None


def execute_plan(plan: dict, twin, robot, hall, run_dir: Path | str, *, resume: bool = False, speed: float = 0.3,
                 tolerances: Tolerances = Tolerances(), gate: SafetyGate | None = None, on_state=None,
                 sleep=time.sleep) -> RunResult:
    run_dir = Path(run_dir)
    check_setup(plan, setup_fingerprint(twin))
    gate = gate or SafetyGate(twin)
    log_path = run_dir / LOG_NAME
    done = set(completed_waypoints(read_records(log_path))) if resume else set()
    if not resume and log_path.exists() and read_records(log_path):
        raise RunStopped(f"{log_path} already holds a run: use --resume to continue it, or another folder")
    waypoints = plan["waypoints"]
    segments = {s["to"]: s for s in plan["segments"]}
    log = RunLog(log_path)
    stopped = None
    try:
        log.append({"type": "resume" if resume else "start", "setup": plan["setup"], "n_waypoints": len(waypoints),
                    "robot": robot.name, "completed": sorted(done)})
        # start from the plan's start (or the last completed waypoint): a planned, gated move there first
        _return_to(twin, robot, gate, np.array(waypoints[max(done) if done else 0]["q_rad"]), speed, log)
        for w in waypoints[1:]:
            i = w["index"]
            if i in done:
                continue
            seg = segments[i]
            if seg["from"] not in done and seg["from"] != 0 and resume:
                raise RunStopped(f"waypoint {seg['from']} was not completed before {i}")
            path = np.array(seg["q_rad"], float)
            if path.ndim != 2 or path.shape[1:] != (6,) or not np.allclose(path[-1], w["q_rad"], atol=1e-6):
                raise UnsafeMotion(f"plan segment to waypoint {i} does not end at the waypoint: the plan is corrupt")
            via = path[1:]
            gate.check(robot.joints(), via, speed)  # raises before anything is sent
            for q in via:
                robot.move_joints(q, speed)
                if robot.collision_detected():
                    raise RunStopped(f"the robot's collision flag rose on the way to waypoint {i} ({w['label']})")
            sleep(tolerances.settle_s)
            q_meas = robot.joints()
            if on_state:
                on_state(q_meas)
            err = float(np.max(np.abs(q_meas - np.array(w["q_rad"]))))
            reading = hall.read(tolerances.hall_samples)
            B_pred = np.array(w["B_pred_mT"])
            B_meas = reading.B_T * 1e3
            log.append({"type": "waypoint", "index": i, "label": w["label"], "q_cmd": w["q_rad"],
                        "q_meas": q_meas.round(6).tolist(), "tracking_error_rad": err,
                        "B_pred_mT": B_pred.tolist(), "B_meas_mT": B_meas.round(5).tolist(),
                        "B_std_mT": (reading.std_T * 1e3).round(5).tolist(), "hall_samples": reading.n,
                        "saturated": reading.saturated, "target": w.get("target")})
            if err > tolerances.tracking_rad:
                raise RunStopped(f"tracking error {np.degrees(err):.2f} deg at waypoint {i} (tolerance "
                                 f"{np.degrees(tolerances.tracking_rad):.2f} deg)")
            if reading.saturated:
                raise RunStopped(f"Hall sensor saturated at waypoint {i}: the magnet is too close")
            miss = float(np.linalg.norm(B_meas - B_pred))
            if miss > tolerances.field_mT + tolerances.field_fraction * np.linalg.norm(B_pred):
                raise RunStopped(f"measured field {np.round(B_meas, 3).tolist()} mT is {miss:.2f} mT off the "
                                 f"prediction at waypoint {i}: is the sample or the magnet where the twin thinks?")
            done.add(i)
        log.append({"type": "done", "completed": len(done)})
    except (RunStopped, UnsafeMotion, RobotError, ConnectionLost, HallError, KeyboardInterrupt) as err:
        stopped = "interrupted (Ctrl-C)" if isinstance(err, KeyboardInterrupt) else str(err)
        try:
            robot.stop()
        except Exception:  # noqa: BLE001 - the link may be the thing that failed
            pass
        log.append({"type": "stop", "reason": stopped, "kind": type(err).__name__, "completed": len(done)})
    finally:
        log.close()
    return RunResult(len(done), len(waypoints) - 1, log_path, stopped)


def _return_to(twin, robot, gate, q_target, speed, log) -> None:
    """A planned, gated path from wherever the arm is to where the run (re)starts."""
    q_now = robot.joints()
    if np.max(np.abs(q_now - q_target)) < 1e-3:
        return
    result = plan_path(gate.checker, twin.planning_range, q_now, q_target)
    if not result.ok:
        raise RunStopped(f"cannot plan a path to the run's starting waypoint: {result.reason}")
    via = gate.check(q_now, densify(result.path, PLAN_STEP_RAD)[1:], speed)
    for q in via:
        robot.move_joints(q, speed)
    log.append({"type": "returned", "to": q_target.tolist()})
