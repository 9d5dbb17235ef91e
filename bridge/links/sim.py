"""The ``sim`` backend: the twin stepped as a physical simulation.

Position servos (the MJCF actuators) track the commanded trajectory under gravity with the tool's mass; the
trajectory is the rest-to-rest profile of ``twin.planning.paths`` under the Ned2's velocity and acceleration limits
(scaled by ``speed``), so a move takes the time the real arm takes and shows the servos' tracking error.
``holding_torques`` reports the torque each joint needs to hold the magnet against the motors' limits.
Learning mode switches the servos off; ``set_joints_by_hand`` then moves the arm as a hand would.
``time_scale`` = 1 runs in real time (emulators), 0 as fast as the CPU goes (tests).

A real arm does not land exactly where it reports: its repeatability (docs/budget.md section 2.3) is drawn per
move as ``joint_noise_rad`` per joint, an error its encoders do not see (backlash and compliance after them).
``joints()`` is what the arm reports; ``true_joints()``, the simulation's ground truth, adds that error.
"""
from __future__ import annotations

import threading
import time

import numpy as np

from bridge.links.robot import RobotError, RobotLink
from twin.core.lazy import lazy_module
from twin.model.assembly import build_model
from twin.model.collision import CollisionChecker
from twin.model.robot import RobotDescription
from twin.planning.paths import time_parameterize

mujoco = lazy_module("mujoco")

SETTLE_S = 0.3
MIN_SPEED = 0.01  # the slowest move the arm is asked for is a guarded touch at 0.05
SETTLED_RAD_S = 2e-5  # below this every joint is at rest (docs/bridge.md section 2)


class SimRobot(RobotLink):
    name = "sim"

    def __init__(self, setup=None, q0=(0.0, 0.5, -1.25, 0.0, 0.0, 0.0), time_scale: float = 0.0,
                 joint_noise_rad: float = 0.0, seed: int = 0):
        self.assembly = build_model(setup)
        self.model = self.assembly.model
        self.data = mujoco.MjData(self.model)
        self.checker = CollisionChecker(self.assembly)
        self._adr = self.assembly.joint_qpos
        self._dof = self.assembly.joint_dof
        self.robot = RobotDescription.from_model(self.model)  # its joints and limits, from its MJCF
        self._range = self.model.jnt_range[[self.model.joint(j).id for j in self.robot.joints]].copy()
        self.time_scale = time_scale
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._learning = False
        self._collision = False
        self.calibrated = False
        self.max_tracking_error = 0.0
        self.unfree_samples = 0
        self.sim_time_s = 0.0  # simulated seconds the arm has spent moving and settling
        self.joint_noise_rad = float(joint_noise_rad)
        self._rng = np.random.default_rng(seed)
        self._hidden = np.zeros(6)  # where the arm really is, less where it reports
        self.data.qpos[self._adr] = q0
        self.data.ctrl[:] = q0
        mujoco.mj_forward(self.model, self.data)

    # --- RobotLink ---------------------------------------------------------------------------------------
    def connect(self) -> None:
        pass

    def calibrate(self) -> None:
        self.calibrated = True

    def joints(self) -> np.ndarray:
        with self._lock:
            return self.data.qpos[self._adr].copy()

    def true_joints(self) -> np.ndarray:
        """Where the joints really are: the reported angles plus this move's repeatability error."""
        with self._lock:
            return self.data.qpos[self._adr] + self._hidden

    def move_joints(self, q, speed: float = 1.0) -> None:
        """Move to q (blocking) along the rest-to-rest profile; RobotError when the move cannot start or is
        stopped before its end (by ``stop()`` or the collision detection)."""
        q = self._checked_target(q)
        if not (MIN_SPEED <= speed <= 1):  # NaN fails too; a speed of 1e-9 would be a move of years
            raise RobotError(f"speed must be in [{MIN_SPEED:g}, 1] of the maximum, got {speed!r}")
        self._run(time_parameterize(np.stack([self.joints(), q]), self.robot.velocity_limits_rad_s * speed,
                                    self.robot.acceleration_limits_rad_s2 * speed))

    def _checked_target(self, q) -> np.ndarray:
        q = np.asarray(q, float)
        if q.shape != (6,) or not np.all(np.isfinite(q)):
            raise RobotError(f"joint target must be six finite angles, got {q.tolist()!r:.120}")
        outside = (q < self._range[:, 0] - 1e-6) | (q > self._range[:, 1] + 1e-6)
        if outside.any():
            j = int(np.flatnonzero(outside)[0])
            raise RobotError(f"joint_{j + 1} target {q[j]:.4f} rad is outside its range "
                             f"[{self._range[j, 0]:.4f}, {self._range[j, 1]:.4f}] rad")
        return q

    supports_trajectories = True
    reads_while_moving = True
    stops_mid_move = True

    def execute_trajectory(self, trajectory, speed: float = 1.0) -> None:
        """Follow a timed trajectory (``duration_s``, ``sample(t)``; ``twin.planning.smoothing``) as one motion,
        from where the arm is; RobotError as ``move_joints``."""
        T = float(trajectory.duration_s)
        if not (np.isfinite(T) and 0 <= T <= 3600):
            raise RobotError(f"a trajectory of {T!r} s is not a motion")
        for q in trajectory.sample(np.linspace(0, T, 50)):
            self._checked_target(q)
        start = trajectory.sample([0.0])[0]
        if np.max(np.abs(start - self.joints())) > 1e-3:
            raise RobotError(f"the trajectory starts {np.degrees(np.max(np.abs(start - self.joints()))):.2f} deg "
                             f"from where the arm is")
        self._run(trajectory)

    def _run(self, traj) -> None:
        if self._learning:
            raise RobotError("the arm is in learning mode (torque off): it cannot move")
        if self._collision:
            raise RobotError("a collision was detected: clear it before moving")
        self._stop.clear()
        self._start_depth = min(0.0, self._penetration())
        self._follow(traj)
        if self.joint_noise_rad:
            self._hidden = self._rng.normal(0.0, self.joint_noise_rad, 6)
        self._check_real_contact()
        if self._stop.is_set():
            raise RobotError("the arm stopped before reaching its target: " +
                             ("collision detected" if self._collision else "stop requested"))

    def _follow(self, traj) -> None:
        dt = self.model.opt.timestep
        n_move = int(np.ceil(traj.duration_s / dt))
        targets = traj.sample(np.minimum(np.arange(n_move + int(SETTLE_S / dt)) * dt, traj.duration_s))
        t_wall = time.perf_counter()
        for k, target in enumerate(targets):
            if k >= n_move and k % 10 == 0 and self._settled():
                self.sim_time_s += (len(targets) - k) * dt  # it would sit still for the rest of the settling time
                with self._lock:
                    mujoco.mj_forward(self.model, self.data)  # the sensors at the pose it rests in
                return
            if self._stop.is_set():
                with self._lock:
                    self.data.ctrl[:] = self.data.qpos[self._adr]  # hold where it is
                return
            with self._lock:
                self.data.ctrl[:] = target
                mujoco.mj_step(self.model, self.data)
                self.sim_time_s += dt
                if k % 25 == 0:
                    q = self.data.qpos[self._adr]
                    self.max_tracking_error = max(self.max_tracking_error, float(np.max(np.abs(q - target))))
                    if not self.checker.is_free(q):
                        self.unfree_samples += 1  # inside the margin while moving (a benchmark counts these)
                        self._check_real_contact()
            if self.time_scale > 0:
                ahead = (k + 1) * dt * self.time_scale - (time.perf_counter() - t_wall)
                if ahead > 0:
                    time.sleep(ahead)

    def _settled(self) -> bool:
        """The servos have come to rest: no joint faster than SETTLED_RAD_S (the rest of the settling time would
        move it by less than a micrometre at the magnet)."""
        with self._lock:
            return float(np.max(np.abs(self.data.qvel[self._dof]))) < SETTLED_RAD_S

    def _penetration(self) -> float:
        """The deepest real contact of the arm now (m, negative = penetration; 0 when none)."""
        report = self.checker.check(self.data.qpos[self._adr])
        return min([c.distance_m for c in report.contacts] + [0.0])

    def _check_real_contact(self) -> None:
        """The collision flag: a real contact deeper than when the move started, as the Ned2's current-based
        detection would see it (moving out of a contact it is already in is allowed)."""
        if self._penetration() < getattr(self, "_start_depth", 0.0) - 5e-4:
            self._collision = True
            self._stop.set()

    def set_learning_mode(self, enabled: bool) -> None:
        with self._lock:
            self._learning = bool(enabled)
            gains = self.model.actuator_gainprm
            if enabled:
                self._saved_gains = (gains.copy(), self.model.actuator_biasprm.copy())
                gains[:, 0] = 0
                self.model.actuator_biasprm[:, :3] = 0
            elif hasattr(self, "_saved_gains"):
                gains[:], self.model.actuator_biasprm[:] = self._saved_gains
                self.data.ctrl[:] = self.data.qpos[self._adr]

    def settle(self, seconds: float) -> None:
        """The simulated move already includes its settling time; in real time, wait as the arm would."""
        if self.time_scale > 0:
            time.sleep(seconds * self.time_scale)

    def learning_mode(self) -> bool:
        return self._learning

    def stop(self) -> None:
        self._stop.set()

    def collision_detected(self) -> bool:
        return self._collision

    def clear_collision(self) -> None:
        self._collision = False

    def close(self) -> None:
        self.stop()

    # --- simulation side ---------------------------------------------------------------------------------
    def set_joints_by_hand(self, q) -> None:
        """Hand-guiding in learning mode: the arm goes where the hand puts it (within the joint ranges)."""
        if not self._learning:
            raise RobotError("set_joints_by_hand needs learning mode (torque off)")
        q = np.asarray(q, float)
        lo, hi = self._range.T
        if q.shape != (6,) or not np.all(np.isfinite(q)) or np.any(q < lo - 1e-9) or np.any(q > hi + 1e-9):
            raise RobotError(f"joints {np.round(q, 4).tolist()!r:.120} are not six finite angles within the ranges")
        with self._lock:
            self.data.qpos[self._adr] = q
            self.data.qvel[:] = 0
            self._hidden = np.zeros(6)  # a hand puts the arm where its encoders say
            mujoco.mj_forward(self.model, self.data)

    def field_T(self) -> np.ndarray | None:
        """B at the sensor (T, sensor frame) as the model's field plugin reads it for the arm's present pose (None
        when the model has no field sensors: the twin computes it in Python then)."""
        sensors = self.assembly.field_sensors
        if not sensors:
            return None
        with self._lock:  # every step and every hand move computes the sensors
            adr = sensors["sensor"]
            return self.data.sensordata[adr:adr + 3].copy()

    def raise_collision(self) -> None:
        """Fault injection: the arm's collision detection fires."""
        self._collision = True
        self._stop.set()

    def holding_torques(self) -> dict:
        """Torque needed to hold the current pose (gravity with the tool) against each motor's limit."""
        with self._lock:
            d = mujoco.MjData(self.model)
            d.qpos[:] = self.data.qpos
            mujoco.mj_forward(self.model, d)
            bias = d.qfrc_bias[self._dof].copy()
        limit = self.model.actuator_forcerange[:, 1]
        return {"torque_Nm": bias.tolist(), "limit_Nm": limit.tolist(), "fraction": (np.abs(bias) / limit).tolist(),
                "holds": bool(np.all(np.abs(bias) < limit))}
