"""Force and torque between magnets, and whether an arm can hold its magnet against them (docs/two_arms.md
section 5).

The force and torque on a magnet in another's field are magpylib's ``getFT`` (the target meshed into cells, each
a dipole in the source's field and its gradient); the torque is about the target magnet's centre. An arm holds
its tool against them when the load they add fits in what is left of its payload once the tool hangs on it:
the reserve R = (payload - tool mass) g, as a force |F| <= R and, about the wrist centre (joint 5's anchor), as
the torque that reserve would make at the magnet, |T + r x F| <= R |r| (r from the wrist centre to the magnet).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twin.bench.magnet import ToolSpec
from twin.core.lazy import lazy_module
from twin.field.sources import ToolField

magpy = lazy_module("magpylib")
transform = lazy_module("scipy.spatial.transform")

G_M_S2 = 9.80665
MESH_CELLS = 64  # cells per solid of the target: the force converges to 1e-3 by 64 at working distances
_OBJECTS = {"cylinder_field": "Cylinder", "cuboid_field": "Cuboid"}


def magnet_objects(field: ToolField, pos, rot):
    """The tool's solids as one magpylib ``Collection`` at a magnet pose (pos (3,), rot (3, 3) magnet -> world)."""
    s = field.sources
    cls = getattr(magpy.magnet, _OBJECTS[s.shape.kernel])
    pos, rot = np.asarray(pos, float), np.asarray(rot, float)
    parts = [cls(dimension=dim, polarization=pol, position=pos + rot @ x,
                 orientation=transform.Rotation.from_matrix(rot @ Rk))
             for x, Rk, dim, pol in zip(s.positions, s.rotations, s.dimensions, s.polarizations)]
    return magpy.Collection(*parts)


def force_torque(source: ToolField, source_pose, target: ToolField, target_pose) -> tuple[np.ndarray, np.ndarray]:
    """(F (N), T (N m)) on the target magnet from the source's field, world frame, the torque about the target's
    centre; each pose a (position (3,), rotation (3, 3))."""
    src, tgt = magnet_objects(source, *source_pose), magnet_objects(target, *target_pose)
    size = float(np.max(target.sources.dimensions))
    F, T = magpy.getFT(src, tgt, pivot=np.asarray(target_pose[0], float), meshing=MESH_CELLS, eps=1e-5 * size)
    return np.asarray(F, float).reshape(3), np.asarray(T, float).reshape(3)


@dataclass(frozen=True)
class HoldingLoad:
    """What the other magnets ask of one arm.

    Attributes
    ----------
    force_N, torque_Nm : ndarray, shape (3,)
        Force on its magnet and torque about the wrist centre (T + r x F), world frame.
    force_limit_N, torque_limit_Nm : float
        The reserve of its payload as a force, and as a torque at its magnet about the wrist.
    """

    arm: str
    force_N: np.ndarray
    torque_Nm: np.ndarray
    force_limit_N: float
    torque_limit_Nm: float

    @property
    def ok(self) -> bool:
        return (np.linalg.norm(self.force_N) <= self.force_limit_N
                and np.linalg.norm(self.torque_Nm) <= self.torque_limit_Nm)

    def text(self) -> str:
        return (f"arm {self.arm}: {np.linalg.norm(self.force_N):.3f} N on its magnet (limit {self.force_limit_N:.3f} "
                f"N) and {np.linalg.norm(self.torque_Nm):.4f} N m about its wrist (limit {self.torque_limit_Nm:.4f} N m)")

    def as_dict(self) -> dict:
        return {"arm": self.arm, "force_N": round(float(np.linalg.norm(self.force_N)), 6),
                "torque_Nm": round(float(np.linalg.norm(self.torque_Nm)), 6),
                "force_limit_N": round(self.force_limit_N, 6), "torque_limit_Nm": round(self.torque_limit_Nm, 6),
                "ok": bool(self.ok)}


def holding_load(arm: str, tool: ToolSpec, force_N, torque_Nm, magnet_pos, wrist_pos,
                 payload_kg: float) -> HoldingLoad:
    """The load of ``force_N`` and ``torque_Nm`` (about the magnet's centre) on an arm rated for ``payload_kg``
    whose wrist centre is at ``wrist_pos``, against its payload reserve."""
    r = np.asarray(magnet_pos, float) - np.asarray(wrist_pos, float)
    reserve = max(payload_kg - tool.mass_kg, 0.0) * G_M_S2
    about_wrist = np.asarray(torque_Nm, float) + np.cross(r, force_N)
    return HoldingLoad(arm, np.asarray(force_N, float), about_wrist, reserve, reserve * float(np.linalg.norm(r)))
