"""Independent references for the Ned2 model, used by the tests only.

* ``urdf_chain_fk``: forward kinematics written out from the URDF joint table (docs/ned2.md section 2),
  in plain numpy, sharing no code with the package.
* ``load_official_urdf``: the official xacro from the folder ``REF`` names, expanded (the file has no macros:
  inline the properties, evaluate ``${...}``, drop the ``xacro:`` elements) and loaded into MuJoCo.
"""
from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

# Niryo's official description (BSD-3), never part of this repository: MAGTWIN_NED2_REFERENCE names a folder
# holding niryo_ned2.urdf.xacro and the STLs; the tests that need it skip without it.
REF = Path(os.environ.get("MAGTWIN_NED2_REFERENCE",
                          Path(__file__).resolve().parents[1].parent / "shared" / "reference" / "ned2"))
REF_REASON = "Ned2 reference folder (MAGTWIN_NED2_REFERENCE) not present; URDF cross-check skipped"

# (xyz, rpy) of joint_1..joint_6 and of hand_tool_joint, copied from the URDF table; every axis is local z.
URDF_JOINTS = [
    ((0, 0, 0.1013), (0, 0, 0)),
    ((0, 0, 0.065), (np.pi / 2, 0, 0)),
    ((0.012, 0.221, 0), (0, 0, np.pi / 2)),
    ((0.0325, -0.065, 0), (np.pi / 2, 0, 0)),
    ((0, 0, 0.17), (-np.pi / 2, 0, 0)),
    ((0.00925, -0.0197, 0), (np.pi / 2, 0, 0)),
]
HAND_TOOL = ((0, 0, 0.0285), (np.pi, -np.pi / 2, 0))


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _origin(xyz, rpy) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = _rz(rpy[2]) @ _ry(rpy[1]) @ _rx(rpy[0])  # URDF fixed-axis rpy
    T[:3, 3] = xyz
    return T


def urdf_chain_fk(q) -> np.ndarray:
    """4x4 pose of tool_link in base_link for joint angles ``q`` (rad)."""
    T = np.eye(4)
    for (xyz, rpy), qi in zip(URDF_JOINTS, q):
        Rq = np.eye(4)
        Rq[:3, :3] = _rz(qi)
        T = T @ _origin(xyz, rpy) @ Rq
    return T @ _origin(*HAND_TOOL)


def official_urdf_text(ref: Path = REF) -> str:
    text = (ref / "niryo_ned2.urdf.xacro").read_text()
    params = dict(re.findall(r'<xacro:property name="(\w+)" value="([^"]+)"',
                             (ref / "niryo_ned2_param.urdf.xacro").read_text()))
    env = {"PI": float(params.pop("PI"))}
    env["deg_to_rad"] = env["PI"] / 180
    for k, v in params.items():
        env[k] = float(eval(v.strip("${}"), {}, dict(env))) if "$" in v else float(v)
    text = re.sub(r"<xacro:[^>]*/>", "", text)
    text = re.sub(r"\$\{([^}]*)\}", lambda m: repr(float(eval(m.group(1), {}, dict(env)))), text)
    text = text.replace("package://niryo_ned_description/meshes/ned2/stl/", f"{ref}/")
    # MuJoCo's URDF importer needs a <mujoco> extension to keep mesh paths absolute and the collision meshes.
    return text.replace("<robot ", '<robot ', 1).replace(
        "<link name=\"world\"/>",
        f'<mujoco><compiler meshdir="{ref}" balanceinertia="true" discardvisual="true" fusestatic="false"/></mujoco>'
        '<link name="world"/>', 1)


def load_official_urdf(ref: Path = REF):
    import mujoco

    return mujoco.MjModel.from_xml_string(official_urdf_text(ref))
