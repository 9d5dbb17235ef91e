"""Collision-free field design: other free poses that make the same field (seed paper Fig. 3B-E, and beyond).

Methods, each returning a ``Design`` checked against the exact model and the MuJoCo collision check:

* ``axis``: the axis-aligned pose (targets.pose_for_field + pose IK).
* ``replace``: the paper's algorithm. (i) the TCP goes to the magnet centre; (ii) the magnet is displaced
  perpendicular to the sensor direction (search over directions and sizes) to a free position; (iii) it turns
  to the dipole-inverse orientation m ~ (6 pi/mu0)(B.r)|r| r - (4 pi/mu0)|r|^3 B, then refined with the exact
  model; (iv) it moves along its own axis until |B| is restored (1/r^3 first, then the exact model). Steps
  (iii)-(iv) are repeated once because (iv) turns r. The first displacement whose pose is reachable and free wins.
* ``field-ik``: beyond the paper, IK on the field itself (``FieldTask``, exact model) with mink's collision
  avoidance at the margin, from several seeds: the previous waypoint, the axis pose, then the placement survey
  (``twin.placements``): every placement around the sensor that makes the field exactly (1125 directions),
  pruned to those whose tool alone is clear of the scene, and pose IK at some of them, first spread over the
  free region, then closing in on the nearest miss (the one free pocket under the confocal objective is ~10 deg
  wide). Among the free solutions the one with the best clearance and least joint travel is chosen.
* ``auto``: axis if it meets the tolerance, else field-ik, else replace.

Similarity as in the paper, with its sign fixed: S = exp(-||B2 - B1||^2 / (2 d^2)), d = 3 mT.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import mink
import mujoco
import numpy as np
from scipy.optimize import brentq, least_squares
from scipy.spatial.transform import Rotation

from twin.errors import ConfigError
from twin.field import dipole_moment_for_field
from twin.field_task import FieldTask
from twin.ik import PoseIK
from twin.ned2 import HOME, PLANNING_LIMIT_MARGIN_RAD
from twin.placements import RESIDUAL_TOL_T, Placements, ToolClearance, field_placements
from twin.rotations import angle_between, frames_with_x
from twin.scan import distance_limits
from twin.targets import pose_for_field
from twin.workspace import fibonacci_sphere

SIMILARITY_D_T = 3e-3
METHODS = ("axis", "replace", "field-ik", "auto")
ANGLE_TOL_RAD = math.radians(0.5)
AMPLITUDE_TOL_T = 0.05e-3
MISS_M_PER_RAD = 0.02  # how a pose IK miss weighs angle against distance (1 deg ~ 0.35 mm)
HARD_TARGET_SEEDS = 120
SURVEY_DIRECTIONS = 1500  # ~5 deg apart: the free pockets of a crowded scene can be 10 deg wide


def similarity(B2, B1, d_T: float = SIMILARITY_D_T) -> float:
    return float(np.exp(-np.sum((np.asarray(B2) - np.asarray(B1)) ** 2) / (2 * d_T**2)))


@dataclass
class Design:
    method: str
    ok: bool
    q: np.ndarray | None
    B_target: np.ndarray  # sensor frame, T
    B_achieved: np.ndarray  # sensor frame, T (nan when not ok)
    reason: str | None = None
    clearance_m: float = math.nan
    steps: list[dict] = field(default_factory=list)  # replace: the pose after each step

    @property
    def similarity(self) -> float:
        return similarity(self.B_achieved, self.B_target) if self.ok else 0.0

    @property
    def angle_error_rad(self) -> float:
        return float(angle_between(self.B_achieved, self.B_target)) if self.ok else math.nan

    @property
    def amplitude_error_T(self) -> float:
        return float(abs(np.linalg.norm(self.B_achieved) - np.linalg.norm(self.B_target))) if self.ok else math.nan

    @property
    def within_tolerance(self) -> bool:
        return self.ok and self.angle_error_rad <= ANGLE_TOL_RAD and self.amplitude_error_T <= AMPLITUDE_TOL_T


class FieldDesigner:
    def __init__(self, twin, ik: PoseIK | None = None):
        self.twin = twin
        self.ik = ik or PoseIK(twin)
        self.checker = self.ik.checker
        # Candidate poses are many and mostly seeds: a quick IK (structured seeds only, fewer iterations).
        self.quick_ik = PoseIK(twin, checker=self.checker, random_seeds=0, max_iterations=30)
        self.limits = distance_limits(twin)
        self.sign = twin.setup.tool.sign
        model = twin.model
        self._site = twin.assembly.magnet_site
        self._qadr = twin.assembly.joint_qpos
        robot = twin.assembly.robot_geoms.tolist()
        self._scene_geoms = twin.assembly.scene_geoms.tolist()
        movable = [g for g in robot if model.body_dofnum[model.geom_bodyid[g]] > 0 or model.geom_bodyid[g] in
                   {model.body("tool/magnet_tool").id}]
        self._movable_geoms = [g for g in movable if model.geom_bodyid[g] != model.body("base_link").id]
        self.configuration = mink.Configuration(model)
        self.field_task = FieldTask(twin.field, twin.sensor_pos, self._site, np.zeros(3))
        self.posture = mink.PostureTask(model, cost=1e-2)
        pairs = [([model.geom(g).name for g in self._movable_geoms], [model.geom(g).name for g in self._scene_geoms])]
        joint_limit = mink.ConfigurationLimit(model, gain=0.95, min_distance_from_limits=PLANNING_LIMIT_MARGIN_RAD)
        self.limits_qp = [joint_limit,
                          mink.CollisionAvoidanceLimit(model, pairs, minimum_distance_from_collisions=twin.setup.margin_m + 0.002,
                                                       collision_detection_distance=0.05)] if self._scene_geoms else \
            [joint_limit]
        self._data = mujoco.MjData(model)
        self.tool_clearance = ToolClearance(twin.assembly)
        # Directions from the sensor for the placement survey: not from below the stage's top (> 30 deg down).
        directions = fibonacci_sphere(SURVEY_DIRECTIONS)
        self._survey_directions = directions[directions[:, 2] >= -0.5]

    # --- helpers -------------------------------------------------------------------------------------------
    def validate_target(self, B_sensor_T) -> np.ndarray:
        B = np.asarray(B_sensor_T, float)
        lo, hi = self.limits.field_range_T(self.twin.field)
        if B.shape != (3,) or not np.all(np.isfinite(B)) or np.linalg.norm(B) == 0:
            raise ConfigError(f"target field must be 3 finite components, not all zero; got {B * 1e3} mT")
        if not lo <= np.linalg.norm(B) <= hi:
            raise ConfigError(f"|B| = {np.linalg.norm(B) * 1e3:.3f} mT is outside what the magnet makes with its face "
                              f"clear of the sensor: achievable {lo * 1e3:.3f}-{hi * 1e3:.1f} mT")
        return B

    def clearance(self, q) -> float:
        """Smallest distance between the moving robot/tool geoms and the scene (capped at 0.1 m)."""
        d, m = self._data, self.twin.model
        d.qpos[self._qadr] = q
        mujoco.mj_kinematics(m, d)
        best = 0.1
        for g in self._movable_geoms:
            for s in self._scene_geoms:
                best = min(best, mujoco.mj_geomDistance(m, d, g, s, best, None))
        return float(best)

    def _finish(self, method, q, B_target, reason=None, steps=None) -> Design:
        if q is None:
            return Design(method, False, None, B_target, np.full(3, np.nan), reason, steps=steps or [])
        B = self.twin.state(q).B_sensor
        return Design(method, True, np.asarray(q), B_target, B, None, self.clearance(q), steps or [])

    def _axis_target(self, B_sensor):
        """The axis-aligned pose target for B (sensor frame): what every method starts from."""
        return pose_for_field(B_sensor, self.twin.sensor_pos, self.twin.sensor_rot, self.twin.field, self.limits,
                              self.sign)

    def _to_world(self, B_sensor):
        return self.twin.sensor_rot @ B_sensor

    # --- methods -------------------------------------------------------------------------------------------
    def axis(self, B_sensor_T, q_prev=None) -> Design:
        B = self.validate_target(B_sensor_T)
        target = self._axis_target(B)
        sol = self.ik.solve(target.magnet_position, target.axis, q_start=q_prev)
        return self._finish("axis", sol.q if sol.ok else None, B, None if sol.ok else f"axis pose: {sol.reason}")

    def _dipole_pose(self, B_world, position, iterations: int = 2):
        """Steps (iii)-(iv) from a magnet position: dipole-inverse axis refined with the exact model, then along
        the axis to the exact |B|. Returns (position, axis, steps)."""
        p = self.twin.sensor_pos
        steps = []
        for _ in range(iterations):
            m = dipole_moment_for_field(B_world, p - position)
            axis = self.sign * m / np.linalg.norm(m)
            steps.append({"step": "iii dipole inverse", "position_m": position.tolist(), "axis": axis.tolist()})

            def direction_residual(angles):
                ax = Rotation.from_rotvec(_small_rotvec(axis, angles)).apply(axis)
                Bw = self.twin.field.world(p, position[None], frames_with_x(ax))[0]
                return Bw / np.linalg.norm(Bw) - B_world / np.linalg.norm(B_world)

            fit = least_squares(direction_residual, np.zeros(2), xtol=1e-12, ftol=1e-12)
            axis = Rotation.from_rotvec(_small_rotvec(axis, fit.x)).apply(axis)
            steps.append({"step": "iii exact refinement", "position_m": position.tolist(), "axis": axis.tolist()})
            target = np.linalg.norm(B_world)

            def magnitude(s):
                Bw = self.twin.field.world(p, (position + s * axis)[None], frames_with_x(axis))[0]
                return np.linalg.norm(Bw - self.twin.field.background_T) - target

            now = magnitude(0.0) + target
            r = np.linalg.norm(p - position)
            s0 = r * (1 - (now / target) ** (1 / 3))  # 1/r^3 estimate of the move toward the sensor
            try:
                lo, hi = sorted((s0 - 0.03, s0 + 0.03))
                s = brentq(magnitude, lo, hi, xtol=1e-9) if magnitude(lo) * magnitude(hi) < 0 else s0
            except ValueError:
                s = s0
            position = position + s * axis
            steps.append({"step": "iv along the axis", "position_m": position.tolist(), "axis": axis.tolist(),
                          "moved_mm": s * 1e3})
        return position, axis, steps

    def replace(self, B_sensor_T, q_prev=None, directions: int = 12,
                sizes_m=(0.02, 0.04, 0.06, 0.08, 0.10, 0.12, 0.15)) -> Design:
        B = self.validate_target(B_sensor_T)
        Bw = self._to_world(B)
        target = self._axis_target(B)
        start = target.magnet_position
        u = _perp(target.axis)
        v = np.cross(target.axis, u)
        tried = 0
        for size in sizes_m:  # smallest displacement first
            for phi in np.linspace(0, 2 * np.pi, directions, endpoint=False):
                offset = size * (np.cos(phi) * u + np.sin(phi) * v)
                position, axis, steps = self._dipole_pose(Bw, start + offset)
                if np.linalg.norm(self.twin.sensor_pos - position) < self.limits.min_m:
                    continue
                tried += 1
                sol = self.quick_ik.solve(position, axis, q_start=q_prev)
                if sol.ok:
                    steps = [{"step": "i axis pose (target)", "position_m": start.tolist(), "axis": target.axis.tolist()},
                             {"step": "ii displaced", "position_m": (start + offset).tolist(), "offset_mm": size * 1e3,
                              "direction_deg": float(np.degrees(phi))}] + steps
                    return self._finish("replace", sol.q, B, steps=steps)
        return self._finish("replace", None, B, f"no free displaced pose among {tried} tried")

    def field_ik(self, B_sensor_T, q_prev=None, max_iterations: int = 80, n_seeds: int = 24,
                 keep: int = 3) -> Design:
        B = self.validate_target(B_sensor_T)
        Bw = self._to_world(B)
        self.field_task.set_target(Bw)
        survey: dict = {"found": 0}
        found, tried = [], 0
        for seed in self._field_seeds(B, Bw, q_prev, n_seeds, survey):
            tried += 1
            q = self._descend_field(seed, Bw, max_iterations)
            if q is None or not self.checker.is_free(q):
                continue
            found.append(q)
            survey["found"] = len(found)
            if len(found) >= keep:
                break
        if not found:
            return self._finish("field-ik", None, B, f"no free solution from {tried} seeds; {survey['free']} of "
                                f"{survey['placements']} placements making this field leave the tool clear of the "
                                f"scene, the arm reached {survey['reached']} of the {survey['tried']} tried")
        ref = np.asarray(q_prev if q_prev is not None else HOME)
        best = max(found, key=lambda q: min(self.clearance(q), 0.03) - 0.01 * np.max(np.abs(q - ref)))
        return self._finish("field-ik", best, B)

    def placement_survey(self, Bw) -> tuple[Placements, np.ndarray]:
        """Every placement making Bw (world) from directions above the stage, with the tool's own clearance."""
        p = self.twin.sensor_pos
        placements = field_placements(self.twin.field, p, Bw, self._survey_directions)
        reach = np.linalg.norm(placements.positions - self.twin.shoulder_pos, axis=1) <= self.ik.reach_m
        exact = placements.residual_T < RESIDUAL_TOL_T
        away = np.linalg.norm(placements.positions - p, axis=1) >= self.limits.min_m
        placements = placements.subset(reach & exact & away)
        return placements, self.tool_clearance(placements.positions, placements.axes)

    def _field_seeds(self, B, Bw, q_prev, n_seeds, survey: dict):
        """Seeds, lazily: the previous waypoint, the axis pose, then pose IK at placements whose tool is clear of
        the scene. The first half of the n_seeds placements spread over the free region (farthest-point order
        from the one nearest the previous magnet position, so a scan keeps to one side when it can); the second
        half closes in on the nearest miss so far (a reachable pocket is often a few degrees wide, and the
        misses around it are near). Placements the arm reaches free are yielded at once; the arm's colliding
        attempts are kept for last, for the collision-avoiding descent. The caller keeps survey["found"] up to
        date, so the budget widens only while nothing has been found."""
        if q_prev is not None:
            yield np.asarray(q_prev, float)
        target = self._axis_target(B)
        yield self.quick_ik.solve(target.magnet_position, target.axis, q_start=q_prev).q
        placements, clearance = self.placement_survey(Bw)
        free = placements.subset(clearance >= self.twin.setup.margin_m + 0.001)
        start = self.twin.state(q_prev).magnet_pos if q_prev is not None else target.magnet_position
        spread = _spread_order(free.positions, start, n_seeds // 2)
        survey.update(placements=len(placements), free=len(free), tried=0, reached=0)
        untried = np.ones(len(free), bool)
        deferred, nearest_miss = [], (np.inf, None)
        # The budget is n_seeds; while nothing is reached, up to HARD_TARGET_SEEDS (a pocket to close in on).
        while survey["tried"] < min(n_seeds if survey["reached"] or survey["found"] else HARD_TARGET_SEEDS, len(free)):
            if survey["tried"] < len(spread):
                k = spread[survey["tried"]]
            else:
                anchor = free.positions[nearest_miss[1]] if nearest_miss[1] is not None else start
                k = int(np.flatnonzero(untried)[np.argmin(np.linalg.norm(free.positions[untried] - anchor, axis=1))])
            untried[k] = False
            survey["tried"] += 1
            sol = self.quick_ik.solve(free.positions[k], free.axes[k], q_start=q_prev)
            if sol.ok:
                survey["reached"] += 1
                yield sol.q
                continue
            if sol.reason != "out_of_reach":
                deferred.append(sol.q)
            miss = sol.position_error_m + MISS_M_PER_RAD * sol.axis_error_rad
            if miss < nearest_miss[0]:
                nearest_miss = (miss, k)
        yield from deferred
        yield HOME

    def _descend_field(self, q0, Bw, max_iterations):
        cfg = self.configuration
        q = cfg.q.copy()
        q[self._qadr] = q0
        cfg.update(q)
        self.posture.set_target(q)
        tasks = [self.field_task, self.posture]
        for _ in range(max_iterations):
            err = self.field_task.compute_error(cfg)
            if np.linalg.norm(err) < 2e-3:  # 2 uT
                return np.clip(cfg.q[self._qadr], *self.twin.planning_range.T)
            try:
                v = mink.solve_ik(cfg, tasks, dt=1.0, solver="daqp", damping=1e-4, limits=self.limits_qp)
            except mink.exceptions.NoSolutionFound:
                # A seed inside the margin makes the collision rows infeasible: step without them; the final
                # MuJoCo check still decides.
                v = mink.solve_ik(cfg, tasks, dt=1.0, solver="daqp", damping=1e-4, limits=self.limits_qp[:1])
            cfg.integrate_inplace(np.clip(v, -0.3, 0.3), 1.0)
        return None

    def auto(self, B_sensor_T, q_prev=None) -> Design:
        tried = []
        for method in (self.axis, self.field_ik, self.replace):
            d = method(B_sensor_T, q_prev)
            tried.append(d)
            if d.within_tolerance:
                d.method = f"auto:{d.method}"
                return d
        best = max(tried, key=lambda d: d.similarity)
        best.method = f"auto:{best.method}"
        if not best.ok:
            best.reason = "; ".join(f"{d.method}: {d.reason}" for d in tried)
        return best

    def design(self, method: str, B_sensor_T, q_prev=None) -> Design:
        if method not in METHODS:
            raise ConfigError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
        return {"axis": self.axis, "replace": self.replace, "field-ik": self.field_ik, "auto": self.auto}[method](
            B_sensor_T, q_prev)


def _spread_order(points: np.ndarray, start, n: int) -> list[int]:
    """Farthest-point order over points (N,3), starting from the one nearest start; at most n indices."""
    if len(points) == 0:
        return []
    order = [int(np.argmin(np.linalg.norm(points - start, axis=1)))]
    gap = np.linalg.norm(points - points[order[0]], axis=1)
    while len(order) < min(n, len(points)):
        order.append(int(np.argmax(gap)))
        gap = np.minimum(gap, np.linalg.norm(points - points[order[-1]], axis=1))
    return order


def _perp(axis) -> np.ndarray:
    """A unit vector perpendicular to axis: the magnet's y in the plane of world z where possible (the
    paper's 'translate in y or z')."""
    trial = np.cross(axis, [0, 0, 1.0])
    if np.linalg.norm(trial) < 1e-6:
        trial = np.cross(axis, [0, 1.0, 0])
    return trial / np.linalg.norm(trial)


def _small_rotvec(axis, angles) -> np.ndarray:
    u = _perp(axis)
    v = np.cross(axis, u)
    return angles[0] * u + angles[1] * v
