"""Following a tumbling NV: the diffusion model against its closed form, the filter's physics against the full
Hamiltonian, the filter converging and following, the tracking loop's bookkeeping, and the command."""
import json
import math
import shutil
import subprocess
import sys

import numpy as np
import pytest

from calibration.errors import DataError
from calibration.nv.motion import RotatingNV, diffuse
from calibration.nv.spin import lines_for_lab_fields
from calibration.nv.tracker import AxisTracker, lines_at
from magtwin.workflows.tracking import TrackRun, TrackStep, checked_lines, cone_coverage, field_to_axis_deg

pytestmark = pytest.mark.slow  # subprocesses, emulators or the rehearsal: not in the quick loop

MAGTWIN = [shutil.which("magtwin")] if shutil.which("magtwin") else [sys.executable, "-m", "magtwin"]
AXIS = np.array([0.3, 0.4, -0.866]) / np.linalg.norm([0.3, 0.4, -0.866])


def test_rotational_diffusion_matches_its_closed_form():
    """For rotational diffusion of a unit vector <cos theta> = exp(-2 D t) (the l = 1 mode), exact on the sphere."""
    rng = np.random.default_rng(0)
    D, dt, steps = 2e-3, 0.5, 100
    n = np.repeat(AXIS[None], 20000, 0)
    for _ in range(steps):
        n = diffuse(n, D, dt, rng)
    cos = n @ AXIS
    t = dt * steps
    assert np.allclose(np.linalg.norm(n, axis=1), 1)
    assert abs(cos.mean() - math.exp(-2 * D * t)) < 4 * cos.std() / math.sqrt(len(cos))
    assert np.mean(np.arccos(np.clip(cos, -1, 1)) ** 2) == pytest.approx(4 * D * t, rel=0.1)  # small angles


def test_rotating_nv_is_seeded_and_drifts_at_its_rate():
    a, b = RotatingNV(AXIS, 1e-3, 30, seed=4), RotatingNV(AXIS, 1e-3, 30, seed=4)
    assert np.array_equal(a.path, b.path) and not np.array_equal(a.path, RotatingNV(AXIS, 1e-3, 30, seed=5).path)
    drift = RotatingNV([1.0, 0, 0], 0.0, 10, drift_rad_per_s=(0, 0, 0.1))
    assert np.allclose(drift.axis_at(10.0), [math.cos(1.0), math.sin(1.0), 0], atol=1e-3)
    assert np.linalg.norm(drift.axis_at(3.33)) == pytest.approx(1.0)


def test_filter_lines_equal_the_full_hamiltonian():
    rng = np.random.default_rng(1)
    axes = rng.normal(size=(20, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    B = np.array([4e-3, -7e-3, 12e-3])
    expected = np.array([lines_for_lab_fields(B, a) for a in axes])
    np.testing.assert_allclose(lines_at(B, axes), expected, rtol=0, atol=1.0)  # Hz


def _follow(nv, tracker, field_T, noise_Hz, steps, dt, rng):
    """The filter choosing its own fields, no arm: (angles field-to-axis, estimate errors, cones), deg."""
    out = []
    for k in range(steps):
        dirs = tracker.candidate_directions()
        d = dirs[int(np.argmin(tracker.score(dirs, field_T, 2.0 * tracker.horizon(dt))))]
        tracker.predict(dt)
        n = nv.axis_at((k + 1) * dt)
        nu = np.sort(lines_at(d * field_T, n[None])[0] + rng.normal(0, noise_Hz, 2))
        tracker.update(d * field_T, nu)
        err = math.degrees(math.acos(min(1.0, abs(float(tracker.estimate @ n)))))
        out.append((math.degrees(math.acos(min(1.0, abs(float(d @ n))))), err, math.degrees(tracker.cone_rms_rad)))
    return np.array(out)


def test_filter_converges_on_a_still_nv():
    nv = RotatingNV(AXIS, 0.0, 100)
    start = diffuse(AXIS[None], math.radians(3) ** 2 / 2, 1.0, np.random.default_rng(2))[0]
    tracker = AxisTracker(start, math.radians(3), 0.0, 0.2e6, seed=3)
    r = _follow(nv, tracker, 20e-3, 0.2e6, 25, 2.0, np.random.default_rng(4))
    assert r[-1, 1] < 0.3 and r[-1, 2] < 0.5  # deg: converged, and says so
    assert r[0, 2] > r[-1, 2]


def test_filter_follows_a_tumbling_nv_better_than_holding():
    D = math.radians(1) ** 2 * 0.1
    nv = RotatingNV(AXIS, D, 400, seed=6)
    tracker = AxisTracker(AXIS, math.radians(1), D, 0.2e6, seed=7)
    r = _follow(nv, tracker, 20e-3, 0.2e6, 120, 3.0, np.random.default_rng(8))
    hold = [math.degrees(math.acos(min(1.0, abs(float(AXIS @ nv.axis_at((k + 1) * 3.0)))))) for k in range(120)]
    assert r[:, 0].mean() < 0.5 * np.mean(hold)
    assert np.mean(r[:, 1] <= 2 * r[:, 2]) >= 0.8  # the reported cone holds the truth


@pytest.mark.parametrize("bad", [(2.8e9, float("nan"), 1e5), (2.9e9, 2.8e9, 1e5), (2.8e9, 2.9e9, 0.0), (1, 2), "x",
                                 (-1e6, 2.9e9, 1e5)])
def test_measured_lines_are_validated(bad):
    with pytest.raises(DataError):
        checked_lines(bad)


def test_lines_far_from_zero_field_are_accepted():
    """At 100 mT the lower line is near 0.07 GHz: a real measurement, not a unit error."""
    nu, sigma = checked_lines((0.07e9, 5.67e9, 2e5))
    assert nu.tolist() == [0.07e9, 5.67e9] and sigma == 2e5


def test_time_average_counts_each_field_from_the_end_of_its_move():
    z, x = np.array([0, 0, 1.0]), np.array([1.0, 0, 0])
    steps = [TrackStep(0.0, 0.0, 5.0, z * 5e-3, None, z, 0.0, z),
             TrackStep(5.0, 6.0, 10.0, x * 5e-3, None, x, math.radians(1), x)]
    a = field_to_axis_deg(TrackRun("t", steps), lambda t: z, 10.0, dt_s=1.0)
    assert a.tolist() == [0.0] * 6 + [90.0] * 4  # the move (5-6 s) still has the first field
    assert cone_coverage(TrackRun("t", steps)) == 1.0


def test_logged_steps_read_back_and_a_forged_one_is_named():
    from bridge.runs.log import RunLogError
    from magtwin.workflows.tracking import _log_step, steps_from_records

    step = TrackStep(1.0, 2.0, 3.0, np.array([1e-3, 0, 4e-3]), np.array([2.8e9, 2.9e9]), np.array([0, 0, 1.0]),
                     0.1, None)
    records = []
    _log_step(type("Log", (), {"append": staticmethod(records.append)}), "track", step)
    back = steps_from_records(json.loads(json.dumps(records)), "track")[0]
    np.testing.assert_allclose(back.B_T, step.B_T) and np.testing.assert_allclose(back.nu_Hz, step.nu_Hz)
    for key, value in (("t_end_s", "3.0"), ("B_mT", ["a", "b", "c"]), ("estimate", [0, 1]), ("cone_deg", None)):
        forged = [{**records[0], key: value}]
        with pytest.raises(RunLogError, match="record 1 of the track log is not a step magtwin wrote"):
            steps_from_records(forged, "track")
    with pytest.raises(RunLogError, match="KeyError"):
        steps_from_records([{"type": "step", "strategy": "track"}], "track")


def test_track_command_keys(tmp_path):
    r = subprocess.run([*MAGTWIN, "track", "--scene", "free", "--diffusion-deg2-per-s", "0.1", "--duration-s", "12",
                        "--out", str(tmp_path / "t"), "--json"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    for key in ("mean_angle_deg", "p95_angle_deg", "hold_mean_angle_deg", "refit_mean_angle_deg",
                "cone_coverage_2sigma"):
        assert math.isfinite(s[key])
    assert {"track.json", "track.png", "track.jsonl", "track.rrd"} <= {p.name for p in (tmp_path / "t").iterdir()}
    lines = (tmp_path / "t" / "track.jsonl").read_text().splitlines()
    assert json.loads(lines[0])["type"] == "track" and {json.loads(x)["strategy"] for x in lines[1:]} == {
        "track", "hold", "refit"}


def test_track_takes_a_setup_file_and_ties_its_log_to_it(tmp_path):
    """``--setup`` (e.g. magtwin place's best_setup.toml): its scene, base and magnet; a resume needs the same."""
    setup = tmp_path / "best_setup.toml"
    setup.write_text('[setup]\nscene = "free"\n\n[base]\nxy_mm = [20.0, -30.0]\nyaw_deg = 5.0\n\n'
                     '[magnet]\ndiameter_mm = 40.0\nlength_mm = 20.0\ngrade = "N52"\nhole = "none"\n')
    out = tmp_path / "t"
    r = subprocess.run([*MAGTWIN, "track", "--setup", str(setup), "--diffusion-deg2-per-s", "0.1", "--duration-s",
                        "8", "--out", str(out), "--json"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["scene"] == "free"
    header = json.loads((out / "track.jsonl").read_text().splitlines()[0])
    assert len(header["setup_sha256"]) == 64
    setup.write_text(setup.read_text().replace("yaw_deg = 5.0", "yaw_deg = 6.0"))
    again = subprocess.run([*MAGTWIN, "track", "--setup", str(setup), "--diffusion-deg2-per-s", "0.1", "--duration-s",
                            "8", "--out", str(out), "--resume"], capture_output=True, text=True, timeout=600)
    assert again.returncode == 2 and len(again.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("extra, says", [
    (["--diffusion-deg2-per-s", "-1"], "--diffusion-deg2-per-s"),
    (["--diffusion-deg2-per-s", "0.1", "--odmr-s", "20"], "--odmr-s 20 is longer than --duration-s 10"),
    (["--diffusion-deg2-per-s", "0.1", "--field-range-mT", "20", "5"], "give LO <= HI"),
])
def test_track_refuses_bad_numbers_in_one_line(tmp_path, extra, says):
    r = subprocess.run([*MAGTWIN, "track", *extra, "--duration-s", "10", "--out", str(tmp_path / "t")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and says in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not (tmp_path / "t").exists()


def _track(out, *extra):
    return subprocess.run([*MAGTWIN, "track", "--scene", "free", "--diffusion-deg2-per-s", "0.1", "--duration-s", "12",
                           "--out", str(out), "--json", *extra], capture_output=True, text=True, timeout=600)


def test_an_interrupted_track_resumes_from_its_log(tmp_path):
    out = tmp_path / "t"
    assert _track(out).returncode == 0
    log = out / "track.jsonl"
    records = [json.loads(x) for x in log.read_text().splitlines()]
    kept = [records[0]] + [r for r in records[1:] if r["strategy"] == "track"][:2]
    log.write_text("".join(json.dumps(r) + "\n" for r in kept) + '{"type": "step", "strat')  # killed mid-line
    (out / "track.json").unlink()
    assert _track(out).returncode == 2  # a new run does not write over it
    assert _track(out, "--resume", "--seed", "9").returncode == 2  # another run's log is not continued
    r = _track(out, "--resume")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["resumed_steps"] == 2
    after = [json.loads(x) for x in log.read_text().splitlines()]
    assert after[:3] == kept and sum(a["type"] == "track" for a in after) == 1
    track_steps = [a for a in after[1:] if a["strategy"] == "track"]
    assert len(track_steps) > 2 and track_steps[2]["t_move_s"] >= kept[2]["t_end_s"]
    assert {a["strategy"] for a in after[1:]} == {"track", "hold", "refit"}
