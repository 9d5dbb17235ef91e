"""The arm as data: a robot description read from its compiled MJCF, not from module constants.

Everything a bench of several arms asks of an arm comes from here (docs/two_arms.md section 1): the arm's joints
(the hinges under its base body, base to flange, in the model's order), their ranges, its bodies, the flange site,
the home keyframe, and the MJCF's ``<custom>`` numbers: the rated payload, the joints' velocity and acceleration
limits and the wrist's reach.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twin.core.errors import AssetError
from twin.core.lazy import lazy_module

mujoco = lazy_module("mujoco")

BASE_BODY = "base_link"
FLANGE_SITE = "tool_link"


@dataclass(frozen=True)
class RobotDescription:
    """One arm of a compiled model.

    Attributes
    ----------
    joints : tuple of str
        Its hinge joints, base to flange.
    bodies : tuple of str
        Its base body and every body of the arm under it (the tool's excluded).
    joint_range_rad : ndarray, shape (n, 2)
    home_rad : ndarray, shape (n,)
        The ``home`` keyframe's joints.
    payload_kg : float
        The rated payload at the flange.
    velocity_limits_rad_s, acceleration_limits_rad_s2 : ndarray, shape (n,)
        What the arm's own controller allows each joint.
    wrist_reach_m : float
        The farthest the wrist centre (the anchor of the second-last joint) gets from the shoulder (the second
        joint's anchor).
    flange : str
        The site the tool is attached at.
    """

    joints: tuple[str, ...]
    bodies: tuple[str, ...]
    joint_range_rad: np.ndarray
    home_rad: np.ndarray
    payload_kg: float
    velocity_limits_rad_s: np.ndarray
    acceleration_limits_rad_s2: np.ndarray
    wrist_reach_m: float
    flange: str = FLANGE_SITE

    @classmethod
    def from_model(cls, model, prefix: str = "", tool_prefix: str = "tool/") -> "RobotDescription":
        """The arm whose base body is ``prefix + "base_link"`` in ``model`` (AssetError when it has none)."""
        try:
            root = model.body(prefix + BASE_BODY).id
        except KeyError:
            raise AssetError(f"the model has no robot base body {prefix + BASE_BODY!r}") from None
        under = [b for b in range(model.nbody) if _descends(model, b, root)]
        names = [model.body(b).name for b in under]
        bodies = tuple(n for n in names if not n.removeprefix(prefix).startswith(tool_prefix))
        hinges = [j for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE
                  and model.jnt_bodyid[j] in under and model.body(model.jnt_bodyid[j]).name in bodies]
        joints = tuple(model.joint(j).name for j in hinges)
        adr = [int(model.jnt_qposadr[j]) for j in hinges]
        numbers = {name: _numeric(model, name) for name in ("payload_kg", "velocity_limits_rad_s",
                                                              "acceleration_limits_rad_s2", "wrist_reach_m")}
        for name in ("velocity_limits_rad_s", "acceleration_limits_rad_s2"):
            if numbers[name].shape != (len(joints),):
                raise AssetError(f"the robot's <numeric name={name!r}> has {numbers[name].size} values for "
                                 f"{len(joints)} joints")
        return cls(joints, bodies, model.jnt_range[hinges].copy(), _keyframe(model, "home", adr),
                   float(numbers["payload_kg"][0]), numbers["velocity_limits_rad_s"],
                   numbers["acceleration_limits_rad_s2"], float(numbers["wrist_reach_m"][0]))


def spec_arm(spec, tool_prefix: str = "tool/") -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(joints, bodies) of the arm in an MjSpec before it is compiled, as ``RobotDescription.from_model`` finds them
    after: the hinges and bodies under the base body, the tool's left out."""
    base = spec.body(BASE_BODY)
    if base is None:
        raise AssetError(f"the model has no robot base body {BASE_BODY!r}")
    bodies = (BASE_BODY, *(b.name for b in base.find_all(mujoco.mjtObj.mjOBJ_BODY)
                           if not b.name.startswith(tool_prefix)))
    joints = tuple(j.name for j in base.find_all(mujoco.mjtObj.mjOBJ_JOINT)
                   if j.type == mujoco.mjtJoint.mjJNT_HINGE and not j.name.startswith(tool_prefix))
    return joints, bodies


def _descends(model, body: int, root: int) -> bool:
    while body != root and body != 0:
        body = int(model.body_parentid[body])
    return body == root


def _keyframe(model, name: str, adr) -> np.ndarray:
    for k in range(model.nkey):
        if model.key(k).name == name:
            return model.key_qpos[k][adr].copy()
    raise AssetError(f"the robot's model has no keyframe {name!r}")


def _numeric(model, name: str) -> np.ndarray:
    for k in range(model.nnumeric):
        if model.numeric(k).name == name:
            start = model.numeric_adr[k]
            return model.numeric_data[start:start + model.numeric_size[k]].copy()
    raise AssetError(f"the robot's model has no <custom><numeric name={name!r}> (docs/two_arms.md section 1)")
