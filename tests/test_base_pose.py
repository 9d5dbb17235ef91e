"""A moved robot base is physics-blind: moving the base by T, or the whole scene (table, sensor, background) by
T^-1 with the base at the origin, gives the same fields, designs, plans and runs (issue: setup optimisation)."""
import math

import mujoco
import numpy as np
import pytest

from magtwin.jobs import bridge as bridge_jobs
from magtwin.jobs import twin as twin_jobs
from twin.bench.setup import BasePose, SensorPose, Setup
from twin.core.assets import scene_path
from twin.model.assembly import scene_xml
from twin.model.twin import Twin

pytestmark = pytest.mark.slow  # subprocesses, emulators or the rehearsal: not in the quick loop

BASE = BasePose((0.06, -0.09), math.radians(25.0))
SENSOR = SensorPose((0.40, 0.02, 0.11), (0.1, -0.2, 0.3))
BACKGROUND_T = (2e-5, -1e-5, 4e-5)


def _inverse(p):
    """World point p of the moved-base bench in the frame of the base (= the world of the moved-scene bench)."""
    return BASE.to_base(p)


def _quat_of(R):
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.asarray(R, float).ravel())
    return q


def _moved_scene(tmp_path) -> str:
    """The free scene with everything but the robot moved by T^-1 (T = the base pose)."""
    spec = mujoco.MjSpec.from_file(str(scene_path("free")))
    Rinv = BASE.rotation.T
    for element in [*spec.worldbody.geoms, *spec.worldbody.sites, *spec.worldbody.bodies]:
        if getattr(element, "name", "") == "base_link":
            continue
        element.pos = _inverse(element.pos).tolist()
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, np.asarray(element.quat, float))
        element.quat = _quat_of(Rinv @ R.reshape(3, 3)).tolist()
    path = tmp_path / "moved_free.xml"
    path.write_text(spec.to_xml())
    return str(path)


@pytest.fixture(scope="module")
def benches(tmp_path_factory):
    from scipy.spatial.transform import Rotation

    tmp = tmp_path_factory.mktemp("moved")
    moved_base = Setup(scene="free", sensor=SENSOR, background_T=BACKGROUND_T, base=BASE)
    R_sensor = BASE.rotation.T @ SENSOR.rotation
    sensor = SensorPose(tuple(_inverse(SENSOR.position_m)), tuple(Rotation.from_matrix(R_sensor).as_euler("xyz")))
    moved_scene = Setup(scene=_moved_scene(tmp), sensor=sensor,
                        background_T=tuple(BASE.rotation.T @ np.array(BACKGROUND_T)))
    return moved_base, moved_scene


def test_the_field_at_the_sensor_is_the_same(benches):
    a, b = benches
    for q in ([0.1, 0.3, -0.4, 0.2, -0.9, 0.5], [-0.6, 0.1, 0.2, -1.0, -0.4, 2.0]):
        fa = twin_jobs.field(a, q).summary
        fb = twin_jobs.field(b, q).summary
        np.testing.assert_allclose(fa["B_sensor_mT"], fb["B_sensor_mT"], atol=1e-9)
        np.testing.assert_allclose(fa["B_world_mT"], BASE.rotation @ np.array(fb["B_world_mT"]), atol=2e-6)  # JSON keeps 1e-6 mT
        assert abs(fa["B_sensor_mT"][0]) + abs(fa["B_sensor_mT"][2]) > 0.01  # a real field, not zero = zero


def test_designs_plans_and_runs_on_the_emulator_agree(benches, tmp_path):
    from bridge.emulators.ned2 import Ned2Emulator

    outs = []
    for k, setup in enumerate(benches):
        out = tmp_path / f"design{k}"
        result = twin_jobs.design(setup, field_T=5e-3, step_deg=45.0, out=out, workers=1)
        assert result.summary["coverage"]["auto"] == 1.0
        with Ned2Emulator(setup, port=0, state_port=0, time_scale=0) as emu:
            run = bridge_jobs.run(setup, out / "plan.json", robot=f"127.0.0.1:{emu.port}", out=tmp_path / f"run{k}")
        assert run.exit_code == 0 and run.summary["completed"] == run.summary["total"] > 0
        outs.append((out, run.summary["log"]))
    (da, la), (db, lb) = outs
    qa = np.genfromtxt(da / "design.csv", delimiter=",", names=True)
    qb = np.genfromtxt(db / "design.csv", delimiter=",", names=True)
    for name in [f"q{i}_rad" for i in range(1, 7)] + ["bx_mT", "by_mT", "bz_mT"]:
        np.testing.assert_allclose(qa[name], qb[name], atol=1e-6)
    ra, rb = (_records(path) for path in (la, lb))
    assert len(ra) == len(rb) > 0
    np.testing.assert_allclose([r["q_meas"] for r in ra], [r["q_meas"] for r in rb], atol=1e-6)
    np.testing.assert_allclose([r["B_pred_mT"] for r in ra], [r["B_pred_mT"] for r in rb], atol=1e-6)


def _records(path):
    import json

    return [r for r in map(json.loads, open(path)) if "B_meas_mT" in r]


def test_the_scene_file_of_a_moved_base_is_the_same_bench(tmp_path):
    moved = Setup(scene="confocal", base=BASE)
    path = tmp_path / "scene.xml"
    path.write_text(scene_xml(moved))
    q = np.array([0.2, 0.1, -0.3, 0.4, -0.7, 0.3])
    a, b = Twin(moved).state(q), Twin(Setup(scene=str(path))).state(q)
    # MuJoCo writes the file's numbers to a few micrometres and microradians
    np.testing.assert_allclose(a.B_sensor, b.B_sensor, rtol=3e-5, atol=1e-12)
    np.testing.assert_allclose(a.magnet_pos, b.magnet_pos, atol=5e-6)
    assert np.linalg.norm(a.magnet_pos - Twin(Setup(scene="confocal")).state(q).magnet_pos) > 0.02  # it did move
