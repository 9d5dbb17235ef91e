"""Plan a sequence of stops for several arms: one arm moves at a time, every other arm held still as an obstacle,
each motion planned and densely validated against the scene, the arm itself and the others
(docs/two_arms.md section 6)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twin.model.arms import ARMS_HEADROOM_M, ArmChecker
from twin.planning.arms_plans import ArmMove, ArmsPlan, ArmsWaypoint, arms_fingerprint
from twin.planning.sequence import validated_path

# The lazy roadmap learns edge validity for its setup's scene and keeps it on disk: edges blocked only by another
# arm must not be learnt, so arm moves are planned by RRTConnect, the roadmap's own fallback.
ARMS_PLANNER = "RRTConnect"


@dataclass
class ArmsStop:
    """One place every arm should stop: ``q`` one (6,) per arm (None: no design), its target and field (sensor
    frame, T), or why there is none."""

    label: str
    q: list | None
    target: dict | None
    B_target: np.ndarray | None
    reason: str | None = None


def _moves(arms, q_from, steps, timeout_s):
    """The moves of ``steps`` ((arm, target) in order) from ``q_from``, one arm at a time; (None, why) when a move
    has no validated path."""
    q = [np.asarray(x, float).copy() for x in q_from]
    moves = []
    for i, target in steps:
        target = np.asarray(target, float)
        if np.max(np.abs(target - q[i])) < 1e-12:
            continue
        checker = ArmChecker(arms, i, q, ARMS_HEADROOM_M)
        path, reason = validated_path(checker, arms.twins[i], q[i], target, ARMS_PLANNER, timeout_s)
        if path is None:
            return None, f"arm {arms.names[i]}: {reason}"
        path[0], path[-1] = q[i], target
        moves.append(ArmMove(i, path))
        q[i] = target
    return moves, None


def orders(n_arms: int, goal, home) -> list[list[tuple[int, np.ndarray]]]:
    """The ways tried to reach ``goal`` (one configuration per arm): each arm straight there in the setup's order,
    then in the reverse order, then (two arms) with the other arm first out of the way at its home, so that
    arms that must swap places can."""
    forward = [(i, goal[i]) for i in range(n_arms)]
    out = [forward, forward[::-1]]
    if n_arms == 2:
        out += [[(1, home[1]), (0, goal[0]), (1, goal[1])], [(0, home[0]), (1, goal[1]), (0, goal[0])]]
    return out


def plan_arms_sequence(arms, stops: list[ArmsStop], *, q_home=None, timeout_s: float | None = None,
                       progress=None) -> ArmsPlan:
    """Chain the stops that have joints, in order, into a plan for several arms.

    Parameters
    ----------
    arms : Arms
        The bench.
    stops : list of ArmsStop
        The stops, in order.
    q_home : sequence of ndarray, optional
        Where each arm starts (default: each at its robot's home keyframe, ``Twin.robot``).
    timeout_s : float, optional
        A wall-clock cap per motion's OMPL attempt (default: its iteration budget, reproducible).
    progress : callable, optional
        ``progress(done, total)``.

    Returns
    -------
    ArmsPlan
        Every stop reached, each through moves of one arm at a time (``orders``: the setup's order, reversed, or
        with one arm out of the way first); the others in ``skipped`` with every way's reason.
    """
    home = [np.asarray(q, float) for q in (q_home if q_home is not None else [t.robot.home_rad for t in arms.twins])]
    plan = ArmsPlan(list(arms.names), arms_fingerprint(arms), made_with=arms.setup.recipe or {})
    plan.waypoints.append(ArmsWaypoint(0, "home", np.array(home), arms.field_sensor(home)))
    current = home
    for k, stop in enumerate(stops):
        if stop.q is None:
            plan.skipped.append({"label": stop.label, "reason": stop.reason})
            continue
        reasons = []
        for steps in orders(len(arms), stop.q, home):
            moves, reason = _moves(arms, current, steps, timeout_s)
            if moves is not None:
                break
            reasons.append(reason)
        if moves is None:
            reason = "; ".join(dict.fromkeys(reasons))
            plan.skipped.append({"label": stop.label, "reason": f"motion: {reason}"})
            continue
        current = [np.asarray(q, float) for q in stop.q]
        plan.waypoints.append(ArmsWaypoint(len(plan.waypoints), stop.label, np.array(current),
                                           arms.field_sensor(current), stop.target, tuple(moves)))
        if progress:
            progress(k + 1, len(stops))
    return plan
