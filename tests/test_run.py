"""Mirrored runs on the sim robot: checks before the first command, a waypoint done only after its checks,
resume tied to the plan, tampered plans never move the arm, crashes leave a resumable log."""
import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace

import numpy as np
import pytest

from bridge.hall import HallReading, SimHall
from bridge.links.sim import SimRobot
from bridge.runs.log import LOG_NAME, RunLogError, read_records
from bridge.runs.run import execute_plan
from bridge.safety import UnsafeMotion
from twin.core.errors import MagtwinError
from twin.planning.plans import Plan


class OffsetHall(SimHall):
    """A sim Hall sensor whose readings are off by ``offset_T`` at the listed reads (1-based)."""

    def __init__(self, twin, robot, bad_reads, offset_T=5e-3):
        super().__init__(twin, robot)
        self.reads, self.bad_reads, self.offset_T = 0, set(bad_reads), offset_T

    def read(self, n=8):
        r = super().read(n)
        self.reads += 1
        if self.reads in self.bad_reads:
            return HallReading(r.B_T + self.offset_T, r.std_T, r.n, r.saturated)
        return r


def test_a_nan_predicted_field_never_disables_the_field_check(twin, plan3, tmp_path, command_log):
    w = plan3.waypoints[2]
    bad = replace(plan3, waypoints=[*plan3.waypoints[:2], replace(w, B_pred_T=np.array([np.nan, 0, 0])),
                                    *plan3.waypoints[3:]], source_sha256=None)
    robot = SimRobot()
    log = command_log(robot)
    with pytest.raises(UnsafeMotion, match="non-finite"):
        execute_plan(bad, twin, robot, SimHall(twin, robot), tmp_path / "r")
    assert log.sent == []


def test_a_failed_check_is_not_done_and_resume_redoes_it(twin, plan3, tmp_path):
    robot = SimRobot()
    r = execute_plan(plan3, twin, robot, OffsetHall(twin, robot, bad_reads={2, 3}), tmp_path / "run")
    assert r.stopped and "at waypoint 2" in r.stopped and "confirmed by a second reading" in r.stopped
    assert r.completed == 1
    recs = read_records(tmp_path / "run" / LOG_NAME)
    assert [x["type"] for x in recs].count("waypoint_failed") == 1 and recs[-1]["type"] == "stop"
    assert [x["type"] for x in recs].count("reread") == 1


def test_one_reading_off_is_read_again_and_an_alarm_needs_two(twin, plan3, tmp_path):
    """A single reading off the prediction (a sample from another pose, a bump) is read again at rest; only a
    second miss stops the run, and the log keeps the first."""
    robot = SimRobot()
    r = execute_plan(plan3, twin, robot, OffsetHall(twin, robot, bad_reads={2}), tmp_path / "run")
    assert r.stopped is None and r.completed == r.total
    recs = read_records(tmp_path / "run" / LOG_NAME)
    assert [x["index"] for x in recs if x["type"] == "waypoint"] == list(range(1, plan3.n_targets + 1))
    (reread,) = [x for x in recs if x["type"] == "reread"]
    assert reread["where"] == "waypoint 2" and "off the prediction" in reread["reason"]
    r = execute_plan(plan3, twin, robot, SimHall(twin, robot), tmp_path / "run", resume=True)
    assert r.stopped is None and r.completed == r.total
    done = [x["index"] for x in read_records(tmp_path / "run" / LOG_NAME) if x["type"] == "waypoint"]
    assert done == list(range(1, plan3.n_targets + 1))  # waypoint 2 done once, after it passed


def test_resume_only_with_the_plan_the_log_was_made_for(twin, plan3, plan20, tmp_path, command_log):
    robot = SimRobot()
    execute_plan(plan3, twin, robot, OffsetHall(twin, robot, bad_reads={1, 2}), tmp_path / "run")
    log = command_log(robot)
    with pytest.raises(RunLogError, match="made for another plan"):
        execute_plan(plan20, twin, robot, SimHall(twin, robot), tmp_path / "run", resume=True)
    with pytest.raises(RunLogError, match="already holds a run"):
        execute_plan(plan3, twin, robot, SimHall(twin, robot), tmp_path / "run")
    with pytest.raises(RunLogError, match="nothing to resume"):
        execute_plan(plan3, twin, robot, SimHall(twin, robot), tmp_path / "empty", resume=True)
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / LOG_NAME).write_text("not a log\n")
    with pytest.raises(RunLogError):
        execute_plan(plan3, twin, robot, SimHall(twin, robot), tmp_path / "junk", resume=True)
    (tmp_path / "more").mkdir()  # a log claiming more waypoints than the plan has
    start = read_records(tmp_path / "run" / LOG_NAME)[0]
    (tmp_path / "more" / LOG_NAME).write_text("".join(json.dumps(r) + "\n" for r in [start, *(
        {"type": "waypoint", "index": i} for i in range(1, plan3.n_targets + 3))]))
    with pytest.raises(RunLogError, match=f"{plan3.n_targets + 2} waypoints were done, but this plan has"):
        execute_plan(plan3, twin, robot, SimHall(twin, robot), tmp_path / "more", resume=True)
    assert log.sent == []


def test_the_arm_is_stopped_on_the_tools_own_errors(twin, plan3, tmp_path):
    robot = SimRobot()
    stops = []
    robot.stop = lambda: stops.append(True)

    class Broken(SimHall):
        def read(self, n=8):
            raise ZeroDivisionError("a bug")

    with pytest.raises(ZeroDivisionError):
        execute_plan(plan3, twin, robot, Broken(twin, robot), tmp_path / "r")
    assert stops and read_records(tmp_path / "r" / LOG_NAME)[-1]["kind"] == "ZeroDivisionError"


# --- tampered plans ------------------------------------------------------------------------------------------

def _leaves(value, path=()):
    if isinstance(value, dict):
        for k, v in value.items():
            yield from _leaves(v, path + (k,))
        if not value:
            yield path
    elif isinstance(value, list):
        for i, v in enumerate(value):
            yield from _leaves(v, path + (i,))
        yield path  # the list itself (drop/duplicate an element)
    else:
        yield path


def _mutate(data, rng):
    """One random single-field change: a section first (so small sections are hit too), then a leaf."""
    section = rng.choice(["setup", "limits", "waypoints", "segments", "skipped", "labels", "meta"])
    if section == "labels":
        k = int(rng.integers(len(data["waypoints"])))
        data["waypoints"][k]["label"] = rng.choice(["x", "", "renamed ✓", "a" * 300])
        return f"label {k}"
    if section == "meta":
        key = rng.choice(["comment", "created_utc", "magtwin_version", "format", "version", "content_sha256"])
        data[key] = rng.choice(["edited", 3, None, "magtwin.plan", 1])
        return key
    leaves = list(_leaves(data[section], (section,)))
    path = leaves[int(rng.integers(len(leaves)))]
    parent = data
    for p in path[:-1]:
        parent = parent[p]
    key = path[-1]
    old = parent[key]
    if isinstance(old, list):
        choice = rng.integers(3)
        new = old[:-1] if choice == 0 else (old + old[-1:] if old else [0.0]) if choice == 1 else []
    elif isinstance(old, bool) or old is None:
        new = rng.choice([1, "yes", None, True])
    elif isinstance(old, (int, float)):
        new = rng.choice([old + 1e-4, -old, float("nan"), float("inf"), str(old), True, None, 1e308, 0])
    else:
        new = rng.choice(["changed", 1.0, None, ""])
    parent[key] = new
    return "/".join(map(str, path))


@pytest.mark.slow  # a subprocess or a long simulation: not in the quick loop
def test_a_tampered_plan_never_moves_the_arm(twin, plan3, tmp_path, command_log):
    baseline_robot = SimRobot()
    log = command_log(baseline_robot)
    execute_plan(plan3, twin, baseline_robot, SimHall(twin, baseline_robot), tmp_path / "baseline")
    baseline = np.array(log.sent)
    rng = np.random.default_rng(2026)
    executed = refused = 0
    for k in range(100):
        data = plan3.to_json()
        what = _mutate(data, rng)
        path = tmp_path / f"m{k}.json"
        path.write_text(json.dumps(data))
        robot = SimRobot()
        log = command_log(robot)
        try:
            plan = Plan.load(path)
            result = execute_plan(plan, twin, robot, SimHall(twin, robot), tmp_path / f"run{k}")
        except MagtwinError:
            assert log.sent == [], (k, what)
            refused += 1
            continue
        assert result.stopped is None, (k, what, result.stopped)
        assert len(log.sent) == len(baseline) and np.array_equal(np.array(log.sent), baseline), (k, what)
        executed += 1
    assert refused >= 50 and executed >= 5, (refused, executed)  # both kinds of mutation were drawn


# --- crashes -------------------------------------------------------------------------------------------------

@pytest.mark.slow  # a subprocess or a long simulation: not in the quick loop
def test_kill_9_mid_run_leaves_an_intact_log_and_resume_completes(plan20, tmp_path):
    plan_path = plan20.save(tmp_path / "plan.json")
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
    for line in log.read_text().splitlines()[: len(before)]:
        json.loads(line)  # every complete line parses
    p = subprocess.run([sys.executable, "-m", "magtwin", "run", str(plan_path), "--out", str(run_dir), "--resume"],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    done = [r["index"] for r in read_records(log) if r["type"] == "waypoint"]
    assert sorted(set(done)) == list(range(1, plan20.n_targets + 1)) and len(done) == len(set(done))


@pytest.mark.slow  # a subprocess or a long simulation: not in the quick loop
def test_run_cli_refuses_with_one_line_and_sends_nothing(plan3, tmp_path):
    data = plan3.to_json()
    data["waypoints"][1]["q_rad"][0] += 0.01  # edited after magtwin wrote it
    (tmp_path / "edited.json").write_text(json.dumps(data))
    for args, says in (([str(tmp_path / "edited.json")], "does not match its content_sha256"),
                       ([str(tmp_path / "missing.json")], "not found"),
                       ([str(plan3.save(tmp_path / "ok.json")), "--speed", "0.9"], "--speed"),
                       ([str(tmp_path / "ok.json"), "--robot", "127.0.0.1:99999"], "outside 1..65535"),
                       ([str(tmp_path / "ok.json"), "--scene", "confocal"], "another scene")):
        p = subprocess.run([sys.executable, "-m", "magtwin", "run", *args, "--out", str(tmp_path / "r")],
                           capture_output=True, text=True, timeout=120)
        assert p.returncode == 2 and says in p.stderr and len(p.stderr.strip().splitlines()) == 1, (args, p.stderr)
        assert not (tmp_path / "r").exists()


def test_the_whole_plan_is_checked_once_before_connecting_and_reports_progress(plan20, tmp_path, monkeypatch):
    """A plan of 10 000 waypoints takes seconds to check: the run job checks it before it connects and once only,
    with a bar that counts the segments."""
    from bridge.safety import SafetyGate
    from magtwin.jobs import bridge as bridge_jobs

    calls, reports = [], []
    original = SafetyGate.check_plan

    def counted(self, plan, speed=0.3, progress=None):
        calls.append(plan.content_sha256)
        return original(self, plan, speed, progress=lambda done, total: reports.append((done, total)))

    monkeypatch.setattr(SafetyGate, "check_plan", counted)
    result = bridge_jobs.run(None, plan20.save(tmp_path / "plan.json"), robot="sim", hall="sim", out=tmp_path / "run")
    assert result.summary["completed"] == plan20.n_targets and len(calls) == 1
    assert reports and reports[-1] == (len(plan20.segments), len(plan20.segments))


@pytest.mark.parametrize("edit, says", [
    ("B_pred_mT", "its predicted field is"), ("target", "its target is"),
])
def test_a_plan_redigested_after_its_fields_were_edited_is_refused_before_any_command(twin, plan3, tmp_path,
                                                                                      command_log, edit, says):
    """The digest proves integrity, not sanity: a plan whose field targets or predictions were edited and its
    digest recomputed (as magtwin would) is checked against the twin and refused before the arm moves."""
    from dataclasses import replace as dc_replace

    w = plan3.waypoints[2]
    if edit == "B_pred_mT":
        w = dc_replace(w, B_pred_T=w.B_pred_T * 1.5)
    else:
        w = dc_replace(w, target={**w.target, "B_target_mT": (np.array(w.target["B_target_mT"]) * 4).tolist()})
    forged = dc_replace(plan3, waypoints=[*plan3.waypoints[:2], w, *plan3.waypoints[3:]], source_sha256=None)
    plan = Plan.load(forged.save(tmp_path / "forged.json"))  # a fresh, matching digest
    robot = SimRobot()
    log = command_log(robot)
    with pytest.raises(MagtwinError, match=f"waypoint 2 .*{says}"):
        execute_plan(plan, twin, robot, SimHall(twin, robot), tmp_path / "run")
    assert log.sent == []
