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


def _robot_exclusions() -> set[frozenset]:
    """The body pairs whose contacts the Ned2's own MJCF excludes, and the world / base_link weld of every scene."""
    import xml.etree.ElementTree as ET

    from twin.core.assets import asset

    root = ET.parse(asset("mjcf", "ned2.xml")).getroot()
    pairs = {frozenset((e.get("body1"), e.get("body2"))) for e in root.iter("exclude")}
    return pairs | {frozenset(("world", "base_link"))}


def check_collision_model(model, robot_geoms, where) -> None:
    """``AssetError`` in one line when a scene turns off any part of what every plan's safety rests on: contact
    detection disabled or overridden (``<option>``), a contact exclusion or explicit pair that involves the arm
    or the tool beyond the Ned2's own, a robot geom that collides with nothing, or a scene geom whose margin or
    gap is negative (it would shrink the safety margin, which MuJoCo sums per pair). Scene geoms that collide
    with nothing (visual-only) are allowed: they are not obstacles, and ``visual_only_geoms`` names them."""
    from twin.core.errors import AssetError

    def name(kind, i):
        return mujoco.mj_id2name(model, kind, int(i)) or f"#{i}"

    if model.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_CONTACT):
        raise AssetError(f"scene {where} disables contacts (<option><flag contact=\"disable\"/>): magtwin cannot "
                         f"check collisions in it")
    if model.opt.enableflags & int(mujoco.mjtEnableBit.mjENBL_OVERRIDE):
        raise AssetError(f"scene {where} overrides contact margins (<flag override=\"enable\"/>): the safety "
                         f"margin would not hold; remove the override")
    robot = np.zeros(model.ngeom, bool)
    robot[np.asarray(robot_geoms, int)] = True
    arm_bodies = set(model.geom_bodyid[robot].tolist())
    allowed = _robot_exclusions()
    for signature in model.exclude_signature:
        b1, b2 = int(signature) >> 16, int(signature) & 0xFFFF
        pair = frozenset((name(mujoco.mjtObj.mjOBJ_BODY, b1), name(mujoco.mjtObj.mjOBJ_BODY, b2)))
        if (b1 in arm_bodies or b2 in arm_bodies) and pair not in allowed:
            raise AssetError(f"scene {where} excludes contacts between {' and '.join(sorted(pair))}: an exclusion "
                             f"that involves the arm or the tool would hide collisions; remove it")
    for k in range(model.npair):
        g1, g2 = model.pair_geom1[k], model.pair_geom2[k]
        if robot[g1] or robot[g2]:
            raise AssetError(f"scene {where} declares a contact pair with the arm or tool "
                             f"({name(mujoco.mjtObj.mjOBJ_GEOM, g1)} / {name(mujoco.mjtObj.mjOBJ_GEOM, g2)}): "
                             f"explicit pairs change the margin magtwin checks at; remove it")
    silent = robot & (model.geom_contype == 0) & (model.geom_conaffinity == 0)
    if silent.any():
        raise AssetError(f"scene {where}: robot geom {name(mujoco.mjtObj.mjOBJ_GEOM, np.flatnonzero(silent)[0])} "
                         f"collides with nothing (contype and conaffinity 0)")
    shrink = ~robot & ((model.geom_margin < 0) | (model.geom_gap < 0))
    if shrink.any():
        raise AssetError(f"scene {where}: geom {name(mujoco.mjtObj.mjOBJ_GEOM, np.flatnonzero(shrink)[0])} has a "
                         f"negative margin or gap, which would shrink the safety margin")


def visual_only_geoms(model, robot_geoms) -> list[str]:
    """The scene geoms that no robot or tool geom can touch (contype / conaffinity bits never meet): drawn, but no
    obstacle to planning."""
    robot = np.asarray(robot_geoms, int)
    r_type, r_aff = np.bitwise_or.reduce(model.geom_contype[robot]), np.bitwise_or.reduce(model.geom_conaffinity[robot])
    scene = np.setdiff1d(np.arange(model.ngeom), robot)
    blind = scene[((model.geom_contype[scene] & r_aff) == 0) & ((model.geom_conaffinity[scene] & r_type) == 0)]
    return [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, int(g)) or f"geom {g}" for g in blind]
