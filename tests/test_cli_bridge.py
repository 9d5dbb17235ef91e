"""The bridge commands as a user runs them: emulators and run as separate processes, with either client."""
import json
import signal
import socket
import subprocess

import numpy as np
import pytest
from processes import MAGTWIN, free_ports

from bridge.runs.log import LOG_NAME, read_records

pytestmark = pytest.mark.slow  # subprocesses, emulators or the rehearsal: not in the quick loop

@pytest.mark.parametrize("option", ["--state-port", "--rosbridge-port"])
def test_emulator_side_port_in_use_is_one_line_without_a_traceback(option):
    with socket.create_server(("127.0.0.1", 0)) as taken:
        port = taken.getsockname()[1]
        free = dict(zip(("--port", "--state-port", "--rosbridge-port"), free_ports(3)))
        free[option] = port
        p = subprocess.run([*MAGTWIN, "emulate", "ned2", *[str(x) for kv in free.items() for x in kv]],
                           capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and f"127.0.0.1:{port}" in p.stderr and option in p.stderr, p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and "Traceback" not in p.stderr


def test_emulator_port_in_use_is_one_clear_line():
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        p = subprocess.run([*MAGTWIN, "emulate", "ned2", "--port", str(port), "--rosbridge-port", "0"],
                           capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and f"127.0.0.1:{port}" in p.stderr and len(p.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("args, says", [
    (["emulate", "ned2", "--port", "70000"], "outside [0, 65535]"),
    (["emulate", "ned2", "--time-scale", "-1"], "--time-scale"),
    (["emulate", "hall", "--robot-state", "127.0.0.1:http"], "HOST[:PORT]"),
    (["runlog", "summary", "/nonexistent"], "not a run folder"),
])
def test_bad_bridge_arguments_are_one_line(args, says):
    p = subprocess.run([*MAGTWIN, *args], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and says in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr


def test_emulate_hall_never_replaces_a_file(tmp_path):
    mine = tmp_path / "device"
    mine.write_text("my notes")
    p = subprocess.run([*MAGTWIN, "emulate", "hall", "--link", str(mine)], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "not a symbolic link" in p.stderr and mine.read_text() == "my notes"


@pytest.mark.parametrize("client", ["pyniryo", "pyniryo2"])
def test_run_against_a_silent_peer_gives_up_with_one_line(plan3, tmp_path, client):
    pytest.importorskip(client)
    with socket.create_server(("127.0.0.1", 0)) as server:  # accepts (the kernel does), never answers
        port = server.getsockname()[1]
        p = subprocess.run([*MAGTWIN, "run", str(plan3.save(tmp_path / "plan.json")), "--robot", f"127.0.0.1:{port}",
                            "--client", client, "--out", str(tmp_path / "run")],
                           capture_output=True, text=True, timeout=90)  # a hang guard: the link gives up by itself
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert f"127.0.0.1:{port}" in p.stderr


@pytest.mark.parametrize("client", ["pyniryo", "pyniryo2"])
def test_run_aimed_at_the_emulators_state_port_ends_with_one_line(plan3, tmp_path, client):
    """The joint-state port speaks another protocol: the run says so and exits (it used to hang after its line)."""
    pytest.importorskip(client)
    from bridge.emulators.ned2 import Ned2Emulator

    with Ned2Emulator(port=0, state_port=0, time_scale=0) as emu:
        p = subprocess.run([*MAGTWIN, "run", str(plan3.save(tmp_path / "plan.json")), "--robot",
                            f"127.0.0.1:{emu.state_port}", "--client", client, "--out", str(tmp_path / "run")],
                           capture_output=True, text=True, timeout=90)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert f"127.0.0.1:{emu.state_port}" in p.stderr and "Ned2" in p.stderr


@pytest.mark.parametrize("client", ["pyniryo", "pyniryo2"])
def test_cli_emulators_and_run(twin, plan20, tmp_path, client):
    """magtwin emulate ned2 + magtwin emulate hall + magtwin run, as separate processes, with either client."""
    pytest.importorskip(client)
    plan_path = plan20.save(tmp_path / "plan.json")
    tcp, state, ros = free_ports(3)
    ned2 = subprocess.Popen([*MAGTWIN, "emulate", "ned2", "--port", str(tcp), "--state-port", str(state),
                             "--rosbridge-port", str(ros), "--time-scale", "0"], stdout=subprocess.PIPE, text=True)
    link = tmp_path / "hall-tty"
    hall = subprocess.Popen([*MAGTWIN, "emulate", "hall", "--robot-state", f"127.0.0.1:{state}", "--link", str(link)],
                            stdout=subprocess.PIPE, text=True)
    try:
        assert f"pyniryo TCP on 127.0.0.1:{tcp}" in ned2.stdout.readline()
        assert "2GO kit on" in hall.stdout.readline()
        robot = f"127.0.0.1:{tcp}" if client == "pyniryo" else f"127.0.0.1:{ros}"
        p = subprocess.run([*MAGTWIN, "run", str(plan_path), "--robot", robot, "--client", client, "--hall", str(link),
                            "--out", str(tmp_path / "run")], capture_output=True, text=True, timeout=600)
        assert p.returncode == 0, p.stderr
        assert f"{plan20.n_targets} of {plan20.n_targets} waypoints done" in p.stdout
        recs = [r for r in read_records(tmp_path / "run" / LOG_NAME) if r["type"] == "waypoint"]
        for r in recs:  # measured vs predicted within the noise model (8-sample means, LSB) and servo sag
            assert np.all(np.abs(np.array(r["B_meas_mT"]) - np.array(r["B_pred_mT"])) < 4 * 0.1 / np.sqrt(8) + 0.18)
        csv = tmp_path / "hall.csv"
        p = subprocess.run([*MAGTWIN, "runlog", "csv", str(tmp_path / "run"), "--out", str(csv)],
                           capture_output=True, text=True, timeout=60)
        assert p.returncode == 0 and len(csv.read_text().splitlines()) == len(recs) + 1
        p = subprocess.run([*MAGTWIN, "runlog", "summary", str(tmp_path / "run"), "--json"], capture_output=True,
                           text=True, timeout=60)
        assert json.loads(p.stdout)["n_waypoints"] == len(recs)
    finally:
        for proc in (hall, ned2):
            proc.send_signal(signal.SIGINT)
            proc.wait(timeout=20)
    assert ned2.returncode == 0 and hall.returncode == 0  # clean stop on Ctrl-C
