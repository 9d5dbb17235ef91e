"""The QCoDeS driver with qcodes itself: AMI430-3D parameters on the simulated arm, a qcodes.dataset sweep of
theta at fixed |B| recording the measured Hall field, and 20 fields through the emulated Ned2 and pyniryo."""
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

qcodes = pytest.importorskip("qcodes")

from processes import free_ports  # noqa: E402

from twin.field.targets import direction  # noqa: E402


@pytest.fixture
def instruments():
    made = []
    yield made
    for inst in made:
        inst.close()


def _driver(instruments, name, tmp_path, **kw):
    from magtwin.qcodes import RobotVectorMagnet

    rvm = RobotVectorMagnet(name, scene="confocal", hall="sim", log_dir=tmp_path / name, **kw)
    instruments.append(rvm)
    return rvm


def test_a_closed_driver_refuses_with_the_projects_error_and_frees_its_name(tmp_path):
    """QCoDeS's own close strips the instance (an AttributeError on the next use); ours keeps the parameters and
    the vector magnet refuses in one line."""
    from magtwin import ConfigError
    from magtwin.qcodes import RobotVectorMagnet

    rvm = RobotVectorMagnet("closing", robot="sim", hall="sim", log_dir=tmp_path / "a")
    rvm.close()
    rvm.close()
    with pytest.raises(ConfigError, match="this instrument is closed"):
        rvm.theta(10)
    with pytest.raises(ConfigError, match="this instrument is closed"):
        rvm.joints()
    again = RobotVectorMagnet("closing", robot="sim", hall="sim", log_dir=tmp_path / "b")
    again.close()


def test_parameters_follow_the_ami430_3d_conventions(instruments, tmp_path):
    rvm = _driver(instruments, "rvm_params", tmp_path, robot="sim")
    rvm.spherical([5e-3, 90.0, 0.0])  # r, theta from +z, phi from +x: the field along +x
    np.testing.assert_allclose(rvm.cartesian(), [5e-3, 0, 0], atol=1e-15)
    rvm.phi(45.0)  # one component: the others of the setpoint are kept
    np.testing.assert_allclose(rvm.cartesian(), 5e-3 * np.array([np.sqrt(0.5), np.sqrt(0.5), 0]), atol=1e-15)
    assert rvm.field() == pytest.approx(5e-3) and rvm.theta() == pytest.approx(90) and rvm.rho() == pytest.approx(5e-3)
    np.testing.assert_allclose(rvm.cylindrical(), [5e-3, 45.0, 0.0], atol=1e-12)
    predicted = rvm.field_predicted()
    assert np.degrees(np.arccos(predicted @ rvm.cartesian() / np.linalg.norm(predicted) / 5e-3)) <= 0.5
    np.testing.assert_allclose(rvm.joints(), rvm.magnet.joints())
    assert abs(rvm.field_measured() - 5e-3) < 0.3e-3  # the Hall sensor sees it
    before = rvm.cartesian()
    with pytest.raises(ValueError, match="beyond this magnet"):
        rvm.field(0.5)  # refused before motion: the setpoint stays
    assert rvm.cartesian() == before and rvm.field_limit() < 0.5


def test_nv_angles_and_a_non_blocking_ramp(instruments, tmp_path):
    rvm = _driver(instruments, "rvm_nv", tmp_path, robot="sim")
    axis = rvm.set_nv_axis(alpha_y_deg=35.26, alpha_z_deg=45.0)
    rvm.field(5e-3)
    rvm.nv_theta(0.0)
    np.testing.assert_allclose(rvm.cartesian(), 5e-3 * axis, atol=1e-12)
    rvm.block_during_ramp(False)
    rvm.nv_theta(30.0)
    rvm.wait_while_ramping(60)
    assert not rvm.is_ramping() and rvm.nv_theta() == pytest.approx(30.0)
    assert np.degrees(np.arccos(np.clip(np.array(rvm.cartesian()) @ axis / 5e-3, -1, 1))) == pytest.approx(30.0)


def test_a_dataset_sweep_of_theta_records_the_measured_field(instruments, tmp_path):
    from qcodes.dataset import Measurement, initialise_or_create_database_at, load_or_create_experiment

    initialise_or_create_database_at(tmp_path / "sweep.db")
    experiment = load_or_create_experiment("theta_sweep", sample_name="nv")
    rvm = _driver(instruments, "rvm_sweep", tmp_path, robot="sim")
    rvm.spherical([5e-3, 30.0, 40.0])
    meas = Measurement(exp=experiment)
    meas.register_parameter(rvm.theta)
    meas.register_parameter(rvm.field_measured, setpoints=(rvm.theta,))
    meas.register_parameter(rvm.theta_measured, setpoints=(rvm.theta,))
    thetas = np.linspace(30, 80, 6)
    with meas.run() as saver:
        for theta in thetas:
            rvm.theta(theta)
            saver.add_result((rvm.theta, theta), (rvm.field_measured, rvm.field_measured()),
                             (rvm.theta_measured, rvm.theta_measured()))
    data = saver.dataset.get_parameter_data()
    measured = data["rvm_sweep_field_measured"]["rvm_sweep_field_measured"]
    theta_meas = data["rvm_sweep_theta_measured"]["rvm_sweep_theta_measured"]
    assert len(measured) == len(thetas)
    np.testing.assert_allclose(measured, 5e-3, atol=0.3e-3)  # Hall noise 0.1 mT, LSB 0.13 mT
    np.testing.assert_allclose(theta_meas, thetas, atol=4.0)


def _from_spherical(r, theta_deg, phi_deg):
    t, p = np.radians(theta_deg), np.radians(phi_deg)
    return r * np.array([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)])


def test_every_snapshot_is_the_state_after_the_last_set(instruments, tmp_path):
    """The metadata QCoDeS stores with a dond dataset (a Station's snapshot, taken as the run starts) and the
    instrument's own snapshot after the sweep hold the state in every coordinate system, with units; no
    parameter fails to snapshot; the AMI430's validators refuse a theta of 400 deg and a negative field."""
    from qcodes.dataset import LinSweep, dond, initialise_or_create_database_at, load_or_create_experiment
    from qcodes.station import Station

    initialise_or_create_database_at(tmp_path / "dond.db")
    load_or_create_experiment("snapshot", sample_name="nv")
    rvm = _driver(instruments, "rvm_snap", tmp_path, robot="sim")
    station = Station(rvm)

    def state():
        snap = rvm.snapshot(update=False)["parameters"]
        return {k: snap[k]["value"] for k in ("theta", "phi", "spherical", "cartesian", "joints")}

    rvm.spherical([5e-3, 20.0, 30.0])
    expected_start = {"theta": 20.0, "phi": 30.0, "spherical": [5e-3, 20.0, 30.0], "joints": rvm.magnet.joints()}
    dataset, *_ = dond(LinSweep(rvm.theta, 20.0, 50.0, 3), rvm.field_predicted, do_plot=False)
    stored = dataset.snapshot["station"]["instruments"]["rvm_snap"]["parameters"]
    for key, value in expected_start.items():
        np.testing.assert_allclose(stored[key]["value"], value, atol=1e-9)
    np.testing.assert_allclose(stored["cartesian"]["value"], _from_spherical(5e-3, 20.0, 30.0), atol=1e-12)
    end = state()
    assert end["theta"] == pytest.approx(50.0) and end["phi"] == pytest.approx(30.0)
    np.testing.assert_allclose(end["spherical"], [5e-3, 50.0, 30.0], atol=1e-12)
    np.testing.assert_allclose(end["cartesian"], _from_spherical(5e-3, 50.0, 30.0), atol=1e-12)
    np.testing.assert_allclose(end["joints"], rvm.magnet.joints())
    rvm.theta(40.0)  # one component: the tuples follow
    np.testing.assert_allclose(state()["spherical"], [5e-3, 40.0, 30.0], atol=1e-12)
    units = {k: v["unit"] for k, v in rvm.snapshot(update=False)["parameters"].items() if "unit" in v}
    assert units["cartesian"] == "T" and units["spherical"] == "(T, deg, deg)" and "?" not in "".join(units.values())
    assert station.snapshot(update=True)["instruments"]["rvm_snap"]["parameters"]["nv_theta"]["value"] is None
    for bad in (lambda: rvm.theta(400.0), lambda: rvm.field(-1e-3), lambda: rvm.spherical([5e-3, 400.0, 0.0])):
        with pytest.raises(ValueError):
            bad()
    np.testing.assert_allclose(state()["spherical"], [5e-3, 40.0, 30.0], atol=1e-12)  # refused: unchanged


@pytest.fixture
def emulated_ned2():
    pytest.importorskip("pyniryo")
    port, state = free_ports(2)
    proc = subprocess.Popen([sys.executable, "-m", "magtwin", "emulate", "ned2", "--scene", "confocal", "--port",
                             str(port), "--state-port", str(state), "--rosbridge-port", "0", "--time-scale", "0"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 60
    while time.time() < deadline:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.5).close()
            break
        except OSError:
            assert proc.poll() is None, proc.stderr.read()
            time.sleep(0.2)
    yield f"127.0.0.1:{port}"
    proc.terminate()
    proc.wait(10)


@pytest.mark.slow  # a subprocess or a long simulation: not in the quick loop
def test_twenty_fields_through_the_emulated_ned2_and_pyniryo(instruments, tmp_path, emulated_ned2):
    rvm = _driver(instruments, "rvm_emulated", tmp_path, robot=emulated_ned2, client="pyniryo")
    assert rvm.magnet.robot.name == "pyniryo"
    rng = np.random.default_rng(4)
    for _ in range(20):
        B = 5e-3 * direction(*rng.uniform(0, np.pi / 2, 2))
        rvm.cartesian(B.tolist())
        predicted = rvm.field_predicted()
        angle = np.degrees(np.arccos(np.clip(predicted @ B / np.linalg.norm(predicted) / 5e-3, -1, 1)))
        assert angle <= 0.5 and abs(np.linalg.norm(predicted) - 5e-3) <= 0.05e-3
        assert np.max(np.abs(np.array(rvm.cartesian_measured()) - predicted)) < 0.3e-3
    assert rvm.magnet.gate.refused == 0
