"""How good one setup (base pose and magnet) is for the fields a lab wants: the score that ``twin.placement.search``
ranks setups by (docs/placement.md).

A setup's score is the fraction of the target fields (every direction of the grid at every magnitude) that the
field design of ``magtwin design`` covers (S >= 0.95 and <= 1 deg, free at the margin); ties are broken by the
median clearance of the covered designs (more is better) and then by the joint travel of the scan through them
(less is better). A base that overlaps the scene (anything but the table it stands on, within the safety
margin, at the base or shoulder) is refused with the geom's name. ``evaluate_setup`` is one self-contained task:
it builds its own twin and uses no process pool, so it runs the same in a local worker or a Dask worker.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from twin.bench.setup import Setup
from twin.core.errors import MagtwinError
from twin.core.lazy import lazy_module
from twin.design.methods import ORDER

mujoco = lazy_module("mujoco")

TABLE_TOP_M = 1e-3  # a scene geom whose top is at most this high carries the base (the table) rather than blocks it


@dataclass(frozen=True)
class SetupTask:
    """One setup to score: the magnet by name, the fields (T) and the direction grid (rad) to design."""

    setup: Setup
    magnet: str
    fields_T: tuple[float, ...]
    alpha_y: tuple[float, ...]
    alpha_z: tuple[float, ...]
    keep_grids: bool = False
    stage: str = "screen"
    design_order: tuple[str, ...] = ORDER  # the methods auto tries in turn (twin.design.auto)


@dataclass
class SetupScore:
    base_xy_mm: tuple[float, float]
    base_yaw_deg: float
    magnet: str
    stage: str
    coverage: float = 0.0
    coverage_by_field: dict = field(default_factory=dict)  # "20 mT" -> fraction
    clearance_mm: float = 0.0  # median over the covered designs
    travel_rad: float = 0.0  # sum of the largest joint move between consecutive covered designs of the scan
    misses: dict = field(default_factory=dict)  # why targets are not covered: reach, joint_limits, collision, ...
    refused: str | None = None  # the setup cannot be built (the base overlaps the scene, ...)
    grids: list | None = None  # DesignGrid per field, for the final stage's maps

    def rank_key(self) -> tuple:
        """Sort key, best first; the setup itself last, so equal scores keep one order on any machine."""
        return (-round(self.coverage, 9), -round(self.clearance_mm, 3), round(self.travel_rad, 6), self.magnet,
                self.base_xy_mm, self.base_yaw_deg)

    @property
    def identity(self) -> tuple:
        return self.base_xy_mm, self.base_yaw_deg, self.magnet


def _score_header(task: SetupTask) -> SetupScore:
    b = task.setup.base
    return SetupScore((round(b.xy_m[0] * 1e3, 3), round(b.xy_m[1] * 1e3, 3)), round(math.degrees(b.yaw_rad), 4),
                      task.magnet, task.stage)


def scene_top_z(model, data, g: int) -> float:
    """Highest point of scene geom g (world z, m)."""
    if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE:
        return -math.inf  # a floor: it carries everything
    if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
        m = model.geom_dataid[g]
        verts = model.mesh_vert[model.mesh_vertadr[m]:model.mesh_vertadr[m] + model.mesh_vertnum[m]]
        return float(np.max(verts @ data.geom_xmat[g].reshape(3, 3)[2] + data.geom_xpos[g][2]))
    if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
        return float(data.geom_xpos[g][2] + np.abs(data.geom_xmat[g].reshape(3, 3)[2]) @ model.geom_size[g])
    return float(data.geom_xpos[g][2] + model.geom_rbound[g])


def base_overlap(twin) -> str | None:
    """The first scene geom (other than the table it stands on) that the robot base or shoulder comes within the
    safety margin of, or None."""
    model, data, a = twin.model, twin.data, twin.assembly
    mujoco.mj_kinematics(model, data)
    ids = {model.body(n).id for n in ("base_link", "shoulder_link")}
    base = [g for g in a.robot_geoms if model.geom_bodyid[g] in ids]
    margin = twin.setup.margin_m
    for s in a.scene_geoms:
        if scene_top_z(model, data, int(s)) <= TABLE_TOP_M:
            continue
        for g in base:
            if mujoco.mj_geomDistance(model, data, int(g), int(s), margin, None) < margin:
                return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, int(s)) or f"#{s}"
    return None


def _miss_kind(reason: str | None) -> str:
    """reach, joint_limits, collision or tolerance, from a design's reason (auto's: field-ik's part, the method
    that tries every placement)."""
    text = reason or ""
    if "field-ik:" in text:
        text = text.split("field-ik:", 1)[1].split("replace:", 1)[0]
    for key, kind in (("within the arm's reach", "reach"), ("out_of_reach", "reach"), ("collide", "collision"),
                      ("collision", "collision"), ("joint ranges", "joint_limits"), ("joint_limits", "joint_limits")):
        if key in text:
            return kind
    return "tolerance"


def evaluate_setup(task: SetupTask) -> SetupScore:
    """Score one setup (the task's work: one process, no pools)."""
    from twin.design import FieldDesigner
    from twin.model.twin import Twin
    from twin.studies.design_grid import run_design

    score = _score_header(task)
    try:
        twin = Twin(task.setup)
        overlap = base_overlap(twin)
        if overlap:
            score.refused = f"the robot base overlaps scene geom {overlap!r}"
            return score
        designer = FieldDesigner(twin)
        designer.methods["auto"].order = task.design_order
        ay, az = np.asarray(task.alpha_y), np.asarray(task.alpha_z)
        grids = []
        for B in task.fields_T:
            designer.validate_target(np.array([B, 0.0, 0.0]))
            grids.append(run_design(twin, B, ay, az, ("axis",), designer, workers=1))
    except MagtwinError as err:
        score.refused = str(err)
        return score
    _fill(score, grids)
    score.grids = grids if task.keep_grids else None
    return score


def _fill(score: SetupScore, grids) -> None:
    """The score's coverage (solid angle, docs/field.md section 9; the grids' fields weighted equally),
    clearance, joint travel and misses by kind."""
    covered, clearances, misses = [], [], {}
    for grid in grids:
        q_prev = None
        for p in grid.points:
            if p.covered(p.chosen):
                clearances.append(p.chosen.clearance_m)
                if q_prev is not None:
                    score.travel_rad += float(np.max(np.abs(p.chosen.q - q_prev)))
                q_prev = p.chosen.q
            else:
                kind = _miss_kind(p.chosen.reason)
                misses[kind] = misses.get(kind, 0) + 1
        covered.append(grid.coverage(None))
        score.coverage_by_field[f"{grid.field_T * 1e3:g} mT"] = covered[-1]
    score.coverage = float(np.mean(covered))
    score.clearance_mm = float(np.median(clearances) * 1e3) if clearances else 0.0
    score.misses = misses
