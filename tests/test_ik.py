"""Pose IK: reaches FK-generated targets, respects limits and collisions, says why when it cannot."""
import numpy as np
import pytest

from twin import SensorPose, Setup, Twin
from twin.ik import PoseIK, REASONS
from twin.rotations import angle_between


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
    from twin.scan import grid, run_scan

    res = run_scan(t, field_T=5e-3, alpha_y=grid(0, 90, 15, "alpha_y"), alpha_z=grid(0, 90, 15, "alpha_z"))
    failed = [p for p in res.points if not p.reachable]
    assert failed, "this sensor position should leave some poses unreachable"
    assert all(p.reason in REASONS for p in failed)
