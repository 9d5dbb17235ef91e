"""Pose IK for the magnet: centre at a point, magnetisation axis along a direction, roll free (mink).

Tasks: a position task on the ``magnet`` site and mink's ``AxisAlignTask`` on its x axis (rank 2, so roll
about the axis is left free), under ``ConfigurationLimit``. Steps are full Gauss-Newton steps (dt = 1) from
several seeds; a solution counts only once it is within tolerance **and** the MuJoCo collision check (self and
scene, at the safety margin) says it is free: mink's own collision limit does not hold its distance at large
steps, so it is not used here.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import mink
import numpy as np

from twin.collision import CollisionChecker, CollisionReport
from twin.model import MAGNET_SITE
from twin.rotations import angle_between
from twin.ned2 import HOME, PLANNING_LIMIT_MARGIN_RAD, WRIST_REACH_M
from twin.twin import Twin

# Elbow/wrist postures tried after the caller's start and the home pose; joint 1 is set to face the target.
POSTURES = np.array([[0, 0.0, 0.0, 0, -1.0, 0], [0, -0.6, 0.3, 0, -1.2, 0], [0, 0.3, -0.8, 0, -0.5, 0],
                     [0, -0.3, -0.3, 1.2, -1.0, -1.0], [0, -0.3, -0.3, -1.2, -1.0, 1.0],
                     [0, -0.9, 0.9, 0, -1.5, 0], [0, 0.4, 0.6, 0, 1.2, 0]])

REASONS = ("out_of_reach", "joint_limits", "self_collision", "scene_collision", "no_convergence")


@dataclass
class IKResult:
    ok: bool
    q: np.ndarray
    reason: str | None  # one of REASONS when not ok
    position_error_m: float
    axis_error_rad: float
    iterations: int
    seeds_tried: int
    collision: CollisionReport | None = None
    detail: str = ""


@dataclass
class PoseIK:
    twin: Twin
    checker: CollisionChecker | None = None
    position_tolerance_m: float = 1e-5
    axis_tolerance_rad: float = 1e-5
    max_iterations: int = 60
    damping: float = 1e-6
    random_seeds: int = 16
    rng: np.random.Generator = field(default_factory=lambda: np.random.default_rng(0))

    def __post_init__(self) -> None:
        model = self.twin.model
        self.checker = self.checker or CollisionChecker(self.twin.assembly)
        self.configuration = mink.Configuration(model)
        self.position_task = mink.FrameTask(MAGNET_SITE, "site", position_cost=1.0, orientation_cost=0.0)
        self.axis_task = mink.AxisAlignTask(MAGNET_SITE, "site", axis=(1.0, 0.0, 0.0), cost=1.0)
        self.limits = [mink.ConfigurationLimit(model, gain=0.95, min_distance_from_limits=PLANNING_LIMIT_MARGIN_RAD)]
        self._qadr = self.twin.assembly.joint_qpos
        self._site = self.twin.assembly.magnet_site
        self._range = self.twin.planning_range
        # Upper bound on the magnet's reach: wrist reach + the rigid wrist-to-magnet distance.
        data = self.twin.data
        self.twin.state(np.zeros(6))
        wrist = data.xanchor[self.twin.model.joint("joint_5").id]
        self.reach_m = WRIST_REACH_M + float(np.linalg.norm(data.site_xpos[self._site] - wrist)) + 1e-3

    def _errors(self, target_pos, target_axis) -> tuple[float, float]:
        d = self.configuration.data
        pos_err = float(np.linalg.norm(d.site_xpos[self._site] - target_pos))
        axis = d.site_xmat[self._site].reshape(3, 3)[:, 0]
        return pos_err, float(angle_between(axis, target_axis))

    def _seeds(self, target_pos, q_start):
        q1 = np.arctan2(target_pos[1], target_pos[0])
        seeds = [] if q_start is None else [np.asarray(q_start, float)]
        seeds.append(HOME)
        for posture in POSTURES:
            s = posture.copy()
            s[0] = q1
            seeds.append(s)
        lo, hi = self._range.T
        seeds += list(self.rng.uniform(lo, hi, size=(self.random_seeds, 6)))
        return [np.clip(s, lo, hi) for s in seeds]

    def _descend(self, q0, target_pos, target_axis) -> tuple[np.ndarray, float, float, int]:
        cfg = self.configuration
        q = cfg.q.copy()
        q[self._qadr] = q0
        cfg.update(q)
        tasks = (self.position_task, self.axis_task)
        pos_err, ax_err = self._errors(target_pos, target_axis)
        it = 0
        for it in range(1, self.max_iterations + 1):
            v = mink.solve_ik(cfg, tasks, dt=1.0, solver="daqp", damping=self.damping, limits=self.limits)
            cfg.integrate_inplace(v, 1.0)
            pos_err, ax_err = self._errors(target_pos, target_axis)
            if pos_err < self.position_tolerance_m and ax_err < self.axis_tolerance_rad:
                break
        # mink's limit keeps q in range up to round-off; clip so no caller ever sees 2.53 + 1e-9 rad
        q = np.clip(cfg.q[self._qadr], self._range[:, 0], self._range[:, 1])
        return q, pos_err, ax_err, it

    def solve(self, target_pos, target_axis, q_start=None) -> IKResult:
        """Joint configuration putting the magnet centre at ``target_pos`` with its x axis along
        ``target_axis`` (world), collision-free at the margin; the first seed that gets there wins."""
        target_pos = np.asarray(target_pos, float)
        target_axis = np.asarray(target_axis, float) / np.linalg.norm(target_axis)
        self.position_task.set_target(mink.SE3.from_translation(target_pos))
        self.axis_task.set_target(target_axis)
        reach = np.linalg.norm(target_pos - self.twin.shoulder_pos)
        if reach > self.reach_m:
            return IKResult(False, HOME.copy(), "out_of_reach", np.inf, np.inf, 0, 0,
                            detail=f"magnet centre {reach * 1e3:.0f} mm from the shoulder, reach {self.reach_m * 1e3:.0f} mm")
        best = None  # closest non-converged attempt, for the reason
        collided = None
        iterations = 0
        seeds = self._seeds(target_pos, q_start)
        for k, seed in enumerate(seeds, start=1):
            q, pos_err, ax_err, it = self._descend(seed, target_pos, target_axis)
            iterations += it
            if pos_err < self.position_tolerance_m and ax_err < self.axis_tolerance_rad:
                report = self.checker.check(q)
                if report.free:
                    return IKResult(True, q, None, pos_err, ax_err, iterations, k, report)
                if collided is None:
                    collided = (q, pos_err, ax_err, report)
            elif best is None or pos_err + 0.1 * ax_err < best[1] + 0.1 * best[2]:
                best = (q, pos_err, ax_err)
        if collided is not None:
            q, pos_err, ax_err, report = collided
            reason = "self_collision" if all(c.self_collision for c in report.contacts) else "scene_collision"
            return IKResult(False, q, reason, pos_err, ax_err, iterations, len(seeds), report, report.summary())
        q, pos_err, ax_err = best
        lo, hi = self._range.T
        at_limit = np.isclose(q, lo, atol=2e-3) | np.isclose(q, hi, atol=2e-3)
        reason = "joint_limits" if at_limit.any() else "no_convergence"
        detail = (f"closest: {pos_err * 1e3:.2f} mm, {np.degrees(ax_err):.2f} deg"
                  + (f"; at the limit of {', '.join(f'joint_{i + 1}' for i in np.flatnonzero(at_limit))}"
                     if at_limit.any() else ""))
        return IKResult(False, q, reason, pos_err, ax_err, iterations, len(seeds), None, detail)
