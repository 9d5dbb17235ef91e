"""The closed-loop finishes (docs/calibration.md section 7): the Hall finish of set_field and of a run, and the
NV's own finish, each against a bench whose truth the twin does not know."""
from dataclasses import replace

import numpy as np
import pytest

from bridge.hall import SimHall
from bridge.links.sim import SimRobot
from bridge.runs.log import read_records
from bridge.runs.run import Tolerances, execute_plan
from calibration.nv.finish import nv_finish
from calibration.nv.workflow import NVExperiment
from twin.bench.hall_model import HallModel
from twin.bench.magnet import MagnetSeat
from twin.bench.setup import Setup
from twin.core.errors import ConfigError
from twin.core.rotations import angle_between
from twin.model.twin import Twin

TARGET_T = np.array([8e-3, -6e-3, 12e-3])


@pytest.fixture(scope="module")
def bench():
    """The nominal twin, and a truth whose magnet is magnetised 2 deg off its axis and sits 0.3 mm off its seat."""
    nominal = Twin(Setup())
    seat = MagnetSeat(offset_m=(0.0, 0.0003, 0.0), magnetisation_rotvec=(0.0, np.radians(2.0), 0.0))
    truth = Twin(replace(nominal.setup, tool=replace(nominal.setup.tool, seat=seat)))
    return nominal, truth


def _magnet(bench, tmp_path):
    import magtwin

    nominal, truth = bench
    robot = SimRobot(nominal.setup)
    hall = SimHall(truth, robot, HallModel(), seed=1)
    return magtwin.VectorMagnet(robot=robot, hall=hall, setup=nominal.setup, log_dir=tmp_path / "log"), hall


def test_the_hall_finish_brings_the_true_field_onto_the_target(bench, tmp_path):
    magnet, hall = _magnet(bench, tmp_path)
    with magnet:
        open_loop = magnet.set_field(TARGET_T)
        error_open = np.degrees(angle_between(hall.true_field(), TARGET_T))
        refined = magnet.set_field(TARGET_T * 1.01, refine=True)
    f = refined.refine
    assert error_open > 0.5  # the twin does not know the magnet's tilt
    assert f.angle_before_deg > 0.5 and f.angle_after_deg < 0.1 and f.corrections <= 3
    assert f.magnitude_after_T < 0.02e-3
    assert np.degrees(angle_between(hall.true_field(), TARGET_T)) < 0.15
    assert open_loop.refine is None and refined.B_measured_T is not None


def test_refine_needs_a_hall_sensor(bench, tmp_path):
    import magtwin

    with magtwin.VectorMagnet(robot="sim", scene="free", log_dir=tmp_path / "log") as magnet:
        with pytest.raises(ConfigError, match="Hall sensor"):
            magnet.set_field(TARGET_T, refine=True)


def test_a_run_with_refine_finishes_every_targeted_waypoint(bench, tmp_path):
    from twin.design import FieldDesigner
    from twin.planning.sequence import Stop, plan_sequence

    nominal, truth = bench
    designer = FieldDesigner(nominal)
    targets = [TARGET_T, np.array([-5e-3, 9e-3, 10e-3])]
    stops = [Stop(f"t{k}", d.q, {"B_target_mT": (B * 1e3).tolist()}, B)
             for k, (B, d) in enumerate((B, designer.auto(B)) for B in targets)]
    plan = plan_sequence(nominal, stops)
    robot = SimRobot(nominal.setup)
    hall = SimHall(truth, robot, HallModel(), seed=2)
    result = execute_plan(plan, nominal, robot, hall, tmp_path / "run", tolerances=Tolerances(refine=True))
    assert result.stopped is None
    recs = [r for r in read_records(result.log) if r["type"] == "waypoint"]
    assert len(recs) == 2 and all("refine" in r for r in recs)
    for r, B in zip(recs, targets):
        assert r["refine"]["angle_after_deg"] < min(0.2, r["refine"]["angle_before_deg"] / 3)
        assert r["q_cmd"] != list(plan.waypoints[r["index"]].q)  # the command was corrected
    assert np.degrees(angle_between(hall.true_field(), targets[-1])) < 0.2  # the field really is there


def _nv_bench(turn_deg: float, scale: float):
    """An NV and a 'twin' whose fields are all turned by ``turn_deg`` about one axis and ``scale`` too strong."""
    nominal = Twin(Setup())
    axis = np.array([0.3, 0.6, -0.74])
    axis /= np.linalg.norm(axis)
    exp = NVExperiment(nominal, axis, seed=4)
    from scipy.spatial.transform import Rotation

    turn = Rotation.from_rotvec(np.radians(turn_deg) * np.array([1.0, 0.0, 0.0])).as_matrix()
    true = {}

    def apply(B):
        true["B"] = scale * turn @ B
        return B, exp.lines(true["B"])

    return axis, apply, true


def test_the_nv_finish_removes_a_common_error_of_direction_and_magnitude():
    axis, apply, true = _nv_bench(1.0, 1.02)
    done = nv_finish(apply, axis, 5e-3)
    assert np.degrees(angle_between(true["B"], axis)) < 0.1
    assert abs(np.linalg.norm(true["B"]) - 5e-3) < 0.01e-3  # the lines' absolute |B|
    assert done.rounds[0]["moved"] and np.degrees(done.angle_before_rad) == pytest.approx(1.0, abs=0.15)


def test_the_nv_finish_leaves_an_alignment_it_cannot_see_improving():
    axis, apply, true = _nv_bench(0.0, 1.0)
    done = nv_finish(apply, axis, 5e-3)
    assert not done.rounds[0]["moved"] and np.allclose(done.axis, axis)
    assert np.degrees(angle_between(true["B"], axis)) < 1e-6
