"""Geometric sanity of a scene: is a point (the sensor) inside one of its obstacles? Exact for MuJoCo's
primitive shapes and for convex mesh parts (each part collides as its convex hull, so its hull is the test)."""
from __future__ import annotations

import numpy as np

from twin.core.lazy import lazy_module

mujoco = lazy_module("mujoco")


def _inside_mesh(model, data, g, point, depth) -> bool:
    from scipy.spatial import ConvexHull

    m = model.geom_dataid[g]
    verts = model.mesh_vert[model.mesh_vertadr[m]:model.mesh_vertadr[m] + model.mesh_vertnum[m]]
    world = verts @ data.geom_xmat[g].reshape(3, 3).T + data.geom_xpos[g]
    hull = ConvexHull(world)
    # equations: normal . x + offset <= 0 inside; inside by more than depth on every face
    return bool(np.all(hull.equations[:, :3] @ point + hull.equations[:, 3] < -depth))


def _inside_primitive(model, data, g, point, depth) -> bool:
    local = data.geom_xmat[g].reshape(3, 3).T @ (point - data.geom_xpos[g])
    size, kind = model.geom_size[g], model.geom_type[g]
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        return bool(np.all(np.abs(local) < size - depth))
    if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        return bool(np.linalg.norm(local) < size[0] - depth)
    if kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
        return bool(np.hypot(local[0], local[1]) < size[0] - depth and abs(local[2]) < size[1] - depth)
    if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
        axial = np.clip(local[2], -size[1], size[1])
        return bool(np.linalg.norm(local - [0, 0, axial]) < size[0] - depth)
    return False


def geoms_containing(model, data, geoms, point, depth: float = 1e-3) -> list[str]:
    """Names of the geoms among ``geoms`` (after kinematics in ``data``) that hold ``point`` more than ``depth``
    inside."""
    point = np.asarray(point, float)
    out = []
    for g in geoms:
        if model.geom_rbound[g] > 0 and np.linalg.norm(data.geom_xpos[g] - point) > model.geom_rbound[g]:
            continue
        inside = (_inside_mesh if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH else _inside_primitive)(
            model, data, g, point, depth)
        if inside:
            out.append(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, int(g)) or f"geom {g}")
    return out


def deepest_overlap(model, data, geoms_a, geoms_b, tolerance_m: float = 2e-3) -> tuple[float, str, str] | None:
    """The deepest interpenetration between any geom of ``geoms_a`` and any of ``geoms_b`` (both fixed in the
    world), as (depth m, name a, name b), when deeper than ``tolerance_m``; else None. The robot's base seats
    0.5 mm into the table by its URDF's own numbers, hence the tolerance."""
    fromto = np.zeros(6)
    worst = None
    for a in geoms_a:
        for b in geoms_b:
            distance = mujoco.mj_geomDistance(model, data, a, b, tolerance_m, fromto)
            if distance < -tolerance_m and (worst is None or -distance > worst[0]):
                worst = (-distance, model.geom(a).name, model.geom(b).name)
    return worst
