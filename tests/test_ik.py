"""Pose IK: reaches FK-generated targets, respects limits and collisions, says why when it cannot."""
import numpy as np
import pytest

from twin import SensorPose, Setup, Twin
from twin.core.rotations import angle_between
from twin.kinematics.pose_ik import REASONS, PoseIK


@pytest.fixture(scope="module")
def ik(twin):
    return PoseIK(twin)


def test_reaches_targets_made_by_fk_of_free_configurations(twin, ik, rng):
    lo, hi = twin.planning_range.T  # the range IK works in (the safety gate's margin inside the limits)
    solved = 0
    for _ in range(40):
        q = rng.uniform(lo, hi)
        if not ik.checker.is_free(q):
            continue
        s = twin.state(q)
        r = ik.solve(s.magnet_pos, s.magnet_axis)
        assert r.ok, r.detail
        got = twin.state(r.q)
        assert np.linalg.norm(got.magnet_pos - s.magnet_pos) < 1e-5
        assert angle_between(got.magnet_axis, s.magnet_axis) < 1e-5
        assert np.all(r.q >= lo) and np.all(r.q <= hi)  # exactly in range: the twin refuses anything else
        assert ik.checker.check(r.q).free
        solved += 1
    assert solved >= 15


def test_out_of_reach_target(ik):
    r = ik.solve([1.0, 0, 0.2], [1, 0, 0])
    assert not r.ok and r.reason == "out_of_reach" and "reach" in r.detail


def test_target_inside_the_table_is_a_scene_collision_or_unreachable(ik):
    r = ik.solve([0.3, 0.0, -0.02], [0, 0, -1])  # magnet centre 2 cm into the table
    assert not r.ok and r.reason in REASONS
    assert r.reason == "scene_collision"
    assert any("table" in (c.geom1, c.geom2) for c in r.collision.contacts)


def test_every_failure_has_a_reason():
    t = Twin(Setup(sensor=SensorPose(position_m=(0.30, 0.0, 0.12))))  # too close: some poses fold the arm
    from twin.studies.scan import grid, run_scan

    res = run_scan(t, field_T=5e-3, alpha_y=grid(0, 90, 15, "alpha_y"), alpha_z=grid(0, 90, 15, "alpha_z"))
    failed = [p for p in res.points if not p.reachable]
    assert failed, "this sensor position should leave some poses unreachable"
    assert all(p.reason in REASONS for p in failed)


def _scene_distances(twin, q) -> np.ndarray:
    """Every robot-scene geom distance (m) at q by mj_geomDistance: a second method beside the contact check."""
    import mujoco

    m, a = twin.model, twin.assembly
    d = mujoco.MjData(m)
    d.qpos[a.joint_qpos] = q
    mujoco.mj_kinematics(m, d)
    fromto = np.zeros(6)
    base = m.body("base_link").id
    moving = [g for g in a.robot_geoms if m.geom_bodyid[g] != base]  # the base stands on the table by design
    pairs = [(g1, g2) for g1 in moving for g2 in a.scene_geoms
             if (m.geom_contype[g1] & m.geom_conaffinity[g2]) or (m.geom_contype[g2] & m.geom_conaffinity[g1])]
    return np.array([mujoco.mj_geomDistance(m, d, int(g1), int(g2), 0.5, fromto) for g1, g2 in pairs])


def test_ik_json_lists_every_branch_with_a_reason_checked_against_mujoco(tmp_path):
    """`magtwin ik --targets CSV --json`: one list per row, every branch {q_rad, free, reason}; the statuses
    agree with MuJoCo's own joint ranges and geom distances."""
    import json
    import subprocess
    import sys

    t = Twin(Setup(scene="confocal"))
    reachable = t.state(np.array([0.3, 0.2, -0.4, 0.2, -1.0, 0.0]))
    rows = [(reachable.magnet_pos, reachable.magnet_axis), (np.array([0.25, 0.0, -0.03]), np.array([0, 0, -1.0])),
            (np.array([2.0, 0.0, 0.3]), np.array([1.0, 0, 0]))]
    csv = tmp_path / "targets.csv"
    csv.write_text("x_mm,y_mm,z_mm,ax,ay,az\n" + "".join(
        ",".join(repr(float(v)) for v in (*(p * 1e3), *a)) + "\n" for p, a in rows))
    out = subprocess.run([sys.executable, "-m", "magtwin", "ik", "--scene", "confocal", "--targets", str(csv), "--json"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout)
    assert len(result) == 3 and len(result[0]) >= 2 and len(result[1]) >= 1 and result[2] == []
    assert any(b["free"] for b in result[0]) and not any(b["free"] for b in result[1])  # row 1 is in the table
    assert {b["reason"] for b in result[1]} >= {"scene_collision", "joint_limits"}
    lo, hi = t.model.jnt_range[[t.model.joint(f"joint_{i}").id for i in range(1, 7)]].T
    margin = t.setup.margin_m
    for row in result[:2]:
        for b in row:
            q = np.array(b["q_rad"])
            assert q.shape == (6,) and (b["reason"] is None) == b["free"]
            inside = np.all((q >= lo + 0.005) & (q <= hi - 0.005))
            if b["reason"] == "joint_limits":
                assert not inside
                continue
            assert inside
            nearest = _scene_distances(t, q).min()
            if b["free"]:
                assert nearest >= margin - 1e-6
            elif b["reason"] == "scene_collision":
                assert nearest < margin + 1e-6


def test_the_roll_search_stops_only_where_no_roll_can_free_the_branch(rng):
    """``_classify`` stops trying rolls at a collision that joint 6 does not move (``free_or_fixed``); trying
    every roll, as before, finds the same first free roll, or none, on every configuration."""
    from twin.kinematics.pose_ik import ROLLS

    ik = PoseIK(Twin(Setup(scene="confocal")))
    lo, hi = ik._range.T
    moved = ik.checker.moved_by(5)
    assert moved[ik.checker.assembly.robot_geoms].any() and not moved.all()  # the tool turns, the table does not
    stopped = 0
    for q in rng.uniform(lo, hi, (300, 6)):
        rolls = [r for r in dict.fromkeys((q[5], *ROLLS)) if lo[5] <= r <= hi[5]]
        reference = next((r for r in rolls if ik.checker.is_free(np.r_[q[:5], r])), None)
        status = ik._classify(q, report=False)
        assert status.free == (reference is not None)
        if status.free:
            assert status.q[5] == reference
        stopped += ik.checker.free_or_fixed(q, moved) == (False, True)
    assert stopped > 20  # the shortcut was taken, so the comparison tested it
