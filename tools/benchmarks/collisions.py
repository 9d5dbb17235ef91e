"""Collision checks per second against bare MuJoCo."""
from __future__ import annotations

import numpy as np

from benchmarks.timing import side_by_side


def collision_rate(n: int = 10_000, repeats: int = 5, scene: str = "free") -> dict:
    """Configurations per second through the twin's collision check vs a bare mj_kinematics + mj_collision
    loop on the same model and configurations."""
    import mujoco

    from twin import CollisionChecker, Setup, Twin

    twin = Twin(Setup(scene=scene))
    checker = CollisionChecker(twin.assembly)
    model, data = twin.model, mujoco.MjData(twin.model)
    Q = np.random.default_rng(0).uniform(*twin.joint_range.T, size=(n, 6))
    adr = twin.assembly.joint_qpos

    def bare_fn():
        free = 0
        for q in Q:
            data.qpos[adr] = q
            mujoco.mj_kinematics(model, data)
            mujoco.mj_collision(model, data)
            free += data.ncon == 0
        return free

    out = side_by_side(n, lambda: checker.free_mask(Q), bare_fn, repeats)
    out["free_fraction"] = float(checker.free_mask(Q).mean())
    out["scene"] = scene
    out["ngeom"] = int(model.ngeom)
    return out


def collision_rate_confocal() -> dict:
    return collision_rate(scene="confocal")
