"""The octant scan: meander order, accuracy of a perfect twin, the error model's order of magnitude, outputs."""
import json
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from twin.core.errors import ConfigError
from twin.studies.scan import ErrorModel, grid, meander, run_scan


def test_meander_alternates_alpha_z():
    order = meander(np.arange(3), np.arange(4))
    assert order[:4] == [(0, 0), (0, 1), (0, 2), (0, 3)]
    assert order[4:8] == [(1, 3), (1, 2), (1, 1), (1, 0)]
    assert len(set(order)) == 12
    steps = [abs(a[0] - b[0]) + abs(a[1] - b[1]) for a, b in zip(order, order[1:])]
    assert max(steps) == 1  # neighbours only: the arm never jumps across the grid


@pytest.fixture(scope="module")
def perfect(twin):
    return run_scan(twin, field_T=5e-3, alpha_y=grid(0, 90, 10, "alpha_y"), alpha_z=grid(0, 90, 10, "alpha_z"))


def test_perfect_twin_meets_the_accuracy(perfect):
    s = perfect.summary()
    assert s["n_targets"] == 100
    assert s["n_reachable"] >= 90
    for p in perfect.points:
        if p.reachable:
            assert np.degrees(p.angle_error_rad) <= 0.1
            assert p.amplitude_error_T * 1e3 <= 0.01
        else:
            assert p.reason
    # designed fields: |B| = 5 mT along +n in the sensor frame (sensor axes = world axes here)
    for p in perfect.points:
        assert np.linalg.norm(p.B_design) == pytest.approx(5e-3, rel=1e-9)


def test_error_model_gives_degrees_not_zero_and_not_ten(twin):
    res = run_scan(twin, field_T=5e-3, alpha_y=grid(0, 90, 15, "alpha_y"), alpha_z=grid(0, 90, 15, "alpha_z"),
                   errors=ErrorModel(seed=3))
    mean = res.summary()["angle_error_deg"]["mean"]
    assert 0.3 < mean < 5, mean
    # the readings are quantised to the Hall LSB
    B = np.array([p.B_achieved for p in res.points if p.reachable])
    np.testing.assert_allclose(B / 0.13e-3, np.round(B / 0.13e-3), atol=1e-6)


def test_zero_point_grid_is_refused():
    with pytest.raises(ConfigError, match="step must be a positive"):
        grid(0, 90, 0, "alpha_y")
    with pytest.raises(ConfigError, match="is empty"):
        grid(10, 0, 5, "alpha_z")


@pytest.mark.slow  # a subprocess or a long simulation: not in the quick loop
def test_scan_cli_writes_results_png_and_summary(tmp_path):
    p = subprocess.run([sys.executable, "-m", "magtwin", "scan", "--step-deg", "30", "--out", str(tmp_path), "--json"],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    summary = json.loads(p.stdout)
    assert set(summary) >= {"n_targets", "n_reachable", "angle_error_deg", "amplitude_error_mT"}
    assert set(summary["angle_error_deg"]) == {"mean", "median", "max"}
    assert summary["n_targets"] == 16
    rows = (tmp_path / "scan.csv").read_text().splitlines()
    assert len(rows) == 17 and rows[0].startswith("order,alpha_y_deg,alpha_z_deg,distance_mm")
    img = Image.open(tmp_path / "scan.png")
    img.verify()
    assert img.size[0] > 500
    assert json.loads((tmp_path / "summary.json").read_text())["n_targets"] == 16


@pytest.mark.parametrize("args, says", [
    (["--alpha-y-deg", "0", "100"], "--alpha-y-deg: 100 is outside [-90, 90]"),
    (["--alpha-y-deg", "60", "10"], "is empty"),
    (["--field-mT", "900"], "achievable"),
    (["--step-deg", "0"], "--step-deg: 0 is outside [0.1, 90]"),
    (["--step-deg", "nan"], "not a finite number"),
    (["--step-deg", "0.1", "--alpha-z-deg", "-180", "180"], "more than the 20000"),
])
def test_scan_bad_input_one_line(args, says):
    p = subprocess.run([sys.executable, "-m", "magtwin", "scan", *args], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and says in p.stderr and len(p.stderr.strip().splitlines()) == 1


def test_grid_refuses_angles_outside_their_range():
    with pytest.raises(ConfigError, match=r"outside the allowed \[-90, 90\] deg"):
        grid(0, 100, 10, "alpha_y")
    assert len(grid(-180, 180, 90, "alpha_z")) == 5


def test_a_scan_is_the_same_on_any_number_of_workers(monkeypatch):
    """Candidates on two worker processes, chosen in one pass, give exactly the one-process scan (and the
    sequential solve from each previous pose)."""
    import twin.studies.scan as scan
    from twin import Setup, Twin
    from twin.kinematics.pose_ik import PoseIK

    t = Twin(Setup(scene="confocal"))
    ay, az = grid(0, 90, 15, "alpha_y"), grid(0, 90, 15, "alpha_z")
    one = run_scan(t, field_T=5e-3, alpha_y=ay, alpha_z=az, workers=1)
    monkeypatch.setattr(scan, "PARALLEL_MIN_TARGETS", 4)
    two = run_scan(t, field_T=5e-3, alpha_y=ay, alpha_z=az, workers=2)
    assert [p.reason for p in one.points] == [p.reason for p in two.points]
    assert 0 < sum(p.reachable for p in one.points) < len(one.points)  # some collide in this scene
    for a, b in zip(one.points, two.points):
        np.testing.assert_array_equal(a.q, b.q)
    ik, q_prev = PoseIK(t), None
    for p in one.points:
        target = scan.PoseTarget(t.sensor_pos, p.alpha_y, p.alpha_z, p.distance_m)
        sol = ik.solve(target.magnet_position, target.axis, q_start=q_prev)
        assert sol.ok == p.reachable and sol.reason == p.reason
        if sol.ok:
            np.testing.assert_allclose(sol.q, p.q, atol=1e-12)
            q_prev = sol.q


def test_a_grid_whose_axes_pass_but_whose_product_is_too_large_is_refused_before_any_work(twin):
    from twin.core.errors import ConfigError
    from twin.studies.design_grid import run_design
    from twin.studies.scan import grid, run_scan

    ay, az = grid(0, 90, 0.5, "alpha_y"), grid(0, 90, 0.5, "alpha_z")  # 181 each: 32 761 targets
    with pytest.raises(ConfigError, match="32761 targets"):
        run_scan(twin, field_T=5e-3, alpha_y=ay, alpha_z=az)
    with pytest.raises(ConfigError, match="32761 targets"):
        run_design(twin, 5e-3, ay, az)
