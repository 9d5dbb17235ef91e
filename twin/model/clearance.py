"""How far the arm and tool are from the scene, fast: one ``mj_collision`` on a copy of the model whose robot
geoms carry a detection gap of ``cap_m`` (instead of the safety margin), so every robot-scene pair closer than
the cap is reported with its signed distance. Much cheaper than a distance query per geom pair; beyond the cap
the answer is the cap."""
from __future__ import annotations

import numpy as np

from twin.core.lazy import lazy_module
from twin.model.assembly import build_model

mujoco = lazy_module("mujoco")

DEFAULT_CAP_M = 0.03


class Clearance:
    def __init__(self, assembly, cap_m: float = DEFAULT_CAP_M):
        self.cap_m = cap_m
        a = build_model(assembly.setup)  # its own model: the gaps differ from the collision check's
        self.model, self.assembly = a.model, a
        self.model.geom_gap[a.robot_geoms] = cap_m
        self.data = mujoco.MjData(self.model)
        self._robot = np.zeros(self.model.ngeom, bool)
        self._robot[a.robot_geoms] = True
        moving = [g for g in a.robot_geoms if self.model.body_dofnum[self.model.geom_bodyid[g]] > 0
                  or self.model.geom_bodyid[g] == self.model.body("tool/magnet_tool").id]
        self._moving = np.zeros(self.model.ngeom, bool)
        self._moving[moving] = True

    def __call__(self, q) -> float:
        """Smallest signed distance (m) between the moving robot or tool geoms and the scene, at most cap_m."""
        d, m = self.data, self.model
        d.qpos[self.assembly.joint_qpos] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        if d.ncon == 0:
            return self.cap_m
        con = d.contact  # the contacts' fields as arrays: one pass in numpy, not one per contact in Python
        g1, g2 = con.geom1, con.geom2
        pairs = (self._robot[g1] != self._robot[g2]) & (self._moving[g1] | self._moving[g2])
        return min(self.cap_m, float(con.dist[pairs].min())) if pairs.any() else self.cap_m
