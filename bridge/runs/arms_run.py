"""A plan for several arms run on their links: one arm moves at a time, the others held still, every move through
the moving arm's safety gate with the others as obstacles (docs/two_arms.md section 6).

Before the first command the plan is validated whole: made for this setup (every arm), and every move through
its arm's gate (limits, steps, finite values, the dense collision check against the scene, the arm itself and
every other arm where the plan holds it). Running, before each move the other arms must be where the move was
validated for (within the tracking tolerance), and the move passes the gate again from the moving arm's measured
joints. At each waypoint every arm is read at rest and the Hall sensor against the sum of the magnets' fields.
A fault on any arm (a refused move, a tracking error, a collision flag, a lost link, Ctrl-C) stops every arm;
the log (append-only, fsynced) says why, and ``resume`` goes on after the last completed waypoint of a log made
for this very plan.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from bridge.motion import correct_sag, send
from bridge.runs.log import LOG_NAME, RunLog, RunLogError, check_new_log, check_resumable, completed_waypoints
from bridge.runs.run import STOPPING, RunResult, RunStopped, Tolerances, failed_check
from bridge.safety import SafetyGate
from twin.model.arms import ArmChecker
from twin.planning.arms_plans import ArmsPlan, check_arms_setup
from twin.planning.plans import PlanError

PREDICTION_TOL_T = 1e-6


def move_gate(arms, move, q_arms) -> SafetyGate:
    """The gate of ``move``'s arm with every other arm where ``q_arms`` holds it."""
    i = move.arm
    return SafetyGate(arms.twins[i], ArmChecker(arms, i, q_arms))


def check_arms_plan(plan: ArmsPlan, arms, speed: float) -> None:
    """PlanError or UnsafeMotion for the first thing wrong with the whole plan: its setup, each waypoint's
    predicted field, each move through its gate with the other arms where the plan holds them."""
    check_arms_setup(plan, arms)
    for w in plan.waypoints:
        off = float(np.max(np.abs(arms.field_sensor(w.q) - w.B_pred_T)))
        if off > max(PREDICTION_TOL_T, 1e-3 * float(np.linalg.norm(w.B_pred_T))):
            raise PlanError(f"waypoint {w.index} ({w.label}): its predicted field is {off * 1e3:.4f} mT from the "
                            f"twin's at its joints: the plan was edited, or made with another model; re-plan")
    for k, w in enumerate(plan.waypoints[1:], start=1):
        q = [row.copy() for row in plan.waypoints[k - 1].q]
        for m in w.moves:
            move_gate(arms, m, q).check(m.q[0], m.q[1:], speed, where=f"waypoint {k}, arm {arms.names[m.arm]}")
            q[m.arm] = m.q[-1]


def _done_before(plan: ArmsPlan, run_dir: Path, resume: bool) -> set:
    log_path = run_dir / LOG_NAME
    if not resume:
        check_new_log(log_path)
        return set()
    done = set(completed_waypoints(check_resumable(log_path, plan.content_sha256)))
    if done != set(range(1, len(done) + 1)) or len(done) > plan.n_targets:
        raise RunLogError(f"{log_path}: completed waypoints {sorted(done)} are not a prefix of this plan")
    return done


def execute_arms_plan(plan: ArmsPlan, arms, robots, hall, run_dir: Path | str, *, resume: bool = False,
                      speed: float = 0.3, tolerances: Tolerances = Tolerances(), on_waypoint=None) -> RunResult:
    """Run a plan for several arms, one link per arm in the setup's order (``robots``), reading ``hall`` (or
    None) at every waypoint; the arms must stand at the plan's start (or, resuming, at the last completed
    waypoint). Refused before anything is sent when the plan does not pass ``check_arms_plan``."""
    run_dir = Path(run_dir)
    if len(robots) != len(arms):
        raise PlanError(f"the plan moves {len(arms)} arms ({', '.join(arms.names)}): give one robot per arm "
                        f"(--robot, in that order), got {len(robots)}")
    check_arms_plan(plan, arms, speed)
    done = _done_before(plan, run_dir, resume)
    log = RunLog(run_dir / LOG_NAME)
    stopped = None
    try:
        log.append({"type": "resume" if resume else "start", "plan_sha256": plan.content_sha256,
                    "setup": plan.setup, "n_waypoints": len(plan.waypoints), "arms": list(arms.names),
                    "robots": [r.name for r in robots], "completed": sorted(done)})
        _check_at(arms, robots, plan.waypoints[max(done) if done else 0], tolerances, "the run's start")
        for w in plan.waypoints[len(done) + 1:]:
            run_arms_waypoint(arms, robots, hall, w, speed, tolerances, log, on_waypoint, len(plan.waypoints))
            done.add(w.index)
        log.append({"type": "done", "completed": len(done)})
    except BaseException as err:  # every arm is stopped whatever went wrong, the tool's own bugs included
        stopped = "interrupted (Ctrl-C)" if isinstance(err, KeyboardInterrupt) else str(err) or type(err).__name__
        _stop_all(robots)
        log.append({"type": "stop", "reason": stopped, "kind": type(err).__name__, "completed": len(done)})
        if not isinstance(err, STOPPING):
            raise
    finally:
        log.close()
    return RunResult(len(done), plan.n_targets, log.path, stopped)


def _stop_all(robots) -> None:
    for robot in robots:
        try:
            robot.stop()
        except Exception:  # noqa: BLE001 - a link may be the thing that failed
            pass


def _check_at(arms, robots, w, tol: Tolerances, where: str) -> list[np.ndarray]:
    """Every arm's measured joints, or RunStopped naming the first arm further than the tracking tolerance from
    where waypoint ``w`` has it."""
    q = [r.joints() for r in robots]
    for name, got, want in zip(arms.names, q, w.q):
        off = float(np.max(np.abs(got - want)))
        if off > tol.tracking_rad:
            raise RunStopped(f"arm {name} is {np.degrees(off):.2f} deg from where {where} has it (tolerance "
                             f"{np.degrees(tol.tracking_rad):.2f} deg): move it there first")
    return q


def run_arms_waypoint(arms, robots, hall, w, speed, tol: Tolerances, log, on_waypoint=None, total: int = 0) -> dict:
    """Waypoint ``w``'s moves, each through its arm's gate with the others where the move was validated for, then
    every arm and the Hall sensor read at rest: the log record (RunStopped when a check failed)."""
    for m in w.moves:
        where = f"arm {arms.names[m.arm]} on the way to waypoint {w.index} ({w.label})"
        q_now = [r.joints() for r in robots]
        held = [q if j != m.arm else m.q[0] for j, q in enumerate(q_now)]
        for j, (got, planned) in enumerate(zip(held, _held_by(w, m))):
            if j != m.arm and np.max(np.abs(got - planned)) > tol.tracking_rad:
                raise RunStopped(f"arm {arms.names[j]} is not where the move of arm {arms.names[m.arm]} was "
                                 f"validated for ({np.degrees(np.max(np.abs(got - planned))):.2f} deg off)")
        via = _checked_move(move_gate(arms, m, held), m, q_now[m.arm], speed, tol, log, where)
        send(robots[m.arm], via, speed, where=where)
        robots[m.arm].settle(tol.settle_s)
    if tol.sag_correction:
        _correct_sags(arms, robots, w, speed, tol, log)
    record = _stop_record(arms, robots, hall, w, tol)
    if on_waypoint:
        on_waypoint(record, total)
    if record.get("failure"):
        log.append({"type": "waypoint_failed", "reason": record["failure"], **record})
        raise RunStopped(record["failure"])
    log.append({"type": "waypoint", **record})
    return record


def _checked_move(gate, m, q_now, speed, tol: Tolerances, log, where: str):
    """The move through the gate from where its arm is; an arm that sagged under its tool by a fraction of a
    milliradian from the move's validated start can graze the margin where the plan did not: within the tracking
    tolerance of that start, the move is checked from it (the path commanded is the validated one), and the log
    says so (as ``bridge.runs.run`` does for one arm)."""
    if gate.allows(q_now, m.q[1:], speed) or np.max(np.abs(q_now - m.q[0])) > tol.tracking_rad:
        return gate.check(q_now, m.q[1:], speed, where=where)
    via = gate.check(m.q[0], m.q[1:], speed, where=where)
    log.append({"type": "checked_from_plan", "arm": int(m.arm), "q_meas": np.round(q_now, 6).tolist()})
    return via


def _correct_sags(arms, robots, w, speed, tol: Tolerances, log) -> None:
    """Each arm commanded again by what its servos fell short of its waypoint under the tool (``correct_sag``:
    its own magnet's field at the sensor the goal), through its gate with the other arms where they are."""
    for i, (twin, robot) in enumerate(zip(arms.twins, robots)):
        gate = SafetyGate(twin, ArmChecker(arms, i, [r.joints() for r in robots]))
        correct_sag(twin, robot, gate, w.q[i], twin.state(w.q[i]).B_sensor, speed, settle_s=tol.settle_s, log=log)


def _held_by(w, move) -> list[np.ndarray]:
    """Where the plan holds every arm during ``move``: each arm's configuration after the moves before it."""
    q = [np.array(row) for row in w.q]
    for m in reversed(w.moves):  # undo this waypoint's moves back to ``move``
        q[m.arm] = m.q[0]
        if m is move:
            break
    return q


def _stop_record(arms, robots, hall, w, tol: Tolerances) -> dict:
    """Every arm read at rest and the Hall sensor against the twin at the measured joints."""
    for r in robots:
        r.settle(tol.settle_s)
    q_meas = [r.joints() for r in robots]
    reading = hall.read(tol.hall_samples) if hall is not None else None
    B_expected = arms.hall_reading(q_meas)
    errors = [float(np.max(np.abs(a - b))) for a, b in zip(q_meas, w.q)]
    failure = failed_check(f"waypoint {w.index}", max(errors), reading, B_expected, tol)
    record = {"index": w.index, "label": w.label, "q_cmd": np.asarray(w.q, float).tolist(),
              "q_meas": [np.round(q, 6).tolist() for q in q_meas], "tracking_error_rad": max(errors),
              "B_pred_mT": (w.B_pred_T * 1e3).round(6).tolist(), "B_expected_mT": (B_expected * 1e3).round(6).tolist(),
              "target": w.target}
    if reading is not None:
        record.update({"B_meas_mT": (reading.B_T * 1e3).round(5).tolist(),
                       "B_std_mT": (reading.std_T * 1e3).round(5).tolist(), "hall_samples": reading.n,
                       "saturated": reading.saturated})
    if failure:
        record["failure"] = failure
    return record
