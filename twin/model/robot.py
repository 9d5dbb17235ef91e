"""The arm as data: a robot description read from its compiled MJCF, not from module constants.

Everything a bench of several arms asks of an arm comes from here (docs/two_arms.md section 1): the arm's joints
(the hinges under its base body, base to flange, in the model's order), their ranges, its bodies, the flange site,
the home keyframe and the rated payload (the MJCF's ``<custom><numeric name="payload_kg">``).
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
    flange : str
        The site the tool is attached at.
    """

    joints: tuple[str, ...]
    bodies: tuple[str, ...]
    joint_range_rad: np.ndarray
    home_rad: np.ndarray
    payload_kg: float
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
        home = _keyframe(model, "home", adr)
        payload = _numeric(model, "payload_kg")
        return cls(joints, bodies, model.jnt_range[hinges].copy(), home, payload)


def _descends(model, body: int, root: int) -> bool:
    while body != root and body != 0:
        body = int(model.body_parentid[body])
    return body == root


def _keyframe(model, name: str, adr) -> np.ndarray:
    for k in range(model.nkey):
        if model.key(k).name == name:
            return model.key_qpos[k][adr].copy()
    raise AssetError(f"the robot's model has no keyframe {name!r}")


def _numeric(model, name: str) -> float:
    for k in range(model.nnumeric):
        if model.numeric(k).name == name:
            return float(model.numeric_data[model.numeric_adr[k]])
    raise AssetError(f"the robot's model has no <numeric name={name!r}> (its rated payload, kg)")
