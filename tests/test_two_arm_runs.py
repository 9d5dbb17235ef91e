"""Plans for two arms and their runs: one arm at a time with the other as an obstacle, validated whole before the
first command, a fault on either arm stopping both, and what each emulated arm really did never within the
margin of the other arm or the scene."""
from __future__ import annotations

import json
import signal
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from processes import MAGTWIN, free_ports

from bridge.connect import connect_robot
from bridge.hall import ArmsSimHall
from bridge.runs.arms_run import execute_arms_plan
from bridge.runs.log import LOG_NAME, read_records
from twin.bench.setup_file import SetupOptions, build_setup
from twin.core.errors import MagtwinError
from twin.model.arms import ArmChecker, Arms
from twin.planning.arms_plans import ArmsPlan
from twin.planning.arms_sequence import ArmsStop, plan_arms_sequence
from twin.planning.paths import densify
from twin.planning.plans import PlanError

ROOT = Path(__file__).resolve().parents[1]
TWO_ARMS = ROOT / "examples" / "two_arms_free.toml"


@pytest.fixture(scope="module")
def arms():
    return Arms(build_setup(SetupOptions(setup_file=str(TWO_ARMS)))[0])


@pytest.fixture(scope="module")
def plan(arms):
    """Three two-arm uniform designs (10 mT) chained into a plan."""
    from twin.design.two_arms import TwoArmDesigner
    from twin.field.targets import direction

    designer = TwoArmDesigner(arms, 1e-3)
    stops = []
    for ay, az in ((0, 0), (45, 45), (0, 90)):
        d = designer.design(10e-3 * direction(np.radians(ay), np.radians(az)))
        assert d.within_tolerance, d.reason
        stops.append(ArmsStop(f"ay={ay} az={az}", d.q, {"B_target_mT": (d.B_target * 1e3).tolist()}, d.B_target))
    return plan_arms_sequence(arms, stops)


def test_every_move_is_one_arm_clear_of_the_scene_and_of_the_other_arm_held_still(arms, plan):
    assert plan.n_targets == 3 and not plan.skipped
    for k, w in enumerate(plan.waypoints[1:], start=1):
        q = [row.copy() for row in plan.waypoints[k - 1].q]
        assert w.moves
        for m in w.moves:
            checker = ArmChecker(arms, m.arm, q)
            assert all(checker.is_free(x) for x in densify(m.q, 0.01))
            assert np.max(np.abs(np.diff(m.q, axis=0))) <= 0.25 + 1e-9
            q[m.arm] = m.q[-1]
        np.testing.assert_allclose(np.array(q), w.q)


def test_an_arms_plan_round_trips_and_refuses_an_edit(plan, tmp_path):
    path = plan.save(tmp_path / "plan.json")
    again = ArmsPlan.load(path)
    assert again.content_sha256 == plan.content_sha256 and again.n_targets == plan.n_targets
    data = json.loads(path.read_text())
    data["waypoints"][1]["moves"][0]["q_rad"][-1][0] += 0.1
    path.write_text(json.dumps(data))
    with pytest.raises(PlanError, match="does not match its content_sha256"):
        ArmsPlan.load(path)


def test_a_plan_for_another_bench_is_refused_before_anything_moves(plan, tmp_path):
    text = TWO_ARMS.read_text().replace("700.0, 0.0, 0.0, 0.0, 0.0, 180.0", "720.0, 0.0, 0.0, 0.0, 0.0, 180.0") \
        .replace('tool = "magnet_flipped.toml"', f'tool = "{TWO_ARMS.parent / "magnet_flipped.toml"}"')
    (tmp_path / "moved.toml").write_text(text)
    moved = Arms(build_setup(SetupOptions(setup_file=str(tmp_path / "moved.toml")))[0])
    robots = [connect_robot("sim", setup=t.setup) for t in moved.twins]
    with pytest.raises(PlanError, match="arm b: plan was made for another robot base pose"):
        execute_arms_plan(plan, moved, robots, None, tmp_path / "run")
    assert not (tmp_path / "run" / LOG_NAME).exists()


def test_the_plan_runs_on_two_simulated_arms(arms, plan, tmp_path):
    robots = [connect_robot("sim", setup=t.setup) for t in arms.twins]
    result = execute_arms_plan(plan, arms, robots, ArmsSimHall(arms, robots), tmp_path / "run")
    assert result.stopped is None and result.completed == plan.n_targets
    recs = [r for r in read_records(result.log) if r["type"] == "waypoint"]
    for r, w in zip(recs, plan.waypoints[1:]):
        assert np.max(np.abs(np.array(r["q_meas"]) - w.q)) < 0.02
        assert np.linalg.norm(np.array(r["B_meas_mT"]) - np.array(r["B_expected_mT"])) < 0.5


class FailingLink:
    """A link that raises on its n-th move, and remembers whether it was stopped."""

    def __init__(self, inner, fail_on: int):
        self.inner, self.fail_on, self.moves, self.stopped = inner, fail_on, 0, False
        self.name = inner.name

    def move_joints(self, q, speed):
        self.moves += 1
        if self.moves == self.fail_on:
            from bridge.links.robot import RobotError

            raise RobotError("a servo overloaded")
        return self.inner.move_joints(q, speed)

    def stop(self):
        self.stopped = True
        self.inner.stop()

    def __getattr__(self, name):
        return getattr(self.inner, name)


def test_a_fault_on_one_arm_stops_both(arms, plan, tmp_path):
    robots = [connect_robot("sim", setup=t.setup) for t in arms.twins]
    links = [FailingLink(robots[0], 10**9), FailingLink(robots[1], 2)]
    result = execute_arms_plan(plan, arms, links, None, tmp_path / "run")
    assert result.stopped and "a servo overloaded" in result.stopped
    assert all(link.stopped for link in links)
    assert read_records(result.log)[-1]["type"] == "stop"


def test_an_arm_moved_by_hand_stops_the_run_before_the_other_moves_into_it(arms, plan, tmp_path):
    robots = [connect_robot("sim", setup=t.setup) for t in arms.twins]
    first = plan.waypoints[1].moves[0]
    other = 1 - first.arm
    robots[other].move_joints(robots[other].joints() + [0.2, 0, 0, 0, 0, 0], 0.3)
    with pytest.raises(MagtwinError):
        raise_if_stopped(execute_arms_plan(plan, arms, robots, None, tmp_path / "run"))


def raise_if_stopped(result):
    if result.stopped:
        raise MagtwinError(result.stopped)


@pytest.mark.slow
def test_two_emulated_ned2_run_the_plan_and_never_come_within_the_margin(arms, plan, tmp_path):
    """Two ``magtwin emulate ned2`` and one ``emulate hall`` seeing both, as separate processes; each arm's state
    port sampled through the run: every sample pair clear of the scene and of each other."""
    plan_path = plan.save(tmp_path / "plan.json")
    tcp_a, state_a, tcp_b, state_b = free_ports(4)
    emulators = [subprocess.Popen([*MAGTWIN, "emulate", "ned2", "--setup", str(TWO_ARMS), "--arm", arm, "--port",
                                   str(tcp), "--state-port", str(state), "--rosbridge-port", "0", "--time-scale", "0.25"],
                                  stdout=subprocess.PIPE, text=True)
                 for arm, tcp, state in (("a", tcp_a, state_a), ("b", tcp_b, state_b))]
    link = tmp_path / "hall-tty"
    hall = subprocess.Popen([*MAGTWIN, "emulate", "hall", "--setup", str(TWO_ARMS), "--robot-state",
                             f"127.0.0.1:{state_a}", "--robot-state", f"127.0.0.1:{state_b}", "--link", str(link)],
                            stdout=subprocess.PIPE, text=True)
    samples, done = [], threading.Event()

    def sample():
        from bridge.emulators.ned2 import read_state

        while not done.is_set():
            try:
                samples.append([read_state("127.0.0.1", p)["joints"] for p in (state_a, state_b)])
            except OSError:
                pass
            time.sleep(0.005)

    try:
        for e in emulators:
            assert "pyniryo TCP on" in e.stdout.readline()
        assert "field for the arms at" in hall.stdout.readline()
        sampler = threading.Thread(target=sample, daemon=True)
        sampler.start()
        p = subprocess.run([*MAGTWIN, "run", str(plan_path), "--robot", f"127.0.0.1:{tcp_a}", "--robot",
                            f"127.0.0.1:{tcp_b}", "--hall", str(link), "--out", str(tmp_path / "run")],
                           capture_output=True, text=True, timeout=600)
        done.set()
        sampler.join(5)
        assert p.returncode == 0, p.stderr
        assert f"{plan.n_targets} of {plan.n_targets} waypoints done by 2 arms" in p.stdout
    finally:
        done.set()
        for proc in (hall, *emulators):
            proc.send_signal(signal.SIGINT)
            proc.wait(timeout=20)
    q = np.array(samples, float)
    assert len(q) > 50 and np.ptp(q[:, 0], axis=0).max() > 0.1 and np.ptp(q[:, 1], axis=0).max() > 0.1  # both moved
    own = [ArmChecker(arms, i, [q[0, 0], q[0, 1]]).own for i in range(2)]
    for qa, qb in q:
        assert arms.between.clear([qa, qb])
        assert own[0].is_free(qa) and own[1].is_free(qb)
    recs = [r for r in read_records(tmp_path / "run" / LOG_NAME) if r["type"] == "waypoint"]
    for r in recs:  # the emulated Hall sees both magnets: measured against the sum within noise and sag
        assert np.linalg.norm(np.array(r["B_meas_mT"]) - np.array(r["B_expected_mT"])) < 0.5


def test_vector_magnet_of_two_arms_sets_a_uniform_field_and_a_gradient(tmp_path):
    import magtwin
    from twin.design.two_arms import along

    with magtwin.VectorMagnet(robots=["sim", "sim"], setup=str(TWO_ARMS), log_dir=tmp_path / "s") as vm:
        r = vm.set_field([10e-3, 0.0, 0.0])
        assert np.linalg.norm(r.B_predicted_T - r.B_target_T) < 0.05e-3
        assert r.spread.spread_T[0] < 0.02e-3  # one magnet alone: about 0.24 mT over the 1 mm sample
        assert np.linalg.norm(r.B_measured_T - r.B_predicted_T) < 0.3e-3  # Hall noise, LSB and the emulated gains
        g = vm.set_field([5e-3, 0.0, 0.0], gradient_T_per_m=1.0, gradient_direction=[1, 0, 0])
        assert along(g.B_predicted_T[None], g.gradient_T_per_m[None], np.array([1.0, 0, 0]))[0] == pytest.approx(1.0,
                                                                                                               rel=0.1)
        assert all(load.ok for load in g.loads)
    kinds = [r["type"] for r in read_records(tmp_path / "s" / LOG_NAME)]
    assert kinds[0] == "start" and kinds.count("field_request") == 2 and kinds[-1] == "close"
    with pytest.raises(MagtwinError, match="closed"):
        vm.set_field([10e-3, 0.0, 0.0])


def test_vector_magnet_of_two_arms_needs_one_robot_per_arm(tmp_path):
    import magtwin

    with pytest.raises(MagtwinError, match="one per arm of the setup"):
        magtwin.VectorMagnet(robots=["sim"], setup=str(TWO_ARMS), log_dir=tmp_path / "s")
    with pytest.raises(MagtwinError, match="needs setup= a setup of several arms"):
        magtwin.VectorMagnet(robots=["sim", "sim"], log_dir=tmp_path / "t")


def test_a_stopped_arms_run_resumes_only_with_its_plan(arms, plan, tmp_path):
    robots = [connect_robot("sim", setup=t.setup) for t in arms.twins]
    links = [FailingLink(robots[0], 10**9), FailingLink(robots[1], 3)]
    first = execute_arms_plan(plan, arms, links, None, tmp_path / "run")
    assert first.stopped and first.completed < plan.n_targets
    with pytest.raises(MagtwinError):  # a new run never writes over the log
        execute_arms_plan(plan, arms, robots, None, tmp_path / "run")
    # the arms are where the stop left them: put them at the last completed waypoint, as a user would
    at = plan.waypoints[first.completed].q
    for r, q in zip(robots, at):
        r.move_joints(q, 0.3)
    again = execute_arms_plan(plan, arms, robots, None, tmp_path / "run", resume=True)
    assert again.stopped is None and again.completed == plan.n_targets
    kinds = [r["type"] for r in read_records(again.log)]
    assert kinds.count("start") == 1 and kinds.count("resume") == 1 and kinds[-1] == "done"
    other = plan_arms_sequence(arms, [ArmsStop("home again", [t.robot.home_rad for t in arms.twins], None, None)])
    with pytest.raises(MagtwinError):  # a log resumes only with the plan it was made for
        execute_arms_plan(other, arms, robots, None, tmp_path / "run", resume=True)
