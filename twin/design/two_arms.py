"""Designs for two arms: both magnets' poses for a target field at the sensor, with the field uniform over the
sample or a chosen gradient across it (docs/two_arms.md section 3).

The search (SI, world frame unless a name says sensor):

1. Split the magnets' own field B' = B - B_background between the arms, B_a = alpha B', B_b = (1 - alpha) B'.
   For ``uniform`` alpha = 1/2; for ``gradient`` alpha is the root of d|B|/ds = G in the dipole model.
2. For directions u around the sensor, arm a's magnet goes where ``twin.field.placements`` puts it to make
   B_a from direction u, arm b's to make B_b from -u. For two equal, centrally symmetric magnets and alpha = 1/2
   this is the point mirror of one magnet through the sensor with the same orientation: the field is then
   B(x) = B_1(x) + B_1(-x), whose gradient at the centre vanishes exactly (odd terms cancel).
3. Directions are ranked by the objective in the exact model (the spread over the sample, or the gradient's
   error); each arm's IK branches of the best are tried, and a pair of free branches that keeps the arms apart
   by the margin is a candidate.
4. Arm a is polished by the field task to make the total exact (B - B_b(q_b)); the candidate must then be free,
   within the design tolerance, and within both arms' payloads against the force between the magnets.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from twin.bench.magnet import MU0
from twin.core.errors import ConfigError
from twin.core.rotations import fibonacci_sphere, frames_with_x
from twin.design.base import AMPLITUDE_TOL_T, ANGLE_TOL_RAD, FieldMatch, similarity
from twin.field.forces import G_M_S2
from twin.field.gradient import dipole_gradient
from twin.field.placements import RESIDUAL_TOL_T, dipole_placements, field_placements
from twin.field.quality import MagnetPoses, sample_spread, sensor_field, sensor_gradient
from twin.model.arms import ARMS_HEADROOM_M

OBJECTIVES = ("default", "uniform", "gradient")
DIRECTIONS = 400  # placement directions around the sensor
MAX_PAIRS = 400  # pairs of placements tried in all for one share
FORCE_PREFILTER = 3.0  # pairs whose dipole pull bound exceeds this many payload reserves are not tried
KEEP = 4  # candidates polished and compared
GRADIENT_TOL = 0.10  # a gradient design is met within 10 % of the gradient asked
DEFAULT_SAMPLE_M = 1e-3


@dataclass(frozen=True)
class GradientGoal:
    """d|B|/ds = ``T_per_m`` along the unit ``direction_sensor`` (sensor frame)."""

    T_per_m: float
    direction_sensor: np.ndarray

    def __post_init__(self) -> None:
        d = np.asarray(self.direction_sensor, float)
        if not (math.isfinite(self.T_per_m) and d.shape == (3,) and np.all(np.isfinite(d)) and np.linalg.norm(d) > 0):
            raise ConfigError(f"a gradient goal needs a finite gradient and a direction of 3 finite components, not "
                              f"all zero (--gradient-direction X Y Z, sensor frame); got {self.T_per_m:g} mT/mm along "
                              f"{np.asarray(self.direction_sensor, float).ravel().tolist()}")
        object.__setattr__(self, "direction_sensor", d / np.linalg.norm(d))


def along(B_sensor: np.ndarray, G_sensor: np.ndarray, s: np.ndarray) -> np.ndarray:
    """d|B|/ds = B^ . (G s) for fields (N, 3) and gradients (N, 3, 3), sensor frame (T/m)."""
    b = B_sensor / np.linalg.norm(B_sensor, axis=-1, keepdims=True)
    return np.einsum("ni,nij,j->n", b, G_sensor, s)


@dataclass(frozen=True)
class ArmPlacements:
    """One arm's free placements for its share of the field: magnet centres and tool axes (P, 3), world; each
    one's free branches; the gradient each makes at the sensor (P, 3, 3), sensor frame (T/m)."""

    positions: np.ndarray
    axes: np.ndarray
    free: list
    gradients: np.ndarray


@dataclass
class TwoArmDesign(FieldMatch):
    """A design for two arms: both configurations, the field they make, its spread, and why not when not ok."""

    ok: bool
    q: list[np.ndarray] | None
    B_target: np.ndarray  # sensor frame, T
    B_achieved: np.ndarray  # sensor frame, T
    spread_T: float = math.nan
    gradient_along_T_per_m: float = math.nan
    clearance_m: float = math.nan  # the smaller of the two arms' clearances from the scene (capped at 3 cm)
    loads: list = field(default_factory=list)
    reason: str | None = None
    method: str = "two-arm"

    @property
    def similarity(self) -> float:
        return similarity(self.B_achieved, self.B_target) if self.ok else 0.0

    @property
    def within_tolerance(self) -> bool:
        return self.ok and self.angle_error_rad <= ANGLE_TOL_RAD and self.amplitude_error_T <= AMPLITUDE_TOL_T


class TwoArmDesigner:
    """Designs for the first two arms of an ``Arms`` bench (``twin.model.arms``), under an objective.

    Parameters
    ----------
    arms : Arms
        The bench (two arms or more: the first two move, the others stay where ``parked`` puts them).
    sample_size_m : float
        The sample's edge (the spread is over a cube of it on the sensor).
    """

    def __init__(self, arms, sample_size_m: float = DEFAULT_SAMPLE_M):
        from twin.design.designer import FieldDesigner

        if len(arms) != 2:
            raise ConfigError(f"a two-arm design needs a setup of two arms, got {len(arms)} ({', '.join(arms.names)})")
        self.arms = arms
        self.designers = [FieldDesigner(t) for t in arms.twins]
        self.sample_size_m = sample_size_m
        half = fibonacci_sphere(DIRECTIONS // 2)
        self.directions = np.concatenate([half, -half])  # centrally symmetric: every mirrored pair is there
        self.sensor_pos, self.sensor_rot = arms.sensor_pos, arms.sensor_rot
        self.background_T = arms.twins[0].field.background_T

    # --- the split -----------------------------------------------------------------------------------------
    def split(self, B_sensor_T, goal: GradientGoal | None) -> np.ndarray:
        """The shares alpha of arm a to try (``uniform``: 1/2; ``gradient``: the dipole model's roots of the
        goal over the directions, a few representative ones)."""
        if goal is None:
            return np.array([0.5])
        alphas = np.linspace(-8.0, 9.0, 171)  # B_a from -8 B' to 9 B': the tools' field ranges bound it
        errors = np.array([self._dipole_along(B_sensor_T, a, goal.direction_sensor) - goal.T_per_m for a in alphas])  # (alpha, direction)
        roots = []
        for k in range(errors.shape[1]):
            sign = np.flatnonzero(np.diff(np.sign(errors[:, k])) != 0)
            roots += [alphas[i] - errors[i, k] * (alphas[i + 1] - alphas[i]) / (errors[i + 1, k] - errors[i, k])
                      for i in sign]
        if not roots:
            raise ConfigError(f"no split of the field between the arms gives d|B|/ds = {goal.T_per_m:g} mT/mm "
                              f"(dipole model): ask a smaller gradient or a larger field")
        return np.unique(np.round(np.quantile(roots, [0.25, 0.5, 0.75]), 3))

    def _dipole_along(self, B_sensor_T, alpha: float, s) -> np.ndarray:
        """The dipole model's d|B|/ds (T/m, per direction) of the mirrored pair at share alpha, along s (sensor
        frame)."""
        own = self.sensor_rot @ np.asarray(B_sensor_T, float) - self.background_T
        G = np.zeros((len(self.directions), 3, 3))
        for share, sign, twin in ((alpha, 1.0, self.arms.twins[0]), (1 - alpha, -1.0, self.arms.twins[1])):
            moment = float(np.linalg.norm(twin.field.sources.moment_vector))
            if abs(share) < 1e-9:
                continue
            d, m_hat = dipole_placements(share * own, sign * self.directions, moment)
            pos = self.sensor_pos + sign * d[:, None] * self.directions
            G += dipole_gradient(moment * m_hat, np.broadcast_to(self.sensor_pos, pos.shape), pos)
        Gs = np.einsum("ki,nkl,lj->nij", self.sensor_rot, G, self.sensor_rot)
        return along(np.broadcast_to(B_sensor_T, (len(G), 3)), Gs, s)

    # --- each arm's free placements, and pairs of them ----------------------------------------------------
    def free_placements(self, arm: int, own_T) -> "ArmPlacements | None":
        """Arm ``arm``'s placements making its share ``own_T`` (its magnet's own field at the sensor, world, T)
        from every direction, kept where the arm has a free branch: their branches, fields and gradients."""
        d = self.designers[arm]
        twin = d.twin
        lo, hi = d.limits.field_range_T(twin.field)
        if not lo <= np.linalg.norm(own_T) <= hi:
            return None
        p = field_placements(twin.field, self.sensor_pos, own_T + twin.field.background_T, self.directions)
        if len(p) != len(self.directions):
            raise ConfigError("two-arm designs take axial magnets for now (a transverse tool has several axes per "
                              "direction)")
        ok = (p.residual_T < RESIDUAL_TOL_T) & (np.linalg.norm(p.positions - twin.shoulder_pos, axis=1) <= d.ik.reach_m) \
            & (np.linalg.norm(p.positions - self.sensor_pos, axis=1) >= d.limits.min_m)
        p = p.subset(ok)
        rows = d.ik.branches(p.positions, p.axes, reasons=False) if len(p) else []
        free = [[b.q for b in row if b.free] for row in rows]
        keep = np.array([bool(f) for f in free], bool)
        if not keep.any():
            return None
        p = p.subset(keep)
        poses = MagnetPoses.of([twin.field], [p.positions], [frames_with_x(p.axes)])
        G = sensor_gradient(poses, self.sensor_pos, self.sensor_rot)
        return ArmPlacements(p.positions, p.axes, [f for f, k in zip(free, keep) if k], G)

    def ranked_pairs(self, a: "ArmPlacements", b: "ArmPlacements", B_sensor_T, goal) -> np.ndarray:
        """Pairs (i, j) of arm a's and arm b's placements, best first by the linear field across the sample: the
        norm of the summed gradient (uniform) or the error of its d|B|/ds (gradient), (P, 2)."""
        G = a.gradients[:, None] + b.gradients[None, :]  # (i, j, 3, 3), sensor frame
        if goal is None:
            key = np.linalg.norm(G, axis=(2, 3))
        else:
            bhat = np.asarray(B_sensor_T, float) / np.linalg.norm(B_sensor_T)
            key = np.abs(np.einsum("i,abij,j->ab", bhat, G, goal.direction_sensor) - goal.T_per_m)
        # pulls far beyond what an arm holds are not tried (the exact check of the loads decides the rest)
        key[self.dipole_force_bound(a, b) > FORCE_PREFILTER * self.force_reserve_N] = np.inf
        order = np.argsort(key, axis=None, kind="stable")[:MAX_PAIRS]
        order = order[np.isfinite(key.ravel()[order])]
        return np.stack(np.unravel_index(order, key.shape), axis=1)

    @property
    def force_reserve_N(self) -> float:
        """The smaller arm's payload reserve as a force (``twin.field.forces``), N."""
        return min(max(t.robot.payload_kg - t.setup.tool.mass_kg, 0.0) * G_M_S2 for t in self.arms.twins)

    def dipole_force_bound(self, a: "ArmPlacements", b: "ArmPlacements") -> np.ndarray:
        """The largest force (N) two dipoles at each pair's (i, j) distance make over their orientations, the
        coaxial pull 6 mu0 m_a m_b / (4 pi d^4)."""
        m = [float(np.linalg.norm(t.field.sources.moment_vector)) for t in self.arms.twins]
        d = np.maximum(np.linalg.norm(a.positions[:, None] - b.positions[None, :], axis=2), 1e-6)
        return 6 * MU0 * m[0] * m[1] / (4 * np.pi * d**4)

    def pairs(self, a: "ArmPlacements", b: "ArmPlacements", ranked) -> list[tuple[np.ndarray, np.ndarray]]:
        """For ranked pairs of placements, the first pair of free branches of each that keeps the arms apart,
        until KEEP: a list of (q_a, q_b)."""
        found = []
        for i, j in ranked:
            pair = next(((qa, qb) for qa in a.free[i] for qb in b.free[j]
                         if self.arms.between.clear([qa, qb], ARMS_HEADROOM_M)), None)
            if pair is not None:
                found.append(pair)
                if len(found) >= KEEP:
                    break
        return found

    def polish(self, B_sensor_T, qa, qb) -> TwoArmDesign | None:
        """Arm a's configuration made exact against arm b's field (the field task), checked whole: free,
        apart, within tolerance; None when it fails."""
        a, b = self.designers
        B_b_own = b.twin.state(qb).B_world - self.background_T
        qa2 = a.polisher.polish(qa, self.sensor_rot @ np.asarray(B_sensor_T, float) - B_b_own)
        if qa2 is None or not a.checker.is_free(qa2) or not self.arms.between.clear([qa2, qb], ARMS_HEADROOM_M):
            return None
        poses = self.arms.magnet_poses([qa2[None], qb[None]])
        B = sensor_field(poses, self.sensor_pos, self.sensor_rot)[0]
        design = TwoArmDesign(True, [qa2, qb], np.asarray(B_sensor_T, float), B)
        return design if design.within_tolerance else None

    def design(self, B_sensor_T, goal: GradientGoal | None = None) -> TwoArmDesign:
        """The best two-arm design for ``B_sensor_T`` (sensor frame, T): the least spread over the sample
        (``goal`` None: uniform), or the gradient ``goal`` met best; a failed design says why."""
        B = self.designers[0].validate_target(np.asarray(B_sensor_T, float) / 2) * 2
        found, reasons = [], []
        own = self.sensor_rot @ B - self.background_T
        for alpha in self.split(B, goal):
            a, b = self.free_placements(0, alpha * own), self.free_placements(1, (1 - alpha) * own)
            if a is None or b is None:
                reasons.append(f"share {alpha:g}: {'arm ' + self.arms.names[0] if a is None else 'arm ' + self.arms.names[1]}"
                               f" has no free pose making its part of the field")
                continue
            ranked = self.ranked_pairs(a, b, B, goal)
            pairs = self.pairs(a, b, ranked)
            if not len(ranked):
                weakest = float(self.dipole_force_bound(a, b).min())
                reasons.append(f"share {alpha:g}: the magnets' pull exceeds a payload: even the farthest pair pulls up "
                               f"to {weakest:.3f} N, above {FORCE_PREFILTER:g} x the {self.force_reserve_N:.3f} N an "
                               f"arm has left beside its tool")
            elif not pairs:
                reasons.append(f"share {alpha:g}: {len(a.free)} x {len(b.free)} free placements, no pair keeps the "
                               f"arms {self.arms.setup.margin_m * 1e3:g} mm apart")
            found += [d for d in (self.polish(B, qa, qb) for qa, qb in pairs) if d is not None]
        return self._best(B, found, goal, reasons)

    def _best(self, B, found, goal, reasons) -> TwoArmDesign:
        if not found:
            return TwoArmDesign(False, None, B, np.full(3, np.nan), reason="; ".join(reasons) or "no design converged")
        for d in found:
            poses = self.arms.magnet_poses([q[None] for q in d.q])
            d.spread_T = float(sample_spread(poses, self.sensor_pos, self.sensor_rot, self.sample_size_m).spread_T[0])
            d.clearance_m = min(des.clearance(q) for des, q in zip(self.designers, d.q))
            if goal is not None:
                G = sensor_gradient(poses, self.sensor_pos, self.sensor_rot)
                d.gradient_along_T_per_m = float(along(d.B_achieved[None], G, goal.direction_sensor)[0])
        key = (lambda d: d.spread_T) if goal is None else (lambda d: abs(d.gradient_along_T_per_m - goal.T_per_m))
        for d in sorted(found, key=key):
            d.loads = self.arms.loads(d.q)
            if all(load.ok for load in d.loads):
                return d
        worst = sorted(found, key=key)[0]
        return TwoArmDesign(False, None, B, np.full(3, np.nan), loads=worst.loads,
                            reason="the magnets' pull exceeds a payload: " + "; ".join(x.text() for x in worst.loads))
