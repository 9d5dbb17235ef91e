"""Plan files: one module owns the format; reading is strict; an edited plan is refused; another setup is refused."""
import json
import subprocess
import sys

import numpy as np
import pytest

from twin import CollisionChecker, Setup, ToolSpec, Twin
from twin.bench.magnet import MagnetSpec
from twin.planning.paths import densify
from twin.planning.plans import FORMAT, VERSION, Plan, PlanError, check_setup, content_digest, setup_fingerprint
from twin.planning.sequence import plan_sequence
from twin.studies.scan import grid, run_scan


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    twin = Twin(Setup(scene="confocal"))
    scan = run_scan(twin, field_T=5e-3, alpha_y=grid(0, 40, 20, "alpha_y"), alpha_z=grid(20, 60, 20, "alpha_z"))
    plan = plan_sequence(twin, scan)
    path = plan.save(tmp_path_factory.mktemp("plan") / "plan.json")
    return twin, scan, path


def _data(path):
    return json.loads(path.read_text())


def _rehash(data):
    data["content_sha256"] = content_digest(data)
    return data


def test_plan_round_trip_and_contents(planned):
    twin, scan, path = planned
    plan = Plan.load(path)
    data = _data(path)
    assert data["format"] == FORMAT and data["version"] == VERSION == 2
    assert plan.n_targets + len(plan.skipped) == len(scan.points) and plan.n_targets >= 1
    times = [w.t_s for w in plan.waypoints]
    assert times == sorted(times) and times[0] == 0
    checker = CollisionChecker(twin.assembly)
    for seg in plan.segments:
        np.testing.assert_allclose(seg.q[0], plan.waypoints[seg.start].q, atol=1e-9)
        np.testing.assert_allclose(seg.q[-1], plan.waypoints[seg.end].q, atol=1e-9)
        assert checker.free_mask(densify(seg.q)).all()
    for w in plan.waypoints[1:]:  # predicted B is what the twin computes at the stored joints
        np.testing.assert_allclose(w.B_pred_T, twin.state(w.q).B_sensor, atol=1e-8)
    check_setup(plan, setup_fingerprint(twin))  # same setup: accepted
    again = Plan.from_json(plan.to_json())  # writing what was read gives the same plan and digest
    assert again.content_sha256 == plan.content_sha256 == data["content_sha256"]


def test_plan_refused_for_another_setup(planned):
    _, _, path = planned
    plan = Plan.load(path)
    with pytest.raises(PlanError, match="another scene"):
        check_setup(plan, setup_fingerprint(Twin(Setup(scene="cryostat"))))
    small = ToolSpec(magnet=MagnetSpec(diameter_m=0.02, length_m=0.02))
    with pytest.raises(PlanError, match="another magnet tool"):
        check_setup(plan, setup_fingerprint(Twin(Setup(scene="confocal", tool=small))))
    with pytest.raises(PlanError, match="another calibration"):
        check_setup(plan, setup_fingerprint(Twin(Setup(scene="confocal")), calibration="cal-1234"))


def test_plan_is_tied_to_the_robot_base_pose(planned):
    """Joints mean another magnet pose when the base moves: a plan runs only where its base stood, and a plan
    file that predates the base field counts as made at the origin."""
    from twin.bench.setup import BasePose

    _, _, path = planned
    plan = Plan.load(path)
    moved = setup_fingerprint(Twin(Setup(scene="confocal", base=BasePose(xy_m=(0.02, 0.0), yaw_rad=0.0))))
    with pytest.raises(PlanError, match="another robot base pose"):
        check_setup(plan, moved)
    check_setup(plan, setup_fingerprint(Twin(Setup(scene="confocal"))))
    old = dict(plan.setup)
    old.pop("base")
    check_setup({"setup": old}, setup_fingerprint(Twin(Setup(scene="confocal"))))
    with pytest.raises(PlanError, match="another robot base pose"):
        check_setup({"setup": old}, moved)


def test_plan_is_tied_to_the_magnets_shape_and_magnetisation(planned):
    """A plan made before magnets had a shape counts as made for an axial cylinder; a bar is another tool."""
    import copy

    from twin.bench.config import parse_tool

    _, _, path = planned
    plan = Plan.load(path)
    old = copy.deepcopy(plan.setup)
    for key in ("shape", "size_m", "magnetisation", "magnetisation_axis"):
        old["tool"]["magnet"].pop(key)
    check_setup({"setup": old}, setup_fingerprint(Twin(Setup(scene="confocal"))))
    bar = parse_tool({"magnet": {"shape": "cuboid", "size_mm": [20, 30, 20]}})
    diametric = parse_tool({"magnet": {"magnetisation": "diametric"}})
    for tool in (bar, diametric):
        with pytest.raises(PlanError, match="another magnet tool"):
            check_setup({"setup": old}, setup_fingerprint(Twin(Setup(scene="confocal", tool=tool))))


def test_bad_plan_files(tmp_path):
    (tmp_path / "junk.json").write_text("{not json")
    (tmp_path / "other.json").write_text(json.dumps({"format": "something"}))
    (tmp_path / "v9.json").write_text(json.dumps({"format": "magtwin.plan", "version": 9}))
    (tmp_path / "list.json").write_text("[1, 2]")
    (tmp_path / "binary.json").write_bytes(b"\x00\x01\xff")
    (tmp_path / "latin.json").write_bytes('{"format": "magtwin.plan", "label": "\xe9"}'.encode("latin-1"))
    (tmp_path / "folder.json").mkdir()
    (tmp_path / "deep.json").write_text("[" * 10_000 + "]" * 10_000)
    for name, says in (("deep.json", "nested too deeply"), ("missing.json", "not found"), ("junk.json", "not valid JSON"),
                       ("other.json", "not a magtwin plan"), ("v9.json", "version 9 is not supported"),
                       ("list.json", "not a magtwin plan"), ("binary.json", "binary"), ("latin.json", "not UTF-8"),
                       ("folder.json", "is a folder")):
        with pytest.raises(PlanError, match=says):
            Plan.load(tmp_path / name)


@pytest.mark.parametrize("mutate, says", [
    (lambda d: d["waypoints"][1]["q_rad"].__setitem__(2, "0.5"), "valid number"),
    (lambda d: d["waypoints"][1]["q_rad"].__setitem__(2, True), "valid number"),
    (lambda d: d["waypoints"][1]["B_pred_mT"].__setitem__(0, float("nan")), "finite number"),
    (lambda d: d["segments"][0]["q_rad"][1].__setitem__(0, float("inf")), "finite number"),
    (lambda d: d["waypoints"][1].__setitem__("t_s", -1.0), "greater than or equal to 0"),
    (lambda d: d["waypoints"].insert(2, dict(d["waypoints"][1])), "index 1"),
    (lambda d: d["waypoints"][2].__setitem__("t_s", 0.01), "times must not go backwards"),
    (lambda d: d["segments"][0]["t_s"].reverse(), "times that go backwards"),
    (lambda d: d["segments"][0]["q_rad"].pop(), "points but"),
    (lambda d: d["segments"][0]["q_rad"][-1].__setitem__(0, 0.1), "does not end at the waypoint"),
    (lambda d: d["segments"].pop(), "segments for"),
    (lambda d: d["waypoints"][1].__setitem__("extra", 1), "extra"),
    (lambda d: d["limits"].__setitem__("velocity_rad_s", [100 * v for v in d["limits"]["velocity_rad_s"]]),
     "within the Ned2's"),
])
def test_inconsistent_plans_are_refused_even_with_a_matching_digest(planned, mutate, says):
    """A generator bug, or a careful hand, that recomputes the digest still gets a plan refused: the structure
    itself is checked, not only the digest."""
    _, _, path = planned
    data = _data(path)
    assert len(data["waypoints"]) >= 3
    mutate(data)
    with pytest.raises(PlanError, match=says):
        Plan.from_json(_rehash(data))


def test_edits_of_what_moves_the_arm_are_refused_labels_are_not(planned):
    _, _, path = planned
    data = _data(path)
    data["waypoints"][1]["q_rad"][0] += 1e-4  # a careful, small, still valid edit
    with pytest.raises(PlanError, match="does not match its content_sha256"):
        Plan.from_json(data)
    data = _data(path)
    data["waypoints"][1]["label"] = "renamed"
    data["comment"] = "checked by hand"
    data["skipped"].append({"label": "x", "reason": "why not"})
    plan = Plan.from_json(data)
    assert plan.waypoints[1].label == "renamed" and plan.content_sha256 == _data(path)["content_sha256"]


@pytest.mark.slow  # a subprocess or a long simulation: not in the quick loop
def test_plan_cli_writes_a_plan_and_nothing_on_error(tmp_path):
    targets = tmp_path / "targets.csv"
    targets.write_text("alpha_y_deg,alpha_z_deg\n30,30\n40,50\n")
    out = tmp_path / "plan.json"
    p = subprocess.run([sys.executable, "-m", "magtwin", "plan", "--targets", str(targets), "--out", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert len(Plan.load(out).waypoints) == 3
    bad = tmp_path / "bad.csv"
    bad.write_text("alpha,beta\n1,2\n")
    out2 = tmp_path / "plan2.json"
    p = subprocess.run([sys.executable, "-m", "magtwin", "plan", "--targets", str(bad), "--out", str(out2)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "alpha_y_deg" in p.stderr and not out2.exists()
    mine = tmp_path / "notes.json"
    mine.write_text('{"mine": true}')
    p = subprocess.run([sys.executable, "-m", "magtwin", "plan", "--targets", str(targets), "--out", str(mine)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "not a plan file magtwin wrote" in p.stderr and json.loads(mine.read_text())["mine"]
    out3 = tmp_path / "plan3.json"  # nothing reachable: no plan of 0 targets, and exit 2 saying why
    p = subprocess.run([sys.executable, "-m", "magtwin", "plan", "--sensor-mm", "900", "0", "100", "--step-deg", "45",
                        "--out", str(out3)], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "no target of 9 can be planned" in p.stderr and not out3.exists()


def test_a_plan_carries_the_setup_it_was_made_for_and_run_uses_it(tmp_path):
    """Issue 35, item 3: ``magtwin design --scene confocal`` then ``magtwin run plan.json --robot sim`` (no setup
    options) runs on the confocal scene; an option that contradicts the plan names what to give instead."""
    from calibration.calfile import setup_from_options
    from magtwin.jobs.bridge import run
    from twin.bench.setup_file import SetupOptions

    twin = Twin(setup_from_options(SetupOptions(scene="confocal", margin_mm=6)))
    scan = run_scan(twin, field_T=5e-3, alpha_y=grid(30, 30, 10, "alpha_y"), alpha_z=grid(30, 60, 30, "alpha_z"))
    path = plan_sequence(twin, scan).save(tmp_path / "plan.json")
    assert Plan.load(path).made_with == {"scene": "confocal", "margin_mm": 6}
    done = run(SetupOptions(), path, robot="sim", hall="sim", out=tmp_path / "run")
    assert done.exit_code == 0 and done.summary["completed"] == done.summary["total"] == 2
    with pytest.raises(PlanError, match=r"another scene .*give --scene confocal \(the plan's\)"):
        run(SetupOptions(scene="free"), path, robot="sim", hall="sim", out=tmp_path / "run2")
    with pytest.raises(PlanError, match="give the plan's --margin-mm"):
        run(SetupOptions(margin_mm=5), path, robot="sim", hall="sim", out=tmp_path / "run3")
