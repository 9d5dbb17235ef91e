"""The twin's shapes and poses as JSON for the page's three.js view.

Frame: the world frame of the twin (the table, z up, metres); the page sets its camera's up to +z. Each shape is a
MuJoCo geom in its body's frame (``pos``, ``quat`` as w, x, y, z; MuJoCo's sizes: half extents for a box, radius and
half length along local z for a cylinder or capsule, the radius of a sphere; a mesh's vertices and triangles in the
geom's frame). Bodies that the arm moves get a pose per state message (``body_poses``); the others are placed once.
"""
from __future__ import annotations

import numpy as np

from twin.core.lazy import lazy_module

mujoco = lazy_module("mujoco")

VISIBLE_GROUPS = 3  # geoms in groups 0..3 are drawn (as in the rerun recordings); higher ones are helpers
MIN_ALPHA = 0.05  # geoms more transparent than this are markers, not parts


def _kind(geom_type: int) -> str | None:
    g = mujoco.mjtGeom
    return {int(g.mjGEOM_BOX): "box", int(g.mjGEOM_CYLINDER): "cylinder", int(g.mjGEOM_CAPSULE): "capsule",
            int(g.mjGEOM_SPHERE): "sphere", int(g.mjGEOM_MESH): "mesh"}.get(int(geom_type))


def moving_bodies(model) -> list[int]:
    """The bodies whose pose depends on the joints (the arm and its tool), in model order."""
    moving, parents = [], model.body_parentid
    for b in range(1, model.nbody):
        a, depth = b, 0
        while a != 0 and model.body_dofnum[a] == 0 and depth < model.nbody:
            a, depth = parents[a], depth + 1
        if a != 0:
            moving.append(b)
    return moving


def scene_description(twin) -> dict:
    """The static part: every drawn shape, which body carries it (an index into ``moving`` or -1 for a fixed
    body, whose world pose is then in the shape), the sensor's pose and the frames' rotations."""
    m = twin.model
    data = mujoco.MjData(m)
    mujoco.mj_kinematics(m, data)
    moving = moving_bodies(m)
    slot = {b: k for k, b in enumerate(moving)}
    shapes = []
    for g in range(m.ngeom):
        kind = _kind(m.geom_type[g])
        if kind is None or m.geom_group[g] > VISIBLE_GROUPS or m.geom_rgba[g, 3] < MIN_ALPHA:
            continue
        body = int(m.geom_bodyid[g])
        shape = {"name": m.geom(g).name or f"geom_{g}", "kind": kind, "rgba": np.round(m.geom_rgba[g], 3).tolist(),
                 "size": np.round(m.geom_size[g], 6).tolist(), "body": slot.get(body, -1)}
        if body in slot:
            shape["pos"], shape["quat"] = np.round(m.geom_pos[g], 6).tolist(), np.round(m.geom_quat[g], 6).tolist()
        else:  # fixed: placed in the world once
            quat = np.empty(4)
            mujoco.mju_mat2Quat(quat, data.geom_xmat[g])
            shape["pos"], shape["quat"] = np.round(data.geom_xpos[g], 6).tolist(), np.round(quat, 6).tolist()
        if kind == "mesh":
            shape.update(_mesh(m, int(m.geom_dataid[g])))
        shapes.append(shape)
    return {"shapes": shapes, "moving": [m.body(b).name for b in moving],
            "sensor_pos_m": np.round(twin.sensor_pos, 6).tolist(),
            "sensor_rot": np.round(twin.sensor_rot, 9).tolist()}


def _mesh(m, mesh_id: int) -> dict:
    v0, nv = m.mesh_vertadr[mesh_id], m.mesh_vertnum[mesh_id]
    f0, nf = m.mesh_faceadr[mesh_id], m.mesh_facenum[mesh_id]
    return {"vertices": np.round(m.mesh_vert[v0:v0 + nv], 5).ravel().tolist(),
            "faces": m.mesh_face[f0:f0 + nf].ravel().astype(int).tolist()}


class BodyPoses:
    """The moving bodies' world poses for a configuration, on a private MjData (thread-safe beside the twin's
    own users as long as one thread calls it)."""

    def __init__(self, twin):
        self.twin, self.model, self.qpos = twin, twin.model, twin.assembly.joint_qpos
        self.data = mujoco.MjData(self.model)
        self.bodies = moving_bodies(self.model)
        self.magnet_site = twin.assembly.magnet_site

    def __call__(self, q) -> tuple[list[list[float]], list[float]]:
        """[x, y, z, qw, qx, qy, qz] (m) per moving body, and the magnet's centre (m), at joints ``q`` (rad, as
        the encoders read them): where the links stand, sagged under the tool when the twin knows the arm's
        compliance."""
        self.data.qpos[self.qpos] = self.twin.actual(np.asarray(q, float))
        mujoco.mj_kinematics(self.model, self.data)
        poses = np.hstack([self.data.xpos[self.bodies], self.data.xquat[self.bodies]])
        return np.round(poses, 6).tolist(), np.round(self.data.site_xpos[self.magnet_site], 6).tolist()
