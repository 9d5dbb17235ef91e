"""Hall sensors: the one reading model, the serial reader against the pty emulator, the gain correction."""
import os

import numpy as np
import pytest

from bridge.connect import CalibratedHall, connect_hall
from bridge.emulators.hall import HallEmulator, check_link_path
from bridge.hall import HallReading, HallSensor, LineParser, SerialHall, SimHall
from bridge.links.sim import SimRobot
from twin.bench.hall_model import HallModel
from twin.core.errors import ConfigError


def test_line_parser_reads_all_three_firmwares():
    p = LineParser()
    lines = ["Temperature is: 25.43°C", "Value X is: -0.65 mT", "Value Y is: 0.13 mT", "Value Z is: 1.30 mT",
             "1.5 ; -2.25 ; 3", "1234,0.1000,-0.2000,4.5000,25.0", "garbage ###", "12,abc,1,2"]
    samples = [s for s in (p.feed(line) for line in lines) if s is not None]
    np.testing.assert_allclose(samples, [[-0.65, 0.13, 1.30], [1.5, -2.25, 3.0], [0.1, -0.2, 4.5]])
    assert p.garbage == 2


def test_hall_model_statistics(rng):
    """Mean, spread and quantisation of the model against their closed forms."""
    model = HallModel(noise_T=0.1e-3, lsb_T=0.13e-3)
    B = np.array([1.234e-3, -4.321e-3, 0.5e-3])
    s = model.samples(B, 200_000, rng)
    np.testing.assert_allclose(s / model.lsb_T, np.round(s / model.lsb_T), atol=1e-9)  # on the LSB grid
    np.testing.assert_allclose(s.mean(0), B, atol=4 * model.sample_sigma_T / np.sqrt(len(s)))
    np.testing.assert_allclose(s.std(0), model.sample_sigma_T, rtol=0.02)
    assert model.saturated(model.samples([0.2, 0, 0], 4, rng))
    with pytest.raises(ValueError):
        HallModel(noise_T=float("nan"))


def test_serial_reader_against_the_pty_emulator(twin):
    robot = SimRobot()
    with HallEmulator(twin, robot.joints, rate_hz=400) as emu:
        hall = SerialHall(emu.device, timeout_s=3)
        original = hall._port.reset_input_buffer if hall.read(1) else None  # open the port first
        hall._port.reset_input_buffer = lambda: (original(), emu.inject(["noise line", "\x00\x01 junk",
                                                                          "Value X is: oops", "1e999 ; 0 ; 0"]))
        r = hall.read(32)  # garbage arrives among the fresh samples
        truth = twin.state(robot.joints()).B_sensor
        assert np.all(np.isfinite(r.B_T))
        assert np.all(np.abs(r.B_T - truth) < 4 * 0.1e-3 / np.sqrt(32) + 0.13e-3)
        assert r.garbage_lines >= 3
        hall.close()


def test_sim_hall_saturates_and_quantises(twin):
    robot = SimRobot()
    hall = SimHall(twin, robot)
    r = hall.read(16)
    assert not r.saturated
    np.testing.assert_allclose(r.B_T * 16 / 0.13e-3, np.round(r.B_T * 16 / 0.13e-3), atol=1e-6)


class Fixed(HallSensor):
    def __init__(self, B):
        self.B = np.asarray(B, float)

    def read(self, n=8):
        return HallReading(self.B, np.full(3, 1e-5), n, False)


def test_a_fitted_gain_is_applied_to_readings():
    """b = K B + o  =>  the corrected reading K^-1 (b - o) + o is what the twin predicts (B + o)."""
    K = np.array([[1.02, 0.01, 0.0], [-0.01, 0.98, 0.02], [0.0, 0.0, 1.01]])
    o = np.array([0.02e-3, -0.01e-3, 0.005e-3])
    B = np.array([3e-3, -1e-3, 2e-3])
    r = CalibratedHall(Fixed(K @ B + o), K, o).read()
    np.testing.assert_allclose(r.B_T, B + o, atol=1e-15)


def test_connect_hall_wraps_the_gain_from_the_calibration(twin):
    from dataclasses import replace

    from twin.model.twin import Twin

    gained = Twin(replace(twin.setup, hall_gain=((1.05, 0, 0), (0, 1, 0), (0, 0, 1))))
    assert isinstance(connect_hall("sim", gained, SimRobot()), CalibratedHall)
    assert not isinstance(connect_hall("sim", twin, SimRobot()), CalibratedHall)
    with pytest.raises(ConfigError, match="does not exist"):
        connect_hall("/dev/nothing-here", twin, SimRobot())


def test_the_emulator_link_never_replaces_a_file(tmp_path, twin):
    mine = tmp_path / "notes.txt"
    mine.write_text("mine")
    with pytest.raises(ConfigError, match="not a symbolic link"):
        check_link_path(mine)
    with pytest.raises(ConfigError, match="not a symbolic link"):
        HallEmulator(twin, SimRobot().joints, link=str(mine)).start()
    assert mine.read_text() == "mine"
    link = tmp_path / "tty"
    os.symlink("/dev/null", link)  # a previous emulator's link is replaced
    with HallEmulator(twin, SimRobot().joints, link=str(link)) as emu:
        assert os.readlink(link) == emu.device
    assert not link.exists()
