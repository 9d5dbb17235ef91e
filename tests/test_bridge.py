"""The hardware bridge over loopback: the real pyniryo client against the emulated Ned2, the serial reader
against a pseudo-terminal, the safety gate, faults, crash safety and teach mode."""
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from bridge.emulator_hall import HallEmulator
from bridge.emulator_ned2 import Ned2Emulator
from bridge.hall import LineParser, SerialHall, SimHall
from bridge.robot import parse_bool
from bridge.run import LOG_NAME, execute_plan
from bridge.runlog import RunLog, read_records
from bridge.safety import SafetyGate, UnsafeMotion
from bridge.sim_robot import SimRobot
from twin import Setup, Twin
from twin.plans import load_plan
from twin.scan import grid, run_scan
from twin.sequence import plan_sequence

pytest.importorskip("pyniryo")


@pytest.fixture(scope="module")
def twin():
    return Twin()


@pytest.fixture(scope="module")
def plan20(twin, tmp_path_factory):
    scan = run_scan(twin, field_T=5e-3, alpha_y=grid(10, 80, 17.5, "alpha_y"), alpha_z=grid(10, 80, 17.5, "alpha_z"))
    plan = plan_sequence(twin, scan.points[:20] and scan)
    path = plan.save(tmp_path_factory.mktemp("plan") / "plan.json")
    data = load_plan(path)
    assert len(data["waypoints"]) - 1 >= 20
    return data


@pytest.fixture
def emulator():
    with Ned2Emulator(port=0, state_port=0, time_scale=0) as emu:
        yield emu


def _link(kind, emu=None, rosbridge=None):
    if kind == "sim":
        return SimRobot()
    if kind == "pyniryo2":
        from bridge.pyniryo2_link import PyNiryo2Link

        return PyNiryo2Link("127.0.0.1", rosbridge.port)
    from bridge.pyniryo_link import PyNiryoLink

    return PyNiryoLink("127.0.0.1", emu.port, call_timeout_s=5)


# --- the same backend suite for every backend ----------------------------------------------------------------

@pytest.mark.parametrize("kind", ["sim", "pyniryo", "pyniryo2"])
def test_backend_suite(kind, emulator):
    from bridge.emulator_rosbridge import RosbridgeEmulator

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
    with pytest.raises(Exception):
        parse_bool("maybe")


def test_sim_backend_takes_realistic_time_and_reports_holding_torque():
    robot = SimRobot(time_scale=1.0)
    t0 = time.perf_counter()
    robot.move_joints([0.6, 0.5, -1.25, 0, 0, 0], 1.0)  # 0.6 rad on joint 1 at 1.57 rad/s, 2 rad/s^2
    assert time.perf_counter() - t0 >= 0.6
    held = robot.holding_torques()
    assert held["holds"] and 0 < max(held["fraction"]) < 1


# --- Hall sensor ----------------------------------------------------------------------------------------------

def test_line_parser_reads_all_three_firmwares():
    p = LineParser()
    lines = ["Temperature is: 25.43°C", "Value X is: -0.65 mT", "Value Y is: 0.13 mT", "Value Z is: 1.30 mT",
             "1.5 ; -2.25 ; 3", "1234,0.1000,-0.2000,4.5000,25.0", "garbage ###", "12,abc,1,2"]
    samples = [s for s in (p.feed(l) for l in lines) if s is not None]
    np.testing.assert_allclose(samples, [[-0.65, 0.13, 1.30], [1.5, -2.25, 3.0], [0.1, -0.2, 4.5]])
    assert p.garbage == 2


def test_serial_reader_against_the_pty_emulator(twin):
    robot = SimRobot()
    with HallEmulator(twin, robot.joints, rate_hz=400) as emu:
        hall = SerialHall(emu.device, timeout_s=3)
        original = hall._port.reset_input_buffer if hall.read(1) else None  # open the port first
        hall._port.reset_input_buffer = lambda: (original(), emu.inject(["noise line", "\x00\x01 junk",
                                                                          "Value X is: oops"]))
        r = hall.read(32)  # garbage arrives among the fresh samples
        truth = twin.state(robot.joints()).B_sensor
        assert np.all(np.abs(r.B_T - truth) < 4 * 0.1e-3 / np.sqrt(32) + 0.13e-3)
        assert r.garbage_lines >= 2
        hall.close()


def test_sim_hall_saturates_and_quantises(twin):
    robot = SimRobot()
    hall = SimHall(twin, robot)
    r = hall.read(16)
    assert not r.saturated
    np.testing.assert_allclose(r.B_T * 16 / 0.13e-3, np.round(r.B_T * 16 / 0.13e-3), atol=1e-6)


# --- end to end over loopback ---------------------------------------------------------------------------------

def test_run_20_waypoints_with_pyniryo_and_serial_hall(twin, plan20, emulator, tmp_path):
    from bridge.pyniryo_link import PyNiryoLink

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
    assert len(emulator.moves) == sum(len(s["q_rad"]) - 1 for s in plan20["segments"])


def _free_ports(n):
    import socket

    socks = [socket.socket() for _ in range(n)]
    for s_ in socks:
        s_.bind(("127.0.0.1", 0))
    ports = [s_.getsockname()[1] for s_ in socks]
    for s_ in socks:
        s_.close()
    return ports


def test_emulator_port_in_use_is_one_clear_line():
    import socket

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        p = subprocess.run([sys.executable, "-m", "magtwin", "emulate", "ned2", "--port", str(port), "--rosbridge-port",
                            "0"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and f"127.0.0.1:{port}" in p.stderr and len(p.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("client", ["pyniryo", "pyniryo2"])
def test_cli_emulators_and_run(twin, plan20, tmp_path, client):
    """magtwin emulate ned2 + magtwin emulate hall + magtwin run, as separate processes, with either client."""
    plan_path = tmp_path / "plan.json"
    plan_path.write_text(json.dumps(plan20))
    tcp, state, ros = _free_ports(3)
    ned2 = subprocess.Popen([sys.executable, "-m", "magtwin", "emulate", "ned2", "--port", str(tcp), "--state-port",
                             str(state), "--rosbridge-port", str(ros), "--time-scale", "0"], stdout=subprocess.PIPE,
                            text=True)
    link = tmp_path / "hall-tty"
    hall = subprocess.Popen([sys.executable, "-m", "magtwin", "emulate", "hall", "--robot-state", f"127.0.0.1:{state}",
                             "--link", str(link)], stdout=subprocess.PIPE, text=True)
    try:
        assert f"pyniryo TCP on 127.0.0.1:{tcp}" in ned2.stdout.readline()
        assert "2GO kit on" in hall.stdout.readline()
        robot = f"127.0.0.1:{tcp}" if client == "pyniryo" else f"127.0.0.1:{ros}"
        p = subprocess.run([sys.executable, "-m", "magtwin", "run", str(plan_path), "--robot", robot, "--client",
                            client, "--hall", str(link), "--out", str(tmp_path / "run")], capture_output=True,
                           text=True, timeout=600)
        assert p.returncode == 0, p.stderr
        assert f"{len(plan20['waypoints']) - 1} of {len(plan20['waypoints']) - 1} waypoints done" in p.stdout
        recs = [r for r in read_records(tmp_path / "run" / LOG_NAME) if r["type"] == "waypoint"]
        for r in recs:  # measured vs predicted within the noise model (8-sample means, LSB) and servo sag
            assert np.all(np.abs(np.array(r["B_meas_mT"]) - np.array(r["B_pred_mT"])) < 4 * 0.1 / np.sqrt(8) + 0.18)
    finally:
        for proc in (hall, ned2):
            proc.send_signal(signal.SIGINT)
            proc.wait(timeout=20)
    assert ned2.returncode == 0 and hall.returncode == 0  # clean stop on Ctrl-C


# --- safety ---------------------------------------------------------------------------------------------------

def _bad_plans(plan, twin):
    """>= 50 broken variants of a good plan, each with the reason the gate must give."""
    rng = np.random.default_rng(0)
    bad = []
    hi = twin.joint_range[:, 1]
    for k in range(12):  # out-of-limit joints
        p = json.loads(json.dumps(plan))
        seg = p["segments"][k % 3]  # early segments: less motion to simulate before the bad one
        out = list(seg["q_rad"][0])
        out[k % 6] = float(hi[k % 6] + 0.05)  # a via-point just past a joint limit
        seg["q_rad"].insert(1, out)
        bad.append((p, seg["to"], "outside"))
    for k in range(12):  # NaN
        p = json.loads(json.dumps(plan))
        seg = p["segments"][k % 3]  # early segments: less motion to simulate before the bad one
        nan = list(seg["q_rad"][0])
        nan[k % 6] = float("nan")
        seg["q_rad"].insert(1, nan)
        bad.append((p, seg["to"], "NaN"))
    for k in range(14):  # huge steps
        p = json.loads(json.dumps(plan))
        seg = p["segments"][k % 3]  # early segments: less motion to simulate before the bad one
        mid = twin.joint_range.mean(axis=1)
        jump = [v + (0.8 * (1 if v <= mid[j] else -1) if j == k % 6 else 0)  # inward, so it stays in range
                for j, v in enumerate(seg["q_rad"][0])]
        seg["q_rad"] = [seg["q_rad"][0], jump, seg["q_rad"][-1]]
        bad.append((p, seg["to"], "in one step"))
    for k in range(4):  # a segment that does not end at its waypoint
        p = json.loads(json.dumps(plan))
        seg = p["segments"][k]
        seg["q_rad"] = seg["q_rad"][:-1]
        bad.append((p, seg["to"], "does not end at the waypoint"))
    for k in range(12):  # paths through the table
        p = json.loads(json.dumps(plan))
        seg = p["segments"][k % 3]  # early segments: less motion to simulate before the bad one
        start = np.array(seg["q_rad"][0])
        down = start + [0, -0.25, 0, 0, 0, 0]
        seg["q_rad"] = [start.tolist()] + [(start + s * (down - start)).tolist() for s in (0.5, 1.0)] * 1
        for _ in range(6):
            down = down + [0, -0.25, 0.0, 0, 0, 0]
            seg["q_rad"].append(np.clip(down, *twin.joint_range.T).tolist())
        bad.append((p, seg["to"], None))  # collision, or the limit of joint 2: refused either way
    return bad


def test_gate_refuses_bad_plans_before_any_motion(twin, plan20, tmp_path):
    bad = _bad_plans(plan20, twin)
    assert len(bad) >= 50
    for k, (plan, bad_waypoint, says) in enumerate(bad):
        robot = SimRobot()
        sent = []
        original = robot.move_joints
        robot.move_joints = lambda q, speed=1.0, _o=original: (sent.append(np.array(q)), _o(q, speed))
        result = execute_plan(plan, twin, robot, SimHall(twin, robot), tmp_path / f"bad{k}")
        assert result.stopped, k
        assert says is None or says in result.stopped, (k, result.stopped)
        # nothing of the invalid segment was sent: every command sent belongs to a completed, valid segment
        valid = sum(len(s["q_rad"]) - 1 for s in plan["segments"] if s["to"] < bad_waypoint)
        assert len(sent) <= valid, (k, len(sent), valid)
        stop = read_records(tmp_path / f"bad{k}" / LOG_NAME)[-1]
        assert stop["type"] == "stop" and stop["reason"] == result.stopped


def test_plan_for_another_setup_is_refused(plan20, tmp_path):
    from twin.plans import PlanError

    other = Twin(Setup(scene="confocal"))
    robot = SimRobot(other.setup)
    with pytest.raises(PlanError, match="another scene"):
        execute_plan(plan20, other, robot, SimHall(other, robot), tmp_path / "r")
    assert not (tmp_path / "r" / LOG_NAME).exists()


def test_gate_speed_cap_and_shapes(twin):
    gate = SafetyGate(twin)
    q = np.array([0, 0.5, -1.25, 0, 0, 0])
    with pytest.raises(UnsafeMotion, match="velocity cap"):
        gate.check(q, [q], speed=0.9)
    with pytest.raises(UnsafeMotion, match="6 joints"):
        gate.check(q, [[0, 0, 0]], speed=0.3)
    assert gate.refused == 2


# --- faults, crash safety, resume -----------------------------------------------------------------------------

def test_faults_stop_safely_and_resume_completes(twin, plan20, tmp_path):
    from bridge.pyniryo_link import PyNiryoLink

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
        assert r.stopped and "collision flag" in r.stopped and r.completed == 3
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
        emu.sim.data.qpos[emu.sim._adr] = emu.sim.joints()  # the arm stays where the faults left it
        r = execute_plan(plan20, twin, link, SimHall(twin, emu.sim), tmp_path / "run", resume=True)
        link.close()
    assert r.stopped is None and r.completed == r.total
    recs = read_records(tmp_path / "run" / LOG_NAME)
    indices = [x["index"] for x in recs if x["type"] == "waypoint"]
    assert sorted(indices) == list(range(1, r.total + 1)) and len(indices) == r.total
    assert [x["type"] for x in recs].count("stop") == 4


def test_kill_9_mid_run_leaves_an_intact_log_and_resume_completes(plan20, tmp_path):
    plan_path = tmp_path / "plan.json"
    plan_path.write_text(json.dumps(plan20))
    run_dir = tmp_path / "run"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "magtwin", "run", str(plan_path), "--out", str(run_dir)], env=env)
    log = run_dir / LOG_NAME
    deadline = time.time() + 120
    while time.time() < deadline:
        if log.exists() and sum(1 for r in read_records(log) if r["type"] == "waypoint") >= 3:
            break
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    before = read_records(log)
    assert sum(r["type"] == "waypoint" for r in before) >= 3
    text = log.read_text()
    for line in text.splitlines()[: len(before)]:
        json.loads(line)  # every complete line parses
    p = subprocess.run([sys.executable, "-m", "magtwin", "run", str(plan_path), "--out", str(run_dir), "--resume"],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    done = [r["index"] for r in read_records(log) if r["type"] == "waypoint"]
    assert sorted(set(done)) == list(range(1, len(plan20["waypoints"]))) and len(done) == len(set(done))


def test_runlog_ignores_a_torn_last_line(tmp_path):
    path = tmp_path / "run.jsonl"
    with RunLog(path) as log:
        log.append({"type": "waypoint", "index": 1})
    with open(path, "a") as fh:
        fh.write('{"type": "waypoint", "ind')  # a crash mid-write
    assert [r["index"] for r in read_records(path)] == [1]
    with RunLog(path) as log:  # appending repairs the tear first
        log.append({"type": "waypoint", "index": 2})
    assert [r["index"] for r in read_records(path)] == [1, 2]


# --- teach mode -----------------------------------------------------------------------------------------------

def test_teach_through_the_emulator(twin, tmp_path):
    from bridge.pyniryo_link import PyNiryoLink
    from bridge.teach import TeachSession

    with Ned2Emulator(port=0, time_scale=0) as emu:
        link = PyNiryoLink("127.0.0.1", emu.port)
        link.connect()
        session = TeachSession(twin, link, SimHall(twin, emu.sim))
        session.start()
        assert link.learning_mode()
        taught = [np.array([0.2, -0.3, -0.5, 0.1, 0.9, 0.0]), np.array([0.5, -0.2, -0.6, -0.3, 0.8, 0.4])]
        for q in taught:
            emu.sim.set_joints_by_hand(q)  # the hand moves the arm (emulator side)
            state = session.poll()
            np.testing.assert_allclose(state["q"], q, atol=1e-9)  # the twin follows
            rec = session.record()
            np.testing.assert_allclose(rec["q"], q, atol=2e-3)  # recorded pose = the emulated arm's pose
            assert link.learning_mode()  # back to hand-guiding
        plan_path, data_path = session.finish(tmp_path)
        link.close()
    plan = load_plan(plan_path)
    np.testing.assert_allclose(plan["waypoints"][-1]["q_rad"], taught[-1], atol=2e-3)
    assert data_path.read_text().splitlines()[0].startswith("q1,q2")
