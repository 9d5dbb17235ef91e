"""VectorMagnet on the simulated arm: fields reached at the measured joints, refusals before motion, stop from
another thread, frames, the session log."""
import json
import threading
import time

import numpy as np
import pytest

import magtwin
from bridge.runs.log import read_records
from twin.bench.hall_model import HallModel
from twin.field.targets import direction


@pytest.fixture(scope="module")
def magnet(tmp_path_factory):
    with magtwin.VectorMagnet(robot="sim", scene="confocal", hall="sim",
                              log_dir=tmp_path_factory.mktemp("session")) as m:
        yield m


def _records(m, kind):
    return [r for r in read_records(m.log.path) if r["type"] == kind]


def test_twenty_octant_fields_are_reached_at_the_measured_joints(magnet):
    rng = np.random.default_rng(11)
    hall = HallModel()
    bound = 5 * hall.sample_sigma_T / np.sqrt(8) + hall.lsb_T  # eight averaged samples, per axis
    before = len(_records(magnet, "waypoint"))
    for _ in range(20):
        B = 5e-3 * direction(*rng.uniform(0, np.pi / 2, 2))
        r = magnet.set_field(B)
        assert r.within_tolerance, (r.angle_error_deg, r.magnitude_error_T)
        np.testing.assert_allclose(r.B_predicted_T, magnet.twin.state(magnet.joints()).B_sensor, atol=1e-12)
        np.testing.assert_array_equal(r.q_rad, magnet.joints())
        assert np.all(np.abs(r.B_measured_T - r.B_predicted_T) <= bound)
    assert magnet.gate.refused == 0
    waypoints = _records(magnet, "waypoint")[before:]
    assert len(waypoints) == 20 and all(len(w["B_meas_mT"]) == 3 for w in waypoints)
    assert len(_records(magnet, "field_request")) >= 20 and len(_records(magnet, "move")) >= 20


def test_the_servo_sag_is_corrected(magnet):
    """Without the correction the sim arm's servos stop about a milliradian short; with it the predicted field at
    the measured joints is within 0.05 deg of the target."""
    B = 5e-3 * direction(np.radians(40), np.radians(50))
    r = magnet.set_field(B)
    design_q = np.array(_records(magnet, "field_request")[-1]["q_design"])
    assert r.angle_error_deg <= 0.06
    assert np.max(np.abs(magnet.joints() - design_q)) < 5e-4  # where the design wanted it, sag removed
    last = _records(magnet, "waypoint")[-1]
    assert np.max(np.abs(np.array(last["q_cmd"]) - design_q)) > 2e-4  # ... by commanding beyond it


def test_an_unreachable_field_and_one_above_the_limit_are_refused_before_motion(magnet):
    q0, moves = magnet.joints(), len(_records(magnet, "move"))
    with pytest.raises(magtwin.FieldUnreachable, match="no free pose") as err:
        magnet.set_field([0.0, 0.0, 20e-3])  # straight up at 20 mT: every pose collides in this scene
    assert "\n" not in str(err.value)
    with pytest.raises(magtwin.ConfigError, match="beyond this magnet") as err:
        magnet.set_field([0.0, 0.0, 0.5])
    assert "\n" not in str(err.value)
    for bad in ([1e-3, np.nan, 0], [1, 2], "five", ["5e-3", "0", "0"], np.array(["5e-3", "0", "0"]), "5e-3"):
        with pytest.raises(magtwin.ConfigError):
            magnet.set_field(bad)
    with pytest.raises(magtwin.ConfigError, match="finite number of seconds"):
        magnet.wait(-1)
    with pytest.raises(magtwin.ConfigError, match="frame"):
        magnet.set_field([0, 0, 5e-3], frame="lab")
    np.testing.assert_array_equal(magnet.joints(), q0)
    assert len(_records(magnet, "move")) == moves


def test_frames_world_and_nv(magnet):
    B_world = np.array([3e-3, 2e-3, -3e-3])
    r = magnet.set_field(B_world, frame="world")
    np.testing.assert_allclose(r.B_target_T, magnet.twin.sensor_rot.T @ B_world)
    with pytest.raises(magtwin.ConfigError, match="set_nv_axis"):
        magnet.set_field([0, 0, 5e-3], frame="nv")  # no NV axis yet
    axis = magnet.set_nv_axis(alpha_y_deg=35.26, alpha_z_deg=45.0)
    r = magnet.set_field([0.0, 0.0, 5e-3], frame="nv")
    np.testing.assert_allclose(r.B_target_T, 5e-3 * axis, atol=1e-15)
    assert r.within_tolerance


def test_a_background_move_can_be_waited_for(magnet):
    B = 5e-3 * direction(np.radians(20), np.radians(70))
    assert magnet.set_field(B, wait=False) is None
    r = magnet.wait(60)
    assert not magnet.is_ramping() and r.within_tolerance


def test_stop_from_another_thread_ends_a_move_safely(tmp_path):
    """A real-time simulated arm, stopped from a second thread half-way: the move ends with MotionStopped, the
    arm holds short of the target, the log says why, and the magnet takes the next request."""
    from bridge.links.sim import SimRobot
    from twin import Setup

    robot = SimRobot(Setup(scene="confocal"), time_scale=1.0)
    with magtwin.VectorMagnet(robot=robot, scene="confocal", log_dir=tmp_path / "s") as m:
        B = 5e-3 * direction(np.radians(60), np.radians(10))
        m.set_field(B, wait=False)
        time.sleep(0.4)
        assert m.is_ramping()
        threading.Thread(target=m.stop).start()
        with pytest.raises((magtwin.MotionStopped, magtwin.MagtwinError), match="stop"):
            m.wait(30)
        stops = [r for r in read_records(m.log.path) if r["type"] == "stop"]
        assert stops and "stop" in stops[-1]["reason"]
        held = robot.joints()
        time.sleep(0.3)
        assert np.max(np.abs(robot.joints() - held)) < 2e-3  # holding, not still moving
        robot.time_scale = 0.0
        assert m.set_field(B).within_tolerance


def test_a_closed_instrument_says_so_and_closes_once(tmp_path):
    m = magtwin.VectorMagnet(robot="sim", scene="free", log_dir=tmp_path / "log")
    m.close()
    m.close()  # a second close does nothing
    for call in (lambda: m.set_field([5e-3, 0, 0]), m.joints, m.get_field, m.park):
        with pytest.raises(magtwin.ConfigError, match="this instrument is closed"):
            call()


def test_a_log_folder_that_cannot_be_written_is_one_line_and_two_instruments_never_share_a_log(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("mine")
    with pytest.raises(magtwin.ConfigError, match="the session log cannot be written there"):
        magtwin.VectorMagnet(robot="sim", scene="free", log_dir=blocker / "log")
    assert blocker.read_text() == "mine"
    first = magtwin.VectorMagnet(robot="sim", scene="free")  # default logs under $MAGTWIN_HOME/sessions
    second = magtwin.VectorMagnet(robot="sim", scene="free")  # in the same second and thread
    assert first.log.path != second.log.path
    first.close()
    second.close()


def test_the_session_log_is_a_run_log(magnet, tmp_path):
    """``magtwin runlog csv`` reads a session like a run: the Hall data of every reached field."""
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "magtwin", "runlog", "csv", str(magnet.log.path.parent), "--out",
                          str(tmp_path / "hall.csv")], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    rows = (tmp_path / "hall.csv").read_text().strip().splitlines()
    assert len(rows) - 1 == len(_records(magnet, "waypoint"))
    first = json.loads((magnet.log.path).read_text().splitlines()[0])
    assert first["type"] == "start" and first["session"] == "vector_magnet"


@pytest.mark.parametrize("kwargs, says", [
    ({"robot": None}, r"robot=\.\.\.\) takes \"sim\""),
    ({"scene": 123}, r"scene=\.\.\.\) takes a scene name"),
    ({"hall": 5}, r"hall=\.\.\.\) takes None"),
    ({"calibration": 3.0}, r"calibration=\.\.\.\) takes a path"),
    ({"robot": "  "}, r"robot=\.\.\.\) takes"),
])
def test_arguments_of_the_wrong_kind_are_one_line(kwargs, says, tmp_path):
    """Issue 35, item 16: ``VectorMagnet(robot=None)`` was an AttributeError, ``scene=123`` a TypeError."""
    with pytest.raises(magtwin.ConfigError, match=says):
        magtwin.VectorMagnet(**{"robot": "sim", "log_dir": tmp_path / "s", **kwargs})


def test_get_field_and_set_nv_axis_refuse_nonsense_and_never_give_nan(magnet):
    for samples in (-3, 0, 10**9, "8", 2.5, True):
        with pytest.raises(magtwin.ConfigError, match=r"hall_samples\) takes a whole number of samples 1\.\.4096"):
            magnet.get_field(samples)
    reading = magnet.get_field(1)
    assert np.all(np.isfinite(reading.B_predicted_T)) and np.all(np.isfinite(reading.B_measured_T))
    axis = magnet.set_nv_axis([1e308, 1e308, 0])  # its norm overflows; the direction does not
    np.testing.assert_allclose(axis, [2 ** -0.5, 2 ** -0.5, 0], atol=1e-12)
    for bad in ([0, 0, 0], [1, "2", 3], [np.nan, 0, 1], [1e400, 0, 0], [1, 2]):
        with pytest.raises(magtwin.ConfigError, match="the NV axis"):
            magnet.set_nv_axis(bad)


def test_close_while_another_thread_sets_a_field_stops_it_first(tmp_path):
    """``close()`` during a ``set_field`` in another thread: that thread gets a stop, never 'I/O operation on
    closed file', and the log ends with the stop before the close."""
    from bridge.links.sim import SimRobot
    from twin import Setup

    robot = SimRobot(Setup(scene="confocal"), time_scale=1.0)
    m = magtwin.VectorMagnet(robot=robot, scene="confocal", log_dir=tmp_path / "s")
    outcome = {}

    def request():
        try:
            outcome["result"] = m.set_field(5e-3 * direction(np.radians(60), np.radians(10)))
        except Exception as err:  # what the caller sees
            outcome["error"] = err

    worker = threading.Thread(target=request)
    worker.start()
    time.sleep(0.4)
    m.close()
    worker.join(30)
    assert isinstance(outcome.get("error"), magtwin.MagtwinError) and "stop" in str(outcome["error"])
    kinds = [r["type"] for r in read_records(tmp_path / "s" / "run.jsonl")]
    assert kinds[-2:] == ["stop", "close"]
