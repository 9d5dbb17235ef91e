"""The robot backends (sim, and the real pyniryo / pyniryo2 clients against the emulators): the same suite for
each, faults that must stop a run safely, and peers that never answer."""
import socket
import threading
import time

import numpy as np
import pytest

from bridge.emulators.hall import HallEmulator
from bridge.emulators.ned2 import Ned2Emulator
from bridge.hall import SerialHall, SimHall
from bridge.links.robot import ConnectionLost, RobotError, parse_bool
from bridge.links.sim import SimRobot
from bridge.runs.log import LOG_NAME, read_records
from bridge.runs.run import execute_plan

pytestmark = pytest.mark.slow  # subprocesses, emulators or the rehearsal: not in the quick loop


@pytest.fixture
def emulator():
    with Ned2Emulator(port=0, state_port=0, time_scale=0) as emu:
        yield emu


def _link(kind, emu=None, rosbridge=None):
    if kind == "sim":
        return SimRobot()
    if kind == "pyniryo2":
        pytest.importorskip("pyniryo2")
        from bridge.links.pyniryo2_link import PyNiryo2Link

        return PyNiryo2Link("127.0.0.1", rosbridge.port)
    pytest.importorskip("pyniryo")
    from bridge.links.pyniryo_link import PyNiryoLink

    return PyNiryoLink("127.0.0.1", emu.port, call_timeout_s=5)


@pytest.mark.parametrize("kind", ["sim", "pyniryo", "pyniryo2"])
def test_backend_suite(kind, emulator):
    from bridge.emulators.rosbridge import RosbridgeEmulator

    rosbridge = RosbridgeEmulator(emulator.sim, port=0).start() if kind == "pyniryo2" else None
    link = _link(kind, emulator, rosbridge)
    link.connect()
    try:
        link.calibrate()
        q0 = link.joints()
        np.testing.assert_allclose(q0, [0, 0.5, -1.25, 0, 0, 0], atol=1e-3)
        target = np.array([0.3, -0.2, 0.1, 0.2, -0.6, 0.1])
        link.move_joints(target, 0.5)
        np.testing.assert_allclose(link.joints(), target, atol=0.01)  # servos settle within 0.6 deg
        assert link.learning_mode() is False
        link.set_learning_mode(True)
        assert link.learning_mode() is True
        link.set_learning_mode(False)
        assert link.collision_detected() is False
        link.stop()
    finally:
        link.close()
        if rosbridge:
            rosbridge.stop()


def test_string_booleans_are_parsed_not_truthy():
    assert parse_bool("False") is False and parse_bool("True") is True and parse_bool(False) is False
    with pytest.raises(RobotError):
        parse_bool("maybe")


def test_sim_backend_takes_realistic_time_and_reports_holding_torque():
    robot = SimRobot(time_scale=1.0)
    t0 = time.perf_counter()
    robot.move_joints([0.6, 0.5, -1.25, 0, 0, 0], 1.0)  # 0.6 rad on joint 1 at 1.57 rad/s, 2 rad/s^2
    assert time.perf_counter() - t0 >= 0.6
    held = robot.holding_torques()
    assert held["holds"] and 0 < max(held["fraction"]) < 1


def test_run_20_waypoints_with_pyniryo_and_serial_hall(twin, plan20, emulator, tmp_path):
    pytest.importorskip("pyniryo")
    from bridge.links.pyniryo_link import PyNiryoLink

    with HallEmulator(twin, emulator.sim.joints, rate_hz=400) as hall_emu:
        link = PyNiryoLink("127.0.0.1", emulator.port)
        link.connect()
        result = execute_plan(plan20, twin, link, SerialHall(hall_emu.device), tmp_path / "run")
        link.close()
    assert result.stopped is None and result.completed == result.total >= 20
    recs = [r for r in read_records(tmp_path / "run" / LOG_NAME) if r["type"] == "waypoint"]
    assert len(recs) == result.total
    for r in recs:
        err = np.abs(np.array(r["B_meas_mT"]) - np.array(r["B_pred_mT"]))
        assert np.all(err < 4 * 0.1 / np.sqrt(8) + 0.13 + 0.05), (r["label"], err)  # noise model + servo sag
    # every command is a via-point of the plan or a sag correction next to a waypoint (bridge.motion.correct_sag)
    from bridge.motion import SAG_ITERATIONS

    via = np.concatenate([s.via for s in plan20.segments])
    stops = np.array([w.q for w in plan20.waypoints])
    moves = np.array(emulator.moves)
    near_via = np.min(np.abs(moves[:, None] - via[None]).max(-1), axis=1) < 1e-6
    near_stop = np.min(np.abs(moves[:, None] - stops[None]).max(-1), axis=1) < 0.02
    assert np.all(near_via | near_stop)
    assert len(via) <= len(moves) <= len(via) + SAG_ITERATIONS * result.total


# --- faults ---------------------------------------------------------------------------------------------------

def test_faults_stop_safely_and_resume_completes(twin, plan20, tmp_path):
    pytest.importorskip("pyniryo")
    from bridge.links.pyniryo_link import PyNiryoLink

    # 1) the collision flag rises mid-run
    with Ned2Emulator(port=0, time_scale=0) as emu:
        link = PyNiryoLink("127.0.0.1", emu.port)
        link.connect()
        n = {"calls": 0}
        hall = SimHall(twin, emu.sim)
        read = hall.read

        def read_and_bump(k=8):
            n["calls"] += 1
            if n["calls"] == 3:
                emu.sim.raise_collision()  # the arm's collision detection fires
            return read(k)

        hall.read = read_and_bump
        r = execute_plan(plan20, twin, link, hall, tmp_path / "run")
        assert r.stopped and "collision" in r.stopped and r.completed == 3
        emu.sim.clear_collision()
        link.close()
        # 2) a move that never finishes: the watchdog ends it
        link = PyNiryoLink("127.0.0.1", emu.port, call_timeout_s=2)
        link.connect()
        emu._stall_s = 30
        r = execute_plan(plan20, twin, link, SimHall(twin, emu.sim), tmp_path / "run", resume=True)
        assert r.stopped and "did not answer" in r.stopped
        emu._stall_s = 0
    # 3) the emulator is gone (killed): connection lost
    with Ned2Emulator(port=0, time_scale=0) as emu:
        link = PyNiryoLink("127.0.0.1", emu.port)
        link.connect()
        hall = SimHall(twin, emu.sim)
        read = hall.read
        calls = {"n": 0}

        def read_then_kill(k=8):
            calls["n"] += 1
            if calls["n"] == 2:
                emu.stop()
            return read(k)

        hall.read = read_then_kill
        r = execute_plan(plan20, twin, link, hall, tmp_path / "run", resume=True)
        assert r.stopped
    # 4) the Hall device closes
    with Ned2Emulator(port=0, time_scale=0) as emu:
        link = PyNiryoLink("127.0.0.1", emu.port)
        link.connect()
        with HallEmulator(twin, emu.sim.joints, rate_hz=400) as hall_emu:
            serial_hall = SerialHall(hall_emu.device, timeout_s=1, reconnect_s=0.5)
            serial_hall.read(2)
            hall_emu.hang_up()
            r = execute_plan(plan20, twin, link, serial_hall, tmp_path / "run", resume=True)
            assert r.stopped
        # resume on a healthy bench completes every waypoint, once each
        r = execute_plan(plan20, twin, link, SimHall(twin, emu.sim), tmp_path / "run", resume=True)
        link.close()
    assert r.stopped is None and r.completed == r.total
    recs = read_records(tmp_path / "run" / LOG_NAME)
    indices = [x["index"] for x in recs if x["type"] == "waypoint"]
    assert sorted(indices) == list(range(1, r.total + 1)) and len(indices) == r.total
    assert [x["type"] for x in recs].count("stop") == 4


class NaNJoints(Ned2Emulator):
    """An arm whose joint reply turns to NaN after ``good`` replies."""

    good = 3

    def _cmd_get_joints(self):
        self.good -= 1
        q = self.sim.joints().tolist()
        return q if self.good >= 0 else [float("nan")] + q[1:]


def test_an_arm_reporting_nan_joints_stops_the_run_safely(twin, plan3, tmp_path):
    pytest.importorskip("pyniryo")
    from bridge.links.pyniryo_link import PyNiryoLink

    with NaNJoints(port=0, time_scale=0) as emu:
        link = PyNiryoLink("127.0.0.1", emu.port)
        link.connect()
        r = execute_plan(plan3, twin, link, SimHall(twin, emu.sim), tmp_path / "run")
        link.close()
    assert r.stopped and "invalid joints" in r.stopped
    assert read_records(tmp_path / "run" / LOG_NAME)[-1]["type"] == "stop"


class SilentPeer:
    """A TCP server on loopback that accepts connections and never says a word."""

    def __init__(self):
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = self.server.getsockname()[1]
        self.conns = []
        self._thread = threading.Thread(target=self._accept, daemon=True)
        self._thread.start()

    def _accept(self):
        while True:
            try:
                self.conns.append(self.server.accept()[0])
            except OSError:
                return

    def close(self):
        for c in self.conns:
            c.close()
        self.server.close()


def test_a_peer_that_never_answers_is_given_up_on(tmp_path):
    pytest.importorskip("pyniryo")
    from bridge.links.pyniryo_link import PyNiryoLink

    peer = SilentPeer()
    outcome = []

    def connect():
        try:
            PyNiryoLink("127.0.0.1", peer.port, connect_timeout_s=1.0).connect()
            outcome.append("connected")
        except ConnectionLost as err:
            outcome.append(str(err))

    t = threading.Thread(target=connect, daemon=True)
    t.start()
    t.join(timeout=30)  # a hang guard, not a timing: the link gives up after its deadline (1 s here)
    peer.close()
    assert not t.is_alive() and outcome and "did not answer the handshake" in outcome[0]
