"""``track``: follow a target field that turns slowly about a fixed axis, as a tumbling nanodiamond's NV axis.

B_target(t) = R(axis, omega t) B_0, with B_0 drawn as in ``align`` and omega ``rate_deg_s`` (default 2 deg/s).
"""
from __future__ import annotations

import numpy as np

from magtwin.env.align import Align
from twin.core.errors import ConfigError


class Track(Align):
    def __init__(self, rate_deg_s: float = 2.0, **kwargs):
        super().__init__(**kwargs)
        if isinstance(rate_deg_s, bool) or not isinstance(rate_deg_s, (int, float)) or not 0 <= rate_deg_s <= 90:
            raise ConfigError(f"rate_deg_s is the target's turn rate, 0..90 deg/s, got {rate_deg_s!r}")
        self.rate = np.radians(rate_deg_s)
        self.axis = np.array([0.0, 0.0, 1.0])

    def initialize_episode(self, physics) -> None:
        super().initialize_episode(physics)
        a = self.random.normal(size=3)
        self.axis = a / np.linalg.norm(a)

    def target_at(self, physics) -> np.ndarray:
        from scipy.spatial.transform import Rotation

        return Rotation.from_rotvec(self.axis * self.rate * physics.time()).apply(self.target)
