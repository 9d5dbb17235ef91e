"""``align``: put a target field on the sensor.

The target (5 mT by default, sensor frame) is drawn per episode from the directions of the sensor's free octant
that the twin's design can make (``twin.design``: a free pose exists), so every episode is solvable; or given.
"""
from __future__ import annotations

import collections
import warnings

import numpy as np
from dm_env import specs

from twin.core.errors import ConfigError
from twin.design.base import similarity

with warnings.catch_warnings():  # dm_control's suite imports a renderer and warns without a display
    warnings.simplefilter("ignore")
    from dm_control.suite import base

FIELD_T = 5e-3
MAX_FIELD_T = 1.6  # above any permanent magnet's remanence: a typo, not a target


def _field(target_T) -> np.ndarray:
    """A target field: three finite numbers in tesla, not all zero."""
    try:
        B = np.asarray(target_T, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ConfigError(f"target_T is three numbers in tesla, got {target_T!r:.80}") from None
    if B.shape != (3,) or not np.all(np.isfinite(B)) or not 0 < np.linalg.norm(B) < MAX_FIELD_T:
        raise ConfigError(f"target_T is three finite numbers in tesla with 0 < |B| < {MAX_FIELD_T:g} T, got "
                          f"{B.tolist()!r:.80}")
    return B


class Align(base.Task):
    def __init__(self, target_T=None, field_T: float = FIELD_T, random=None):
        super().__init__(random=random)
        self.fixed_target = None if target_T is None else _field(target_T)
        if isinstance(field_T, bool) or not isinstance(field_T, (int, float)) or not 0 < field_T < MAX_FIELD_T:
            raise ConfigError(f"field_T is the target's |B| in tesla, 0 < field_T < {MAX_FIELD_T:g}, got {field_T!r}")
        self.field_T = float(field_T)
        self.target = np.zeros(3)

    def action_spec(self, physics):
        return specs.BoundedArray((6,), float, physics.lower, physics.upper, name="joint_targets_rad")

    def before_step(self, action, physics) -> None:
        """Joint targets, checked: six finite numbers (a NaN or an infinity would make MuJoCo's state
        unstable), clipped to the joint ranges as the action spec bounds them."""
        try:
            a = np.asarray(action, dtype=float)
        except (TypeError, ValueError):
            raise ConfigError(f"an action is 6 joint targets in rad, got {action!r:.80}") from None
        if a.shape != (6,) or not np.all(np.isfinite(a)):
            raise ConfigError(f"an action is 6 finite joint targets in rad, got {np.asarray(action).tolist()!r:.80}")
        super().before_step(np.clip(a, physics.lower, physics.upper), physics)

    def initialize_episode(self, physics) -> None:
        self._check_reachable(physics)
        self.target = self.fixed_target if self.fixed_target is not None else self.draw_target(physics)
        super().initialize_episode(physics)

    def _check_reachable(self, physics) -> None:
        """ConfigError when the episode's |B| is beyond what this magnet makes at the sensor (an episode nobody
        could solve teaches nothing)."""
        from twin.design import FieldDesigner

        lo, hi = FieldDesigner(physics.twin).limits.field_range_T(physics.twin.field)
        magnitude = float(np.linalg.norm(self.fixed_target)) if self.fixed_target is not None else self.field_T
        if not lo <= magnitude <= hi:
            raise ConfigError(f"a target of {magnitude * 1e3:.4g} mT is beyond what this magnet makes at the sensor "
                              f"({lo * 1e3:.3g}-{hi * 1e3:.3g} mT)")

    def draw_target(self, physics) -> np.ndarray:
        """A random field of the octant (alpha_y, alpha_z in [0, 90] deg) that a free pose makes."""
        from twin.design import FieldDesigner
        from twin.field.targets import direction

        designer = FieldDesigner(physics.twin)
        for _ in range(20):
            B = self.field_T * direction(*self.random.uniform(0, np.pi / 2, 2))
            if designer.design("auto", B).within_tolerance:
                return B
        return B

    def target_at(self, physics) -> np.ndarray:
        return self.target

    def get_observation(self, physics) -> collections.OrderedDict:
        return collections.OrderedDict(qpos=physics.qpos(), qvel=physics.qvel(), B_sensor_T=physics.B_sensor(),
                                       B_target_T=np.array(self.target_at(physics)))

    def observation_spec(self, physics) -> collections.OrderedDict:
        return collections.OrderedDict((k, specs.Array((n,), float, name=k)) for k, n in
                                       (("qpos", 6), ("qvel", 6), ("B_sensor_T", 3), ("B_target_T", 3)))

    def get_reward(self, physics) -> float:
        """The similarity S in [0, 1], nothing else."""
        return similarity(physics.B_sensor(), self.target_at(physics))

    def get_termination(self, physics):
        """0.0 (terminal, discount 0) on a collision at the margin."""
        return 0.0 if physics.collides() else None
