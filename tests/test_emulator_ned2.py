"""The Ned2 emulator survives any peer: after each hostile client, a real pyniryo client is still served."""
import json
import socket
import struct
import threading
import time

import numpy as np
import pytest

from bridge.emulators.ned2 import Ned2Emulator, emulator_command, recv_message, send_message

pytestmark = pytest.mark.slow  # subprocesses, emulators or the rehearsal: not in the quick loop


@pytest.fixture
def emulator():
    with Ned2Emulator(port=0, state_port=0, time_scale=0, fault_injection=True) as emu:
        yield emu


def _raw_request(port, data: bytes, pause_s: float = 0.0, split: int | None = None, timeout=5.0):
    """Send raw bytes (optionally in two pieces, ``pause_s`` apart) and read one reply, or None."""
    with socket.create_connection(("127.0.0.1", port), timeout=timeout) as s:
        if split is None:
            s.sendall(data)
        else:
            s.sendall(data[:split])
            time.sleep(pause_s)
            s.sendall(data[split:])
        try:
            return recv_message(s)
        except (socket.timeout, ConnectionError, ValueError):
            return None


def _packet(obj_or_bytes) -> bytes:
    body = obj_or_bytes if isinstance(obj_or_bytes, bytes) else json.dumps(obj_or_bytes).encode()
    return struct.pack("<H", len(body)) + body


def _pyniryo_still_works(emu):
    pytest.importorskip("pyniryo")
    from bridge.links.pyniryo_link import PyNiryoLink

    link = PyNiryoLink("127.0.0.1", emu.port, call_timeout_s=5, connect_timeout_s=5)
    link.connect()
    try:
        q = link.joints()
        assert q.shape == (6,) and np.all(np.isfinite(q))
    finally:
        link.close()


@pytest.mark.parametrize("data, says", [
    (b"\x04\x00\xff\xfe\xfd\xfc", "not UTF-8"),  # a length header and invalid UTF-8 (6 bytes)
    (_packet([1, 2, 3]), "not an object"),
    (_packet("just a string"), "not an object"),
    (_packet(b"{not json"), "not JSON"),
    (_packet({"command": 7, "param_list": []}), "string 'command'"),
    (_packet({"command": "MOVE", "param_list": "x"}), "list 'param_list'"),
    (_packet({"command": "__init__", "param_list": []}), "Unknown command"),
    (_packet({"command": "MOVE", "param_list": [{"obj_type": "JOINTS", "joint_0": "a"}]}), "6 finite"),
    (_packet({"command": "SET_ARM_MAX_VELOCITY", "param_list": ["fast"]}), "must be a whole number 1..200"),
    (_packet({"command": "SET_ARM_MAX_VELOCITY", "param_list": [1e-9]}), "must be a whole number 1..200"),
    (_packet({"command": "MOVE_JOINTS", "param_list": [[[[[[0]]]]]] * 6}), "joint targets must be 6 finite"),
    (b"\x10\x27" + b"[" * 9999 + b"]", "nested too deeply"),
    (_packet({"command": "EMULATOR_STALL", "param_list": [-3]}), "between 0 and 600"),
])
def test_malformed_requests_get_a_ko_and_the_server_goes_on(emulator, data, says):
    reply = _raw_request(emulator.port, data)
    assert reply["status"] == "KO" and says in reply["message"], reply
    _pyniryo_still_works(emulator)


def test_broken_framing_closes_only_that_connection(emulator):
    with socket.create_connection(("127.0.0.1", emulator.port), timeout=5) as s:
        s.sendall(b"\xff\xff" + b"x" * 100)  # promises 65535 bytes, sends 100, then goes away
    with socket.create_connection(("127.0.0.1", emulator.port), timeout=5) as s:
        s.sendall(b"\x01")  # half a header
    _pyniryo_still_works(emulator)


def test_an_idle_client_blocks_nobody(emulator):
    idle = socket.create_connection(("127.0.0.1", emulator.port), timeout=5)
    try:
        _pyniryo_still_works(emulator)  # served while the idle client holds its connection
    finally:
        idle.close()


def test_hundreds_of_idle_connections_never_stop_the_server(emulator, monkeypatch):
    """Issue 35, item 13: ~900 idle connections held open killed the accept thread ("can't start new thread") for
    good. At most MAX_CLIENTS are served at once, the longest idle ones make room, and a thread that cannot start
    costs only its own connection."""
    from bridge.emulators.ned2 import MAX_CLIENTS

    idle = [socket.create_connection(("127.0.0.1", emulator.port), timeout=5) for _ in range(3 * MAX_CLIENTS)]
    try:
        _pyniryo_still_works(emulator)
        assert len(emulator._clients) <= MAX_CLIENTS
        spawn, failures = emulator._spawn, []

        def no_thread(*args):
            failures.append(args)
            raise RuntimeError("can't start new thread")

        monkeypatch.setattr(emulator, "_spawn", no_thread)
        socket.create_connection(("127.0.0.1", emulator.port), timeout=5).close()
        time.sleep(0.5)
        monkeypatch.setattr(emulator, "_spawn", spawn)
        assert failures and emulator._threads[0].is_alive()  # the accept thread lives on
        _pyniryo_still_works(emulator)
    finally:
        for s in idle:
            s.close()


def test_a_request_split_across_slow_reads_is_answered(emulator):
    reply = _raw_request(emulator.port, _packet({"command": "GET_JOINTS", "param_list": []}), pause_s=1.2, split=9)
    assert reply["status"] == "OK" and len(reply["list_ret_param"]) == 6


def test_two_clients_at_once_are_both_served(emulator):
    results = []

    def ask():
        results.append(_raw_request(emulator.port, _packet({"command": "GET_JOINTS", "param_list": []})))

    threads = [threading.Thread(target=ask) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=20)
    assert len(results) == 4 and all(r["status"] == "OK" for r in results)


def test_fault_commands_are_refused_unless_the_emulator_allows_them():
    """No client can stall or fault the arm for the others unless the emulator was started for tests."""
    with Ned2Emulator(port=0, time_scale=0) as emu:
        for command, params in (("EMULATOR_STALL", [30]), ("EMULATOR_RAISE_COLLISION", [])):
            with pytest.raises(RuntimeError, match="--fault-injection"):
                emulator_command("127.0.0.1", emu.port, command, *params)
        assert emu._stall_s == 0 and not emu.sim.collision_detected()
        _pyniryo_still_works(emu)


def test_after_a_collision_is_cleared_a_move_really_moves(emulator):
    port = emulator.port
    emulator_command("127.0.0.1", port, "EMULATOR_RAISE_COLLISION")
    q0 = emulator.sim.joints()
    target = q0 + [0.2, 0, 0, 0, 0, 0]
    reply = _move(port, target)
    assert reply["status"] == "KO" and "collision" in reply["message"]
    np.testing.assert_allclose(emulator.sim.joints(), q0, atol=1e-6)  # refused: nothing moved
    emulator_command("127.0.0.1", port, "CLEAR_COLLISION_DETECTED")
    assert _move(port, target)["status"] == "OK"
    assert abs(emulator.sim.joints()[0] - (q0[0] + 0.2)) < 0.01  # it moved


def _move(port, q, timeout=30):
    target = {"obj_type": "JOINTS", **{f"joint_{i}": float(v) for i, v in enumerate(q)}}
    return _raw_request(port, _packet({"command": "MOVE", "param_list": [target, "FALSE"]}), timeout=timeout)


def test_after_a_real_collision_is_cleared_a_move_away_really_moves(emulator):
    home = emulator.sim.joints()
    reply = _move(emulator.port, [0.093, -1.55, 0.456, 1.156, 0.434, 2.112])  # down into the table
    assert reply["status"] == "KO" and "collision" in reply["message"], reply
    assert emulator.sim.collision_detected() and emulator.sim._penetration() < 0  # stopped in contact
    emulator_command("127.0.0.1", emulator.port, "CLEAR_COLLISION_DETECTED")
    assert _move(emulator.port, home)["status"] == "OK"
    np.testing.assert_allclose(emulator.sim.joints(), home, atol=0.02)  # it came back out
    assert not emulator.sim.collision_detected()


def test_nan_or_out_of_range_joints_are_refused_in_learning_mode(emulator):
    port = emulator.port
    assert _raw_request(port, _packet({"command": "SET_LEARNING_MODE", "param_list": ["TRUE"]}))["status"] == "OK"
    for q in ([float("nan")] + [0.0] * 5, [9.0] + [0.0] * 5, ["0"] * 6, [0.0] * 5):
        body = json.dumps({"command": "EMULATOR_SET_JOINTS", "param_list": q}).encode()  # NaN as JSON's NaN
        reply = _raw_request(port, _packet(body))
        assert reply["status"] == "KO", q
    assert np.all(np.isfinite(emulator.sim.joints()))


def test_the_state_port_survives_clients_that_vanish(emulator):
    for _ in range(3):
        socket.create_connection(("127.0.0.1", emulator.state_port), timeout=5).close()
    from bridge.emulators.ned2 import read_state

    assert len(read_state("127.0.0.1", emulator.state_port)["joints"]) == 6


def test_send_message_round_trip():
    a, b = socket.socketpair()
    with a, b:
        send_message(a, {"command": "X", "param_list": [1]})
        assert recv_message(b) == {"command": "X", "param_list": [1]}


def test_after_niryos_own_home_pose_fields_and_park_need_no_manual_step(tmp_path):
    """A lab's day starts with pyniryo's ``move_to_home_pose()`` (the emulator, like public ned_ros, does not know
    MOVE_TO_HOME_POSE, so pyniryo moves to its fallback (0, 0.3, -1.3, 0, 0, 0)); from there the VectorMagnet
    sets five fields and parks, with no collision to clear first (docs/ned2.md section 6)."""
    pytest.importorskip("pyniryo")
    from pyniryo import NiryoRobot

    import magtwin
    from twin.bench.setup import Setup

    with Ned2Emulator(Setup(scene="confocal"), port=0, state_port=0, time_scale=0) as emu:
        robot = NiryoRobot(verbose=False)
        robot._NiryoRobot__port = emu.port
        robot.connect("127.0.0.1")
        try:
            robot.move_to_home_pose()
            np.testing.assert_allclose(robot.get_joints(), [0, 0.3, -1.3, 0, 0, 0], atol=2e-3)
            assert not emu.sim.collision_detected()
        finally:
            robot.close_connection()
        with magtwin.VectorMagnet(robot=f"127.0.0.1:{emu.port}", scene="confocal", log_dir=tmp_path / "log") as vm:
            for theta in (20, 35, 50, 65, 80):
                t = np.radians(theta)
                vm.set_field(5e-3 * np.array([np.sin(t), 0.3, np.cos(t)]) / np.hypot(1, 0.3))
            vm.park()
            np.testing.assert_allclose(vm.joints(), [0, 0.5, -1.25, 0, 0, 0], atol=5e-3)


def test_get_pose_answers_the_tool_links_pose_from_the_kinematics(emulator):
    """pyniryo's get_pose on the emulator: tool_link in base_link's frame. At q5 = -90 deg the flange points down
    and tool_link sits 48.2 mm x 9.25 mm from the joint-5 anchor (0.247, 0, 0.4198) turned by 90 deg about y
    (docs/ned2.md section 2): (0.256, 0, 0.372) m, tool x along -z."""
    pytest.importorskip("pyniryo")
    from pyniryo import JointsPosition, NiryoRobot
    from scipy.spatial.transform import Rotation

    robot = NiryoRobot(verbose=False)
    robot._NiryoRobot__port = emulator.port
    robot.connect("127.0.0.1")
    try:
        robot.move(JointsPosition(0.0, 0.0, 0.0, 0.0, -np.pi / 2, 0.0))
        pose = robot.get_pose()
    finally:
        robot.close_connection()
    np.testing.assert_allclose([pose.x, pose.y, pose.z], [0.247 + 0.00925, 0.0, 0.4198 - 0.0482], atol=2e-3)
    tool_x = Rotation.from_euler("xyz", [pose.roll, pose.pitch, pose.yaw]).as_matrix()[:, 0]
    np.testing.assert_allclose(tool_x, [0, 0, -1], atol=2e-3)
