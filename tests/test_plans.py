"""Plan files: documented, versioned, and refused for another setup."""
import json
import subprocess
import sys

import numpy as np
import pytest

from twin import Setup, ToolSpec, Twin
from twin.magnet import MagnetSpec
from twin.plans import PlanError, check_setup, load_plan, setup_fingerprint
from twin.planning import densify
from twin.scan import grid, run_scan
from twin.sequence import plan_sequence


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    twin = Twin(Setup(scene="confocal"))
    scan = run_scan(twin, field_T=5e-3, alpha_y=grid(0, 40, 20, "alpha_y"), alpha_z=grid(20, 60, 20, "alpha_z"))
    plan = plan_sequence(twin, scan)
    path = plan.save(tmp_path_factory.mktemp("plan") / "plan.json")
    return twin, scan, path


def test_plan_round_trip_and_contents(planned):
    twin, scan, path = planned
    plan = load_plan(path)
    assert plan["format"] == "magtwin.plan" and plan["version"] == 1
    reachable = sum(p.reachable for p in scan.points)
    assert len(plan["waypoints"]) - 1 + len(plan["skipped"]) == len(scan.points)
    assert len(plan["waypoints"]) - 1 >= 1 and reachable >= 1
    times = [w["t_s"] for w in plan["waypoints"]]
    assert times == sorted(times) and times[0] == 0
    for seg in plan["segments"]:
        q = np.array(seg["q_rad"])
        np.testing.assert_allclose(q[0], plan["waypoints"][seg["from"]]["q_rad"], atol=1e-8)
        np.testing.assert_allclose(q[-1], plan["waypoints"][seg["to"]]["q_rad"], atol=1e-8)
        from twin import CollisionChecker

        assert CollisionChecker(twin.assembly).free_mask(densify(q)).all()
    for w in plan["waypoints"][1:]:  # predicted B is what the twin computes at the stored joints
        np.testing.assert_allclose(w["B_pred_mT"], twin.state(w["q_rad"]).B_sensor * 1e3, atol=1e-5)
    check_setup(plan, setup_fingerprint(twin))  # same setup: accepted


def test_plan_refused_for_another_setup(planned):
    _, _, path = planned
    plan = load_plan(path)
    with pytest.raises(PlanError, match="another scene"):
        check_setup(plan, setup_fingerprint(Twin(Setup(scene="cryostat"))))
    small = ToolSpec(magnet=MagnetSpec(diameter_m=0.02, length_m=0.02))
    with pytest.raises(PlanError, match="another magnet tool"):
        check_setup(plan, setup_fingerprint(Twin(Setup(scene="confocal", tool=small))))
    with pytest.raises(PlanError, match="another calibration"):
        check_setup(plan, setup_fingerprint(Twin(Setup(scene="confocal")), calibration="cal-1234"))


def test_bad_plan_files(tmp_path):
    (tmp_path / "junk.json").write_text("{not json")
    (tmp_path / "other.json").write_text(json.dumps({"format": "something"}))
    (tmp_path / "v9.json").write_text(json.dumps({"format": "magtwin.plan", "version": 9}))
    for name, says in (("missing.json", "does not exist"), ("junk.json", "not valid JSON"),
                       ("other.json", "not a magtwin plan"), ("v9.json", "version 9 is not supported")):
        with pytest.raises(PlanError, match=says):
            load_plan(tmp_path / name)


def test_plan_cli_writes_a_plan_and_nothing_on_error(tmp_path):
    targets = tmp_path / "targets.csv"
    targets.write_text("alpha_y_deg,alpha_z_deg\n30,30\n40,50\n")
    out = tmp_path / "plan.json"
    p = subprocess.run([sys.executable, "-m", "magtwin", "plan", "--targets", str(targets), "--out", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert len(load_plan(out)["waypoints"]) == 3
    bad = tmp_path / "bad.csv"
    bad.write_text("alpha,beta\n1,2\n")
    out2 = tmp_path / "plan2.json"
    p = subprocess.run([sys.executable, "-m", "magtwin", "plan", "--targets", str(bad), "--out", str(out2)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "alpha_y_deg" in p.stderr and not out2.exists()
