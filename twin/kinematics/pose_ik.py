"""Pose IK for the magnet: centre at a point, tool x axis along a direction, roll free (an axial magnet) or
set by where the moment must point (a transverse magnet: ``moment``, docs/ik.md section 7).

Every solution branch comes from the complete closed-form IK (``twin.kinematics.magnet_ik``, ``docs/ik.md``); the joint
ranges (less the planning margin) and the MuJoCo collision check (self and scene, at the safety margin) decide
which branches are usable, and among those the one nearest the previous configuration is chosen (so a scan moves
smoothly). The roll (joint 6) is the previous configuration's where it can be, else 0, else the first of a few
others that clears the scene.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twin.kinematics.magnet_ik import Branches, MagnetIK
from twin.model.collision import CollisionChecker, CollisionReport
from twin.model.twin import Twin

REASONS = ("out_of_reach", "joint_limits", "self_collision", "scene_collision", "no_convergence")
ROLLS = (0.0, np.pi / 2, -np.pi / 2, np.pi * 0.8, -np.pi * 0.8)


@dataclass
class IKResult:
    ok: bool
    q: np.ndarray
    reason: str | None  # one of REASONS when not ok
    position_error_m: float
    axis_error_rad: float
    iterations: int = 0
    seeds_tried: int = 0  # branches examined
    collision: CollisionReport | None = None
    detail: str = ""


@dataclass
class BranchStatus:
    """One branch of a target: joints (rad), usable or not, and why not (one of REASONS)."""

    q: np.ndarray
    free: bool
    reason: str | None
    collision: CollisionReport | None = None


@dataclass
class PoseCandidates:
    """Every branch of one target (q6 = 0) with which of ROLLS leave it free, and the
    failure to report when none does: what a grid computes in parallel before choosing in order."""

    q: np.ndarray  # (M, 6)
    free: np.ndarray  # (M, len(ROLLS)) bool
    failure: IKResult | None


class PoseIK:
    """Magnet-pose IK over a twin: every branch of the closed form, kept where it is inside the planning range and free
    in the collision check, the one nearest the previous configuration chosen.

    Parameters
    ----------
    twin : Twin
        The twin whose kinematics and scene are used.
    checker : CollisionChecker, optional
        Its collision checker (default: a new one).

    Attributes
    ----------
    analytic : MagnetIK
        The complete closed-form IK.
    reach_m : float
        Upper bound on the magnet centre's distance from the shoulder (m).

    Notes
    -----
    ``solve`` gives one target's best usable branch, ``branches`` every branch of many targets with its status,
    ``candidates`` and ``choose`` a grid computed in parallel (``choose(candidates(p, a), q_start)`` equals
    ``solve(p, a, q_start)`` when q_start's roll is one of ``ROLLS``).
    """

    def __init__(self, twin: Twin, checker: CollisionChecker | None = None):
        self.twin = twin
        self.checker = checker or CollisionChecker(twin.assembly)
        self.analytic = MagnetIK(twin.assembly)
        self._range = twin.planning_range
        # Upper bound on the magnet's reach: wrist reach + the rigid wrist-to-magnet distance.
        g = self.analytic.g
        self.reach_m = twin.robot.wrist_reach_m + float(np.hypot(g.axial + g.reach, g.offset)) + 1e-3
        self._moment_tool = twin.setup.tool.polarization_direction  # magnet frame = tool axes
        self._roll_sense = self._joint6_sense()
        self._roll_moves = self.checker.moved_by(5)  # what joint 6 turns: the wrist's last body and the tool

    def _joint6_sense(self) -> float:
        """+1 when joint 6 turns the magnet frame positively about its own x axis, -1 otherwise."""
        q = np.zeros(6)
        q1 = q.copy()
        q1[5] = 0.1
        R0, R1 = self.twin.kinematic_poses(np.stack([q, q1]))[3]
        return float(np.sign((R0.T @ R1)[2, 1]))

    def with_moment(self, Q, moments) -> np.ndarray:
        """Q (M, 6) with joint 6 turned so the magnet's moment points along ``moments`` (M, 3) or (3,), world unit
        vectors across the tool axis (a transverse magnet), wrapped into the planning range where a turn of
        2 pi brings it there (else left outside, so the branch reads as a joint-limit miss)."""
        Q = np.array(Q, float).reshape(-1, 6)
        rots = self.twin.kinematic_poses(Q)[3]
        v = np.einsum("nji,nj->ni", rots, np.broadcast_to(np.asarray(moments, float), (len(Q), 3)))
        p = self._moment_tool
        phi = np.arctan2(v[:, 2], v[:, 1]) - np.arctan2(p[2], p[1])
        q6 = (Q[:, 5] + self._roll_sense * phi + np.pi) % (2 * np.pi) - np.pi
        lo, hi = self._range[5]
        for shift in (2 * np.pi, -2 * np.pi):
            moved = q6 + shift
            q6 = np.where((q6 < lo) | (q6 > hi), np.where((moved >= lo) & (moved <= hi), moved, q6), q6)
        Q[:, 5] = q6
        return Q

    @classmethod
    def for_setup(cls, setup) -> "PoseIK":
        """A pose IK over a new twin of ``setup`` (what a worker process builds once)."""
        return cls(Twin(setup))

    def in_range(self, Q) -> np.ndarray:
        """Inside the planning range (the joint ranges less the margin), per configuration."""
        return self._in_range(Q)

    def _in_range(self, Q) -> np.ndarray:
        lo, hi = self._range.T
        return np.all((Q >= lo) & (Q <= hi), axis=-1)

    def _with_roll(self, q, q_start):
        """q with its roll: the previous one's when in range, else 0."""
        q = q.copy()
        roll = 0.0 if q_start is None else float(q_start[5])
        q[5] = roll if self._range[5, 0] <= roll <= self._range[5, 1] else 0.0
        return q

    def _classify(self, q, report: bool = True, fixed_roll: bool = False, in_range: bool | None = None) -> BranchStatus:
        """Free at one of a few rolls (the roll does not change an axial magnet's pose; a transverse magnet's
        roll is ``fixed_roll``), or why not (with the collision report of the first roll tried when ``report``).
        ``in_range``: whether q is inside the planning range, when the caller knows it already."""
        if not (self._in_range(q) if in_range is None else in_range):
            return BranchStatus(q, False, "joint_limits")
        first = None
        for trial in self._rolled(q, (q[5],) if fixed_roll else (q[5], *ROLLS)):
            free, fixed = self.checker.free_or_fixed(trial, self._roll_moves)
            if free:
                return BranchStatus(trial, True, None)
            first = trial if first is None else first
            if fixed:  # a collision joint 6 does not move: no other roll frees it
                break
        if not report:
            return BranchStatus(q, False, "collision")
        contacts = self.checker.check(first)
        reason = "self_collision" if all(c.self_collision for c in contacts.contacts) else "scene_collision"
        return BranchStatus(first, False, reason, contacts)

    def _rolled(self, q, rolls):
        """q at each of ``rolls`` inside joint 6's planning range, in order, each once (q's other joints are in
        range; q's own roll is usually 0, which ROLLS also holds)."""
        lo, hi = self._range[5]
        for roll in dict.fromkeys(float(r) for r in rolls):
            if lo <= roll <= hi:
                trial = q.copy()
                trial[5] = roll
                yield trial

    def _all_branches(self, target_pos, target_axis) -> tuple[np.ndarray, IKResult | None]:
        """Every branch (q6 = 0) of one target, or the out-of-reach result."""
        target_pos = np.asarray(target_pos, float)
        target_axis = np.asarray(target_axis, float) / np.linalg.norm(target_axis)
        reach = np.linalg.norm(target_pos - self.twin.shoulder_pos)
        if reach > self.reach_m:
            return np.zeros((0, 6)), IKResult(
                False, self.twin.robot.home_rad.copy(), "out_of_reach", np.inf, np.inf,
                detail=f"magnet centre {reach * 1e3:.0f} mm from the shoulder, reach {self.reach_m * 1e3:.0f} mm")
        Q = self.analytic.solve(target_pos, target_axis).q
        if len(Q) == 0:
            return Q, IKResult(False, self.twin.robot.home_rad.copy(), "out_of_reach", np.inf, np.inf,
                               detail="no joint solution reaches it")
        return Q, None

    def solve(self, target_pos, target_axis, q_start=None, moment=None) -> IKResult:
        """Joint configuration putting the magnet centre at ``target_pos`` with its x axis along ``target_axis``
        (world), and for a transverse magnet its moment along ``moment`` (world), inside the planning range and
        collision-free at the margin: the usable branch nearest ``q_start`` (or home)."""
        Q, failure = self._all_branches(target_pos, target_axis)
        if failure:
            return failure
        ref = np.asarray(q_start if q_start is not None else self.twin.robot.home_rad, float)
        Q = np.array([self._with_roll(q, q_start) for q in Q])
        if moment is not None:
            Q = self.with_moment(Q, moment)
        order = np.argsort(np.max(np.abs(_angle_diff(Q, ref)), axis=1))
        worst = None
        for k, i in enumerate(order, start=1):
            status = self._classify(Q[i], fixed_roll=moment is not None)
            if status.free:
                return IKResult(True, status.q, None, 0.0, 0.0, seeds_tried=k, collision=status.collision)
            worst = worst if worst is not None and worst.reason != "joint_limits" else status
        return self._failure(worst, len(order))

    def candidates(self, target_pos, target_axis) -> PoseCandidates:
        """Every branch of one target with its free rolls, independent of any previous pose."""
        Q, failure = self._all_branches(target_pos, target_axis)
        free = np.zeros((len(Q), len(ROLLS)), bool)
        lo, hi = self._range[5]
        for i, q in enumerate(Q):
            if not self._in_range(q):
                continue
            for j, roll in enumerate(ROLLS):
                if not lo <= roll <= hi:
                    continue
                trial = q.copy()
                trial[5] = roll
                free[i, j], fixed = self.checker.free_or_fixed(trial, self._roll_moves)
                if fixed:  # a collision joint 6 does not move: every roll collides
                    break
        if failure is None and not free.any():
            failure = self.solve(target_pos, target_axis)  # the same report a sequential solve gives from home
        return PoseCandidates(Q, free, failure)

    def choose(self, c: PoseCandidates, q_start=None) -> IKResult:
        """The usable branch of ``c`` nearest ``q_start`` (or home), at q_start's roll where it is free."""
        if c.failure is not None:
            return c.failure
        ref = np.asarray(q_start if q_start is not None else self.twin.robot.home_rad, float)
        Q = np.array([self._with_roll(q, q_start) for q in c.q])
        order = np.argsort(np.max(np.abs(_angle_diff(Q, ref)), axis=1))
        for k, i in enumerate(order, start=1):
            free_rolls = [ROLLS[j] for j in np.flatnonzero(c.free[i])]
            if not free_rolls:
                continue
            roll = Q[i, 5] if any(np.isclose(Q[i, 5], r) for r in free_rolls) else free_rolls[0]
            q = Q[i].copy()
            q[5] = roll
            return IKResult(True, q, None, 0.0, 0.0, seeds_tried=k)
        raise AssertionError("candidates with a free branch always choose one")  # pragma: no cover

    @staticmethod
    def _failure(status: BranchStatus, n: int) -> IKResult:
        detail = status.collision.summary() if status.collision else "every branch is outside the joint ranges"
        return IKResult(False, status.q, status.reason, 0.0, 0.0, seeds_tried=n, collision=status.collision,
                        detail=detail)

    def branches(self, centres, axes, q_start=None, reasons: bool = True, moments=None) -> list[list[BranchStatus]]:
        """Every branch of each target (centres, axes (N, 3), world; for a transverse magnet its moments (N, 3))
        with whether it is usable; a colliding one says which kind of collision when ``reasons`` (else just
        "collision", which is quicker)."""
        b: Branches = self.analytic.solve(centres, axes)
        out: list[list[BranchStatus]] = [[] for _ in range(b.n_targets)]
        Q = np.array(b.q, float).reshape(-1, 6)
        if len(Q):
            Q[:, 5] = self._with_roll(Q[0], q_start)[5]  # one roll for all: q_start's, or 0
        if moments is not None and len(Q):
            Q = self.with_moment(Q, np.asarray(moments, float).reshape(-1, 3)[b.target])
        inside = self._in_range(Q)  # all branches at once: one numpy call, not one per branch
        for t, q, ok in zip(b.target, Q, inside):
            out[t].append(self._classify(q, reasons, fixed_roll=moments is not None, in_range=bool(ok)))
        return out


def _angle_diff(Q, ref) -> np.ndarray:
    return (Q - ref + np.pi) % (2 * np.pi) - np.pi
