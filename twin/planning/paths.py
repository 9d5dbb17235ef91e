"""Collision-free joint-space motion planning with OMPL, dense re-validation and time parameterisation.

* Validity = the twin's collision check at the safety margin (``CollisionChecker.is_free``).
* Planners: ``roadmap`` (default: the setup's cached multi-query roadmap, ``twin.planning.roadmap``, with RRTConnect
  where it cannot answer), or OMPL's RRTConnect or LBKPIECE1 (the seed paper's, MoveIt's default for the Ned2)
  with OMPL's path simplification.
* Every planned path is re-checked densely, interpolated at <= ``max_step_rad`` (0.01 rad) per joint, before
  it is returned; a path that fails is re-planned with a finer motion-checking resolution, never returned.
* Time: each segment between via-points is a rest-to-rest trapezoidal profile, all joints synchronised to the
  slowest, under the Ned2's MoveIt limits (real robot). Stopping at via-points is conservative and keeps the
  executed path exactly the validated polyline.
* OMPL's ``solve()`` holds the GIL: ``PlannerProcess`` runs it in a worker process so a live loop (viewer,
  bridge) keeps running; ``plan_path`` is the in-process call.
"""
from __future__ import annotations

import atexit
import multiprocessing as mp
import time
from dataclasses import dataclass

import numpy as np

from twin.bench.margins import DENSE_STEP_RAD
from twin.model.collision import CollisionChecker, CollisionReport
from twin.planning.planners import DEFAULT_PLANNER, PLANNERS


@dataclass
class PlanResult:
    ok: bool
    path: np.ndarray  # (M, 6) via-points, start and goal included (empty when not ok)
    reason: str | None = None
    planning_time_s: float = 0.0
    collision: CollisionReport | None = None
    attempts: int = 0


def densify(path: np.ndarray, max_step_rad: float = DENSE_STEP_RAD) -> np.ndarray:
    """The polyline through ``path`` with no joint moving more than ``max_step_rad`` between samples."""
    path = np.atleast_2d(path)
    out = [path[:1]]
    for a, b in zip(path[:-1], path[1:]):
        n = max(1, int(np.ceil(np.max(np.abs(b - a)) / max_step_rad)))
        s = np.linspace(0, 1, n + 1)[1:, None]
        out.append(a + s * (b - a))
    return np.vstack(out)


def first_collision(checker: CollisionChecker, path: np.ndarray, max_step_rad: float = DENSE_STEP_RAD):
    """Index into the densified path and report of its first colliding sample, or None if all are free."""
    dense = densify(path, max_step_rad)
    for i, q in enumerate(dense):
        if not checker.is_free(q):
            return i, checker.check(q)
    return None


# Each planner's budget per attempt, in evaluations of its termination condition (one per growth step): counted,
# not timed, so a plan is the same on a loaded or a slow machine (docs/planning.md section 3); each is about 2 s of
# a query that exhausts it on the reference machine (speed_ref 33; LBKPIECE1's steps are cheaper).
OMPL_ITERATIONS = {"RRTConnect": 5_000, "LBKPIECE1": 50_000}
SIMPLIFY_ROUNDS = 500  # PathSimplifier evaluations of its termination condition (it converges within ~70)


def _budget(iterations: int, timeout_s: float | None):
    """OMPL's termination condition: after ``iterations`` evaluations, or ``timeout_s`` of wall time if given
    (only a caller's cap; without one a plan does not depend on the machine's speed)."""
    from ompl import base as ob

    count = [0]
    deadline = None if timeout_s is None else time.perf_counter() + timeout_s

    def done() -> bool:
        count[0] += 1
        return count[0] > iterations or (deadline is not None and time.perf_counter() > deadline)

    return ob.PlannerTerminationCondition(done)


def _seed_ompl(ou, seed: int | None) -> None:
    """Every planner and sampler allocated after this draws from ``seed``'s sequence: the same query plans the
    same path whatever this process planned before (OMPL logs a harmless error when reseeded; it is silenced)."""
    if seed is None:
        return
    ou.setLogLevel(ou.LogLevel.LOG_NONE)
    ou.RNG.setSeed(seed + 1)
    ou.setLogLevel(ou.LogLevel.LOG_ERROR)


_ROADMAPS: dict = {}


def roadmap_for(checker: CollisionChecker, joint_range):
    """This process's roadmap of the checker's setup (from the disk cache, or built and cached); what it learns
    about its edges is written back when the process ends."""
    from twin.planning.roadmap import Roadmap

    key = (checker.assembly.setup, tuple(np.round(np.asarray(joint_range, float), 12).ravel()))
    if key not in _ROADMAPS:
        if not _ROADMAPS:
            atexit.register(save_roadmaps)
        _ROADMAPS[key] = Roadmap.for_setup(checker, joint_range)
    return _ROADMAPS[key]


def save_roadmaps() -> None:
    for roadmap in _ROADMAPS.values():
        if roadmap.dirty:
            try:
                roadmap.save()
            except OSError:  # a full or read-only cache folder costs only the head start next time
                pass


def plan_path(checker: CollisionChecker, joint_range: np.ndarray, q_start, q_goal, planner: str = DEFAULT_PLANNER,
              timeout_s: float | None = None, seed: int | None = 0) -> PlanResult:
    """A collision-free path between two configurations, planned in this process.

    Parameters
    ----------
    checker : CollisionChecker
        Validity at the margin.
    joint_range : ndarray, shape (6, 2)
        The joint ranges to plan in (rad).
    q_start, q_goal : array_like, shape (6,)
        The ends (rad).
    planner : {"roadmap", "RRTConnect", "LBKPIECE1"}
        ``roadmap`` answers from the setup's cached lazy roadmap and falls back to RRTConnect.
    timeout_s : float, optional
        A wall-clock cap per OMPL attempt (OMPL holds the GIL meanwhile). Without one an attempt ends after
        ``OMPL_ITERATIONS`` iterations, and the same query gives the same path on any machine.
    seed : int or None
        OMPL's seed for this query (None: OMPL's own, which varies from run to run).

    Returns
    -------
    PlanResult
        ``ok``, the path (M, 6) and why not.
    """
    if planner not in PLANNERS:
        raise ValueError(f"planner must be one of {', '.join(PLANNERS)}, got {planner!r}")
    q_start, q_goal = np.asarray(q_start, float), np.asarray(q_goal, float)
    for name, q in (("start", q_start), ("goal", q_goal)):
        report = checker.check(q)
        if not report.free:
            return PlanResult(False, np.empty((0, 6)), f"{name} configuration collides: {report.summary()}",
                              collision=report)
    t0 = time.perf_counter()
    if np.max(np.abs(q_goal - q_start)) < 1e-12:
        return PlanResult(True, np.stack([q_start, q_goal]), planning_time_s=0.0)
    if planner == "roadmap":
        path = roadmap_for(checker, joint_range).plan(checker, q_start, q_goal)
        if path is not None:
            return PlanResult(True, path, planning_time_s=time.perf_counter() - t0, attempts=1)
        planner = "RRTConnect"
    elif first_collision(checker, np.stack([q_start, q_goal])) is None:  # the straight segment is free
        return PlanResult(True, np.stack([q_start, q_goal]), planning_time_s=time.perf_counter() - t0, attempts=0)
    return _ompl_path(checker, joint_range, q_start, q_goal, planner, timeout_s, seed, t0)


def _ompl_path(checker, joint_range, q_start, q_goal, planner, timeout_s, seed, t0) -> PlanResult:
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    ou.setLogLevel(ou.LogLevel.LOG_ERROR)
    space = ob.RealVectorStateSpace(6)
    bounds = ob.RealVectorBounds(6)
    for i, (lo, hi) in enumerate(joint_range):
        bounds.setLow(i, float(lo))
        bounds.setHigh(i, float(hi))
    space.setBounds(bounds)
    extent = float(np.linalg.norm(joint_range[:, 1] - joint_range[:, 0]))
    q_buf = np.empty(6)

    def valid(state) -> bool:
        for i in range(6):
            q_buf[i] = state[i]
        return bool(checker.is_free(q_buf))

    def make_state(q):
        s = space.allocState()
        for i, v in enumerate(q):
            s[i] = float(v)
        return s

    resolution_rad = 0.02
    for attempt in range(1, 4):
        _seed_ompl(ou, seed)
        ss = og.SimpleSetup(space)
        ss.setStateValidityChecker(valid)
        ss.getSpaceInformation().setStateValidityCheckingResolution(resolution_rad / extent)
        ss.setStartAndGoalStates(make_state(q_start), make_state(q_goal))
        si = ss.getSpaceInformation()
        ss.setPlanner(og.RRTConnect(si) if planner == "RRTConnect" else og.LBKPIECE1(si))
        solved = ss.solve(_budget(OMPL_ITERATIONS[planner], timeout_s))
        if not solved or not ss.haveExactSolutionPath():
            budget = f"{OMPL_ITERATIONS[planner]} iterations" + ("" if timeout_s is None else f" or {timeout_s:g} s")
            return PlanResult(False, np.empty((0, 6)), f"{planner} found no path in {budget}",
                              planning_time_s=time.perf_counter() - t0, attempts=attempt)
        ss.simplifySolution(_budget(SIMPLIFY_ROUNDS, None))
        states = ss.getSolutionPath().getStates()
        path = np.array([[s[i] for i in range(6)] for s in states])
        path[0], path[-1] = q_start, q_goal
        if first_collision(checker, path) is None:
            return PlanResult(True, path, planning_time_s=time.perf_counter() - t0, attempts=attempt)
        resolution_rad /= 4  # the motion checker stepped over an obstacle: check motions more finely
    return PlanResult(False, np.empty((0, 6)), "no path survived dense re-validation",
                      planning_time_s=time.perf_counter() - t0, attempts=3)


def _profile(tau: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Normalised position 0..1 at time tau of a rest-to-rest move of duration T: constant acceleration over
    the first quarter, cruise, constant deceleration over the last quarter (peak speed 4/(3T), peak
    acceleration 16/(3T^2))."""
    ta = T / 4
    v = 4 / (3 * T)
    a = v / ta
    tau = np.clip(tau, 0, T)
    return np.where(tau < ta, 0.5 * a * tau**2,
                    np.where(tau < T - ta, 0.5 * a * ta**2 + v * (tau - ta), 1 - 0.5 * a * (T - tau) ** 2))


@dataclass
class Trajectory:
    """Times for a path's via-points, and the joint positions in between (rest-to-rest trapezoids).

    Attributes
    ----------
    via : ndarray, shape (M, 6)
        Via-points (rad).
    times : ndarray, shape (M,)
        Arrival time at each (s).
    vmax, amax : ndarray, shape (6,)
        The velocity (rad/s) and acceleration (rad/s^2) limits the times keep.
    """
    via: np.ndarray  # (M, 6)
    times: np.ndarray  # (M,) arrival time at each via-point, s
    vmax: np.ndarray
    amax: np.ndarray

    @property
    def duration_s(self) -> float:
        return float(self.times[-1])

    def sample(self, t) -> np.ndarray:
        """Joint positions at times t (rest-to-rest trapezoid on each segment)."""
        t = np.atleast_1d(np.asarray(t, float))
        if len(self.via) == 1:
            return np.repeat(self.via, len(t), axis=0)
        k = np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, len(self.via) - 2)
        T = self.times[k + 1] - self.times[k]
        s = np.ones_like(t)
        moving = T > 0
        s[moving] = _profile(t[moving] - self.times[k][moving], T[moving])
        return self.via[k] + s[:, None] * (self.via[k + 1] - self.via[k])


def time_parameterize(path: np.ndarray, vmax, amax) -> Trajectory:
    """Arrival times for the via-points (``docs/planning.md`` section 5): each segment the time a rest-to-rest move
    takes with a quarter-half-quarter profile (peak speed 4/3 and peak acceleration 16/3 of the segment's mean),
    the shortest that keeps every joint within the limits.

    Parameters
    ----------
    path : array_like, shape (M, 6)
        Via-points (rad).
    vmax, amax : array_like, shape (6,)
        Joint velocity (rad/s) and acceleration (rad/s^2) limits (default: the Ned2's).

    Returns
    -------
    Trajectory
        The path with its times.

    Examples
    --------
    >>> from twin.model.robot import default_robot
    >>> from twin.planning.paths import time_parameterize
    >>> vmax, amax = default_robot().limits()  # the Ned2's
    >>> round(time_parameterize([[0.0] * 6, [0.5, 0, 0, 0, 0, 0]], vmax, amax).duration_s, 3)  # joint 1, half a radian
    1.155
    """
    path = np.atleast_2d(np.asarray(path, float))
    times = [0.0]
    for a, b in zip(path[:-1], path[1:]):
        d = np.abs(b - a)
        T = float(np.max(np.maximum(4 / 3 * d / vmax, np.sqrt(16 / 3 * d / amax)))) if d.any() else 0.0
        times.append(times[-1] + T)
    return Trajectory(path, np.array(times), np.asarray(vmax, float), np.asarray(amax, float))


# --- worker process -----------------------------------------------------------------------------------------

def _worker(conn, setup) -> None:
    from twin.model.twin import Twin

    twin = Twin(setup)
    checker = CollisionChecker(twin.assembly, sag=twin.sag)  # the links where gravity puts them, as the gate checks
    while True:
        msg = conn.recv()
        if msg is None:
            break
        q_start, q_goal, planner, timeout_s, seed = msg
        try:
            r = plan_path(checker, twin.planning_range, q_start, q_goal, planner, timeout_s, seed)
            conn.send(("ok", (r.ok, r.path, r.reason, r.planning_time_s, r.attempts)))
        except Exception as err:  # noqa: BLE001 - report to the caller, keep serving
            conn.send(("error", f"{type(err).__name__}: {err}"))


class PlannerProcess:
    """OMPL in a worker process (spawned: no forked MuJoCo state), so the caller's loop keeps running."""

    def __init__(self, setup):
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_worker, args=(child, setup), daemon=True)
        self._proc.start()

    def plan(self, q_start, q_goal, planner: str = DEFAULT_PLANNER, timeout_s: float | None = None,
             seed: int | None = 0, wait_s: float | None = None) -> PlanResult:
        self._conn.send((np.asarray(q_start, float), np.asarray(q_goal, float), planner, timeout_s, seed))
        if not self._conn.poll(wait_s if wait_s is not None else 60 + 4 * (timeout_s or 5.0)):
            raise TimeoutError("planner process did not answer")
        kind, payload = self._conn.recv()
        if kind == "error":
            raise RuntimeError(f"planner process failed: {payload}")
        ok, path, reason, t, attempts = payload
        return PlanResult(ok, path, reason, t, None, attempts)

    def close(self) -> None:
        if self._proc.is_alive():
            self._conn.send(None)
            self._proc.join(timeout=5)
        if self._proc.is_alive():
            self._proc.kill()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
