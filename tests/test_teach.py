"""Teach mode through the emulator with the real pyniryo client: the twin follows the hand."""
import numpy as np
import pytest

from bridge.emulators.ned2 import Ned2Emulator
from bridge.hall import SimHall
from twin.planning.plans import Plan


def test_teach_through_the_emulator(twin, tmp_path):
    pytest.importorskip("pyniryo")
    from bridge.links.pyniryo_link import PyNiryoLink
    from bridge.runs.teach import TeachSession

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
    plan = Plan.load(plan_path)
    np.testing.assert_allclose(plan.waypoints[-1].q, taught[-1], atol=2e-3)
    assert data_path.read_text().splitlines()[0].startswith("q1,q2")


def test_teach_cli_that_records_nothing_writes_nothing(tmp_path):
    import subprocess
    import sys

    with Ned2Emulator(port=0, time_scale=0) as emu:
        p = subprocess.run([sys.executable, "-m", "magtwin", "teach", "--robot", f"127.0.0.1:{emu.port}", "--out",
                            str(tmp_path / "taught")], input="q\n", capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "no pose was recorded" in p.stderr and not (tmp_path / "taught").exists()
