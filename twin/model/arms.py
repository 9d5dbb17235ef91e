"""A bench of several arms: one ``Twin`` per arm for its kinematics, IK and scene checks, and one model of them
all for the checks between arms (docs/two_arms.md).

Frames: every arm's twin is in the one world (the table) with the arm's base where its ``ArmSpec`` puts it, so
magnet poses of all arms add up in the same frame, and the sensor and its frame are shared.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twin.bench.setup import Setup
from twin.core.errors import ConfigError
from twin.core.lazy import lazy_module
from twin.field.forces import HoldingLoad, force_torque, holding_load
from twin.field.quality import MagnetPoses, sensor_field
from twin.field.sources import FieldModel
from twin.model.robot import BASE_BODY

mujoco = lazy_module("mujoco")

JOINTS_PER_ARM = 6
# Designs and plans keep the arms this much further apart than the margin the safety gate checks: what the real
# arms do departs a little from the validated polylines (servo lag between via points, sag at the stops), and the
# gate, checking from the measured joints, must still find the margin free (docs/two_arms.md section 6).
ARMS_HEADROOM_M = 0.003


def arm_prefix(index: int) -> str:
    """The name prefix of arm ``index``'s bodies and geoms in the model of all arms (the first has none)."""
    return "" if index == 0 else f"arm{index + 1}/"


def check_joint_count(names, q) -> np.ndarray:
    """q as a flat float array of 6 values per arm (``names``, the setup's arms), or ConfigError saying how many."""
    q = np.asarray(q, float).ravel()
    if q.shape != (JOINTS_PER_ARM * len(names),):
        raise ConfigError(f"the setup has {len(names)} arm(s) ({', '.join(names)}): give "
                          f"{JOINTS_PER_ARM * len(names)} joint values (6 per arm, in order), got {q.size}")
    return q


@dataclass(frozen=True)
class ArmContact:
    """Two arms (names) closer than the margin at a configuration: which geoms, how close (m)."""

    arm1: str
    arm2: str
    geom1: str
    geom2: str
    distance_m: float


@dataclass(frozen=True)
class _ViewAssembly:
    joint_qpos: np.ndarray
    magnet_site: int


@dataclass(frozen=True)
class ArmsView:
    """What a recorder reads of a twin, for the model of all arms: its model, the joints' addresses, the sensor."""

    model: object
    assembly: _ViewAssembly
    sensor_pos: np.ndarray
    sensor_rot: np.ndarray


class ArmsModel:
    """Every arm of a setup in one compiled model, for the distances between arms (not for the scene: each
    arm's own twin checks that). An arm-arm pair counts when closer than the setup's margin.

    Parameters
    ----------
    setup : Setup
        A setup of several arms.
    """

    def __init__(self, setup: Setup):
        from twin.model.assembly import assembled_spec

        setups = setup.arm_setups()
        spec = assembled_spec(setups[0], field_sensors=False)
        for i, s in enumerate(setups[1:], start=1):
            other = assembled_spec(s, field_sensors=False)
            spec.worldbody.add_frame().attach_body(other.body("base_link"), arm_prefix(i), "")
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self.margin_m = setup.margin_m
        self.names = setup.arm_names
        m = self.model
        self.qpos = [np.array([m.jnt_qposadr[m.joint(f"{arm_prefix(i)}joint_{j}").id] for j in range(1, 7)])
                     for i in range(len(setups))]
        self.geom_arm = np.full(m.ngeom, -1)
        for i in range(len(setups)):
            root = m.body(f"{arm_prefix(i)}{BASE_BODY}").id
            for g in range(m.ngeom):
                if m.body_rootid[m.geom_bodyid[g]] == root:
                    self.geom_arm[g] = i

    def view(self, arms: "Arms") -> "ArmsView":
        """This model as a recorder draws a twin (``twin.model.recording.Recorder``): every arm's joints as one
        configuration (6 per arm, in order), the first arm's magnet as the tool point."""
        from twin.model.assembly import MAGNET_SITE

        return ArmsView(self.model, _ViewAssembly(np.concatenate(self.qpos), self.model.site(MAGNET_SITE).id),
                        arms.sensor_pos, arms.sensor_rot)

    def contacts(self, q_arms, headroom_m: float = 0.0) -> list[ArmContact]:
        """The pairs of geoms of two different arms closer than the margin (plus ``headroom_m``, at most the
        margin) at ``q_arms`` (one (6,) per arm)."""
        within = self.margin_m + min(headroom_m, self.margin_m)  # MuJoCo reports pairs within both gaps, 2 margins
        for adr, q in zip(self.qpos, q_arms):
            self.data.qpos[adr] = q
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_collision(self.model, self.data)
        out = []
        for c in self.data.contact[: self.data.ncon]:
            a1, a2 = self.geom_arm[c.geom1], self.geom_arm[c.geom2]
            if a1 >= 0 and a2 >= 0 and a1 != a2 and c.dist < within:
                out.append(ArmContact(self.names[a1], self.names[a2], self.model.geom(c.geom1).name,
                                      self.model.geom(c.geom2).name, float(c.dist)))
        return sorted(out, key=lambda c: c.distance_m)

    def clear(self, q_arms, headroom_m: float = 0.0) -> bool:
        return not self.contacts(q_arms, headroom_m)


class Arms:
    """The arms of a setup: a ``Twin`` per arm (``twins``, in the setup's order) sharing scene, sensor and
    background, the field at the sensor as the sum of every magnet's, and the checks between arms.

    Parameters
    ----------
    setup : Setup
        The bench (one arm or several).
    field_model : {"exact", "dipole"}

    Examples
    --------
    >>> from twin.bench.setup import Setup
    >>> from twin.model.arms import Arms
    >>> Arms(Setup()).names
    ('arm',)
    """

    def __init__(self, setup: Setup, field_model: FieldModel = "exact"):
        from twin.model.twin import Twin

        self.setup = setup
        self.twins = [Twin(s, field_model) for s in setup.arm_setups()]
        self.names = setup.arm_names
        self.field_model = field_model
        self.sensor_pos, self.sensor_rot = self.twins[0].sensor_pos, self.twins[0].sensor_rot
        self._model: ArmsModel | None = None

    def __len__(self) -> int:
        return len(self.twins)

    @property
    def between(self) -> ArmsModel:
        """The model of all arms (built on first use: a single arm never needs it)."""
        if self._model is None:
            self._model = ArmsModel(self.setup)
        return self._model

    def split(self, q) -> list[np.ndarray]:
        """One joint vector per arm from ``q`` (6 per arm, in the setup's order), each checked against its
        arm's ranges."""
        q = check_joint_count(self.names, q)
        return [t.validate_joints(q[6 * i:6 * i + 6]) for i, t in enumerate(self.twins)]

    def magnet_poses(self, Q_arms) -> MagnetPoses:
        """Every magnet's poses for N configurations of each arm (a list of (N, 6), one per arm)."""
        poses = [t.magnet_poses(np.atleast_2d(Q)) for t, Q in zip(self.twins, Q_arms)]
        return MagnetPoses.of([t.field for t in self.twins], [p[2] for p in poses], [p[3] for p in poses],
                              self.twins[0].field.background_T)

    def field_sensor(self, q_arms) -> np.ndarray:
        """B at the sensor (T, sensor frame, the background included) for one configuration per arm: the sum of
        every magnet's field, the calibrated twin's prediction before the Hall chip's gains."""
        poses = self.magnet_poses([np.asarray(q, float)[None] for q in q_arms])
        return sensor_field(poses, self.sensor_pos, self.sensor_rot, self.field_model)[0]

    def hall_reading(self, q_arms) -> np.ndarray:
        """What the calibrated Hall chip reads for one configuration per arm (``Twin.hall_reading`` of the sum)."""
        return self.twins[0].hall_reading(self.field_sensor(q_arms))

    def loads(self, q_arms) -> list[HoldingLoad]:
        """What the other magnets ask of each arm at ``q_arms`` (one (6,) per arm): the force and torque on its
        magnet (``twin.field.forces``) against its payload reserve."""
        poses = [t.magnet_poses(q[None]) for t, q in zip(self.twins, q_arms)]
        pose = [(p[2][0], p[3][0]) for p in poses]
        out = []
        for i, (twin, q) in enumerate(zip(self.twins, q_arms)):
            F, T = np.zeros(3), np.zeros(3)
            for j, other in enumerate(self.twins):
                if j != i:
                    f, t = force_torque(other.field, pose[j], twin.field, pose[i])
                    F, T = F + f, T + t
            out.append(holding_load(self.names[i], twin.setup.tool, F, T, pose[i][0], twin.wrist_position(q),
                                    twin.robot.payload_kg))
        return out


class ArmChecker:
    """Collision checks of one arm's configurations with every other arm held still: the arm's own checker
    (scene and itself, at the margin) and the model of all arms (``ArmsModel``): what planning one arm with the
    others as obstacles asks (the ``CollisionChecker`` calls a planner makes: ``is_free``, ``check``).

    Parameters
    ----------
    arms : Arms
        The bench.
    index : int
        The arm that moves.
    q_arms : sequence of ndarray
        Every arm's configuration (the moving arm's entry is ignored).
    headroom_m : float
        Arm-arm pairs count closer than the margin plus this (planning: ``ARMS_HEADROOM_M``; the gate: 0).
    """

    def __init__(self, arms: "Arms", index: int, q_arms, headroom_m: float = 0.0):
        from twin.model.collision import CollisionChecker

        self.arms, self.index = arms, index
        self.own = CollisionChecker(arms.twins[index].assembly)
        self.assembly = self.own.assembly
        self.q_arms = [np.asarray(q, float).copy() for q in q_arms]
        self.headroom_m = headroom_m

    def _all(self, q) -> list[np.ndarray]:
        out = list(self.q_arms)
        out[self.index] = np.asarray(q, float)
        return out

    def is_free(self, q) -> bool:
        return self.own.is_free(q) and self.arms.between.clear(self._all(q), self.headroom_m)

    def check(self, q):
        from twin.model.collision import CollisionReport, Contact

        report = self.own.check(q)
        between = [Contact(c.geom1, c.geom2, c.arm1, c.arm2, c.distance_m, False, f"arm {c.arm2}")
                   for c in self.arms.between.contacts(self._all(q), self.headroom_m)]
        contacts = sorted([*report.contacts, *between], key=lambda c: c.distance_m)
        return CollisionReport(free=not contacts, contacts=contacts)
