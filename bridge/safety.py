"""The safety gate: nothing reaches the arm that the twin has not validated.

A motion (from the arm's current joints through a list of via-points) passes only if
* every value is a finite number and there are six joints;
* every via-point is inside the joint ranges shrunk by ``joint_margin_rad``;
* no joint moves more than ``max_step_rad`` (0.3 rad) between consecutive via-points: each via-point is one
  command, which the arm interpolates its own way, so commands stay short (plans step <= 0.25 rad);
* the polyline, interpolated at <= 0.01 rad per joint, is collision-free at the safety margin;
* the commanded speed fraction is within the velocity cap.
Each refusal names its reason. The gate counts what it refused.
"""
from __future__ import annotations

import numpy as np

from twin.collision import CollisionChecker
from twin.errors import MagtwinError
from twin.planning import MAX_STEP_RAD, densify


class UnsafeMotion(MagtwinError):
    """The safety gate refused a motion; nothing was sent."""


class SafetyGate:
    def __init__(self, twin, checker: CollisionChecker | None = None, joint_margin_rad: float = 0.01,
                 max_step_rad: float = 0.3, speed_cap: float = 0.5):
        self.twin = twin
        self.checker = checker or CollisionChecker(twin.assembly)
        self.lo, self.hi = (twin.joint_range + [[joint_margin_rad, -joint_margin_rad]]).T
        self.joint_margin_rad = joint_margin_rad
        self.max_step_rad = max_step_rad
        self.speed_cap = speed_cap
        self.refused = 0

    def _refuse(self, reason: str):
        self.refused += 1
        raise UnsafeMotion(reason)

    def check(self, q_from, via, speed: float = 0.3) -> np.ndarray:
        """The validated via-points (M, 6), or UnsafeMotion."""
        try:
            via = np.atleast_2d(np.asarray(via, float))
            start = np.asarray(q_from, float).reshape(1, -1)
        except (TypeError, ValueError) as err:
            self._refuse(f"motion is not a list of joint vectors: {err}")
        if via.ndim != 2 or via.shape[1] != 6 or start.shape[1] != 6:
            self._refuse(f"motion needs 6 joints per via-point, got {via.shape[-1]}")
        path = np.vstack([start, via])
        if not np.all(np.isfinite(path)):
            self._refuse("motion contains NaN or infinite joint values")
        if not (np.isfinite(speed) and 0 < speed <= self.speed_cap):
            self._refuse(f"speed {speed:g} of the maximum is outside (0, {self.speed_cap:g}] (the velocity cap)")
        out = (path[1:] < self.lo) | (path[1:] > self.hi)
        if out.any():
            k, j = np.argwhere(out)[0]
            self._refuse(f"via-point {k}: joint_{j + 1} = {np.degrees(path[k + 1, j]):.2f} deg is outside "
                         f"[{np.degrees(self.lo[j]):.2f}, {np.degrees(self.hi[j]):.2f}] deg (range minus margin)")
        steps = np.abs(np.diff(path, axis=0))
        if steps.max() > self.max_step_rad:
            k, j = np.unravel_index(np.argmax(steps), steps.shape)
            self._refuse(f"segment {k}: joint_{j + 1} would move {np.degrees(steps[k, j]):.1f} deg in one step "
                         f"(at most {np.degrees(self.max_step_rad):.1f} deg)")
        dense = densify(path, MAX_STEP_RAD)
        for q in dense:
            if not self.checker.is_free(q):
                self._refuse(f"path collides at {np.degrees(q).round(1).tolist()} deg: {self.checker.check(q).summary()}")
        return path[1:]
