"""Hall calibration of the twin on synthetic data with known setup errors."""
import json
import re
import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from calibration.bench.sensor_fit import fit_hall, predicted_sigmas
from calibration.bench.trajectory import calibration_trajectory
from calibration.calfile import apply_calibration, load_calibration, write_calibration
from calibration.errors import DataError
from twin import SensorPose, Setup, ToolSpec, Twin
from twin.bench.hall_model import HallModel
from twin.bench.magnet import MagnetSpec
from twin.core.rotations import angle_between

TRUE_DP = np.array([0.002, -0.0012, 0.0008])  # 2 mm-class position error
TRUE_ROT = Rotation.from_euler("zy", [3, 15], degrees=True)  # alpha_z 3 deg, alpha_y 15 deg
TRUE_SCALE = 0.97  # polarization -3 %


@pytest.fixture(scope="module")
def bench():
    nominal = Twin()
    m = nominal.setup.tool.magnet
    truth = Twin(Setup(sensor=SensorPose(position_m=tuple(nominal.sensor_pos + TRUE_DP),
                                         rpy_rad=tuple(TRUE_ROT.as_euler("xyz"))),
                       tool=ToolSpec(magnet=MagnetSpec(polarization_T=m.polarization_T * TRUE_SCALE, grade=None))))
    stops = calibration_trajectory(nominal)
    Q = np.array([s.q for s in stops if s.q is not None])
    rng = np.random.default_rng(5)
    # each reading: the mean of 16 samples, each with 0.1 mT noise and quantised to the 0.13 mT LSB (as the
    # bridge averages at every waypoint)
    samples = truth.states(Q).B_sensor[:, None, :] + rng.normal(0, 0.1e-3, (len(Q), 16, 3))
    b = np.mean(np.round(samples / 0.13e-3) * 0.13e-3, axis=1)
    return nominal, truth, Q, b


def test_recovers_each_parameter_within_3_sigma(bench):
    nominal, _, Q, b = bench
    cal = fit_hall(nominal, Q, b)
    v, s = cal.values, cal.sigmas
    truth = {"dx_m": TRUE_DP[0], "dy_m": TRUE_DP[1], "dz_m": TRUE_DP[2], "polarization_scale": TRUE_SCALE,
             "offset_x_T": 0.0, "offset_y_T": 0.0, "offset_z_T": 0.0}
    rv = TRUE_ROT.as_rotvec()
    truth.update({"rot_x_rad": rv[0], "rot_y_rad": rv[1], "rot_z_rad": rv[2]})
    for name, value in truth.items():
        assert s[name] > 0
        assert abs(v[name] - value) <= 3 * s[name], (name, v[name], value, s[name])
    assert np.degrees(v["rot_y_rad"]) == pytest.approx(15, abs=1)  # the paper's offset, visibly recovered
    assert cal.residual_rms_after_T < 0.2 * cal.residual_rms_before_T
    assert cal.residual_rms_after_T < 0.05e-3  # down to the noise of a 16-sample mean


def test_calibrated_twin_predicts_held_out_poses(bench, tmp_path):
    nominal, truth, Q, b = bench
    cal = fit_hall(nominal, Q, b)
    path = write_calibration(tmp_path / "cal.toml", nominal, cal, source="synthetic")
    calibrated = Twin(apply_calibration(nominal.setup, load_calibration(path)))
    # held out: the poses of an octant scan at 7.5 mT on a grid offset from the trajectory's
    from twin.studies.scan import grid, run_scan

    scan = run_scan(nominal, field_T=7.5e-3, alpha_y=grid(7.5, 82.5, 15, "alpha_y"), alpha_z=grid(7.5, 82.5, 15, "alpha_z"))
    held = [p.q for p in scan.points if p.reachable]
    assert len(held) >= 30
    B_true = truth.states(np.array(held)).B_sensor
    worst = max(np.degrees(angle_between(a, t)) for a, t in zip(calibrated.states(np.array(held)).B_sensor, B_true))
    assert worst <= 0.5, worst
    before = max(np.degrees(angle_between(a, t)) for a, t in zip(nominal.states(np.array(held)).B_sensor, B_true))
    assert before > 5  # the uncalibrated twin was visibly off
    assert calibrated.setup.calibration.startswith("cal-")


def test_predicted_sigmas_match_the_fit(bench):
    nominal, _, Q, b = bench
    pred = predicted_sigmas(nominal, Q, HallModel(noise_T=0.1e-3 / 4, lsb_T=0.13e-3 / 4))  # 16-sample means
    fit = fit_hall(nominal, Q, b).sigmas
    for k in ("dx_m", "rot_y_rad", "polarization_scale"):
        assert 0.5 < fit[k] / pred[k] < 2, (k, fit[k], pred[k])


def test_an_arc_alone_cannot_identify_everything(bench):
    nominal, _, Q, b = bench
    arc = slice(0, 7)  # the paper's alpha_y 0 -> 90 arc only
    cal = fit_hall(nominal, Q[arc], b[arc])
    assert cal.warnings  # correlations or conditioning flagged
    assert cal.sigmas["dx_m"] > fit_hall(nominal, Q, b).sigmas["dx_m"]


def test_bad_data(bench):
    nominal, _, Q, b = bench
    with pytest.raises(DataError, match="at least"):
        fit_hall(nominal, Q[:3], b[:3])
    bad = b.copy()
    bad[4, 1] = np.nan
    with pytest.raises(DataError, match="point 5"):
        fit_hall(nominal, Q, bad)
    with pytest.raises(DataError, match="look like tesla"):
        fit_hall(nominal, Q, b * 1e-3)  # a file in T read as mT


def _write_hall_csv(path, Q, b, columns=None):
    columns = columns or [*(f"q{i}" for i in range(1, 7)), "bx_mT", "by_mT", "bz_mT"]
    rows = [",".join(columns)] + [",".join(f"{x:.9g}" for x in (*q, *(bi * 1e3))) for q, bi in zip(Q, b)]
    path.write_text("\n".join(rows) + "\n")


@pytest.mark.slow  # a subprocess or a long simulation: not in the quick loop
def test_calibrate_cli_round_trip(bench, tmp_path):
    nominal, _, Q, b = bench
    data = tmp_path / "hall.csv"
    _write_hall_csv(data, Q, b)
    cal = tmp_path / "cal.toml"
    p = subprocess.run([sys.executable, "-m", "magtwin", "calibrate", "fit", str(data), "--out", str(cal), "--json"],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    report = json.loads(p.stdout)
    assert abs(np.degrees(report["values"]["rot_y_rad"]) - 15) < 1
    f = subprocess.run([sys.executable, "-m", "magtwin", "field", "--rad", "--joints", *map(str, Q[3]), "--json",
                        "--calibration", str(cal)], capture_output=True, text=True, timeout=120)
    assert f.returncode == 0, f.stderr
    np.testing.assert_allclose(json.loads(f.stdout)["B_sensor_mT"], b[3] * 1e3, atol=0.4)
    # missing column -> one clear line, no calibration file
    _write_hall_csv(data, Q, b, columns=[*(f"q{i}" for i in range(1, 7)), "bx_mT", "by_mT", "bz"])
    out = tmp_path / "cal2.toml"
    p = subprocess.run([sys.executable, "-m", "magtwin", "calibrate", "fit", str(data), "--out", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "missing column(s) bz_mT" in p.stderr and not out.exists()
    assert len(p.stderr.strip().splitlines()) == 1


def test_a_fitted_gain_is_written_applied_to_readings_and_refused_when_unphysical(bench, tmp_path):
    """A bench whose Hall chip has axis gains and cross-axis terms: the fitted K goes into cal.toml and the bridge
    corrects every reading by it, so measured and predicted fields agree; an unphysical K is never written."""
    from bridge.connect import CalibratedHall, connect_hall
    from bridge.hall import HallReading, HallSensor

    nominal, truth, Q, _ = bench
    K = np.array([[1.03, 0.02, 0.0], [-0.015, 0.97, 0.01], [0.005, 0.0, 1.02]])
    b = truth.states(Q).B_sensor @ K.T  # noiseless, to see the correction exactly
    cal = fit_hall(nominal, Q, b, with_gain=True)
    path = write_calibration(tmp_path / "cal.toml", nominal, cal, source="synthetic")
    calibrated = Twin(apply_calibration(nominal.setup, load_calibration(path)))
    assert np.allclose(calibrated.setup.hall_gain, cal.gain)

    class Replay(HallSensor):  # the chip's raw readings at pose k
        k = 0

        def read(self, n=8):
            return HallReading(b[self.k], np.zeros(3), n, False)

    sensor = connect_hall("sim", calibrated, None)
    assert isinstance(sensor, CalibratedHall)
    sensor.inner = Replay()
    for k in (0, 7, 21):
        sensor.inner.k = k
        np.testing.assert_allclose(sensor.read().B_T, calibrated.state(Q[k]).B_sensor, atol=2e-6)
    bad = fit_hall(nominal, Q, b, with_gain=True)
    bad.gain = np.zeros((3, 3))
    with pytest.raises(DataError, match="not a real sensor"):
        write_calibration(tmp_path / "bad.toml", nominal, bad)
    assert not (tmp_path / "bad.toml").exists()


def test_fits_the_data_cannot_support_are_refused_or_warned(bench, tmp_path):
    nominal, truth, Q, b = bench
    flipped = fit_hall(nominal, Q, -b)  # the sensor mounted upside down, or the cable swapped
    assert any("rotation" in w or "scale" in w for w in flipped.warnings), flipped.warnings
    rotated = fit_hall(nominal, Q, b @ Rotation.from_euler("y", 117, degrees=True).as_matrix().T)
    assert any("117" in w or "rotation is" in w for w in rotated.warnings), rotated.warnings
    negative = fit_hall(nominal, Q, b)
    negative.values["polarization_scale"] = -0.4
    with pytest.raises(DataError, match="not physical"):
        write_calibration(tmp_path / "neg.toml", nominal, negative)


def test_copies_of_one_pose_or_two_poses_write_no_calibration(twin, tmp_path):
    """Copies of one pose (the adversarial run had 74, and 20; 12 here), or two poses, hold too little to calibrate
    anything: both models refuse in one line and no file is written (issue 35, item 14)."""
    from calibration.errors import DataError
    from magtwin.jobs.calibration import calibrate_fit

    q = np.array([0.1, 0.3, -0.6, 0.2, -0.9, 0.4])
    for poses, says in (([q] * 12, "1 distinct pose"), ([q, q + 0.05] * 10, "2 distinct pose")):
        B = twin.states(np.array(poses)).B_sensor * 1e3  # exact readings, as only a simulation gives
        data = tmp_path / "copies.csv"
        data.write_text("q1,q2,q3,q4,q5,q6,bx_mT,by_mT,bz_mT\n" + "".join(
            ",".join(map(str, [*p, *b])) + "\n" for p, b in zip(poses, B)))
        for model in ("sensor", "bench"):
            with pytest.raises(DataError, match=says):
                calibrate_fit(twin.setup, data, out=tmp_path / f"{model}.toml", model=model)
            assert not (tmp_path / f"{model}.toml").exists()


def test_random_readings_are_refused_within_seconds_and_a_perfect_bench_is_said(twin, tmp_path, rng):
    """Random numbers in a Hall CSV ran the whole-bench fit past 200 s; the sensor model's quick fit finds that no
    pose of this setup explains them. Readings of the twin itself (``run --robot sim``) calibrate nothing: said."""
    import time

    from calibration.errors import DataError
    from magtwin.jobs.calibration import calibrate_fit

    Q = rng.uniform(-0.8, 0.8, (40, 6)) * [1, 0.5, 0.5, 1, 1, 1] + [0, 0.2, -0.5, 0, 0, 0]
    data = tmp_path / "random.csv"
    data.write_text("q1,q2,q3,q4,q5,q6,bx_mT,by_mT,bz_mT\n" + "".join(
        ",".join(map(str, [*q, *rng.normal(0, 5, 3)])) + "\n" for q in Q))
    t0 = time.monotonic()
    with pytest.raises(DataError, match="do not follow this setup's field"):
        calibrate_fit(twin.setup, data, out=tmp_path / "cal.toml")
    assert time.monotonic() - t0 < 30 and not (tmp_path / "cal.toml").exists()
    exact = twin.states(Q).B_sensor * 1e3 + rng.normal(0, 0.03, (len(Q), 3))
    data.write_text("q1,q2,q3,q4,q5,q6,bx_mT,by_mT,bz_mT\n" + "".join(
        ",".join(map(str, [*q, *b])) + "\n" for q, b in zip(Q, exact)))
    notes = calibrate_fit(twin.setup, data, out=tmp_path / "cal.toml", model="sensor").notes
    assert any("no error to calibrate" in n for n in notes), notes


@pytest.mark.parametrize("edit, says", [
    (("id = ", 'id = ""'), 'calibration.id: must be the id magtwin wrote ("cal-" and a content hash)'),
    (("offset_mT = ", "offset_mT = [1e9, 0, 0]"), "hall.offset_mT: a Hall offset"),
    (("position_m = ", "position_m = [0.5, 0.2, 0.3]"), "from where the setup has it (at most 25 mm)"),
])
def test_a_calibration_with_absurd_values_is_refused_in_one_line(bench, tmp_path, edit, says):
    nominal, truth, Q, b = bench
    path = write_calibration(tmp_path / "cal.toml", nominal, fit_hall(nominal, Q, b), source="synthetic")
    key, replacement = edit
    lines = [replacement if line.startswith(key) else line for line in path.read_text().splitlines()]
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError, match=re.escape(says)):
        apply_calibration(nominal.setup, load_calibration(path))


def test_with_a_gain_the_sensors_turn_stays_in_its_pose(bench, tmp_path):
    """Issue 35, item 14: ``--model sensor --gain`` moved the sensor's 15 deg turn into the gain matrix. The gain is
    the chip's symmetric part; the turn is the sensor's, and the written file loads."""
    nominal, truth, Q, _ = bench
    P = np.array([[1.02, 0.01, 0.0], [0.01, 0.98, 0.005], [0.0, 0.005, 1.01]])  # a chip's gains and cross-axis terms
    b = truth.states(Q).B_sensor @ P.T
    cal = fit_hall(nominal, Q, b, with_gain=True)
    assert np.degrees(cal.values["rot_y_rad"]) == pytest.approx(15, abs=0.1)
    common = np.cbrt(np.linalg.det(cal.gain) / np.linalg.det(P))  # a common gain is the polarization scale's
    np.testing.assert_allclose(cal.gain / common, P, atol=2e-3)
    load_calibration(write_calibration(tmp_path / "cal.toml", nominal, cal, source="synthetic"))


@pytest.mark.parametrize("edit, says", [
    ((r"\ngain = \[\[.*\]\]", "\ngain = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]"),
     "turns the field by 90.0 deg"),
    ((r"residual_rms_after_mT = [0-9.e-]+", "residual_rms_after_mT = inf"), "residual_rms_after_mT"),
    ((r"n_points = \d+", "n_points = -5"), "n_points"),
    ((r"(\[fit\.sigma\]\n\w+) = [0-9.e-]+", r"\1 = -0.001"), "a standard error is >= 0"),
])
def test_a_calibration_file_with_impossible_values_does_not_load(bench, tmp_path, edit, says):
    import re

    nominal, _, Q, b = bench
    from calibration.bench.fit import fit_bench

    path = write_calibration(tmp_path / "cal.toml", nominal, fit_bench(nominal, Q, b), source="synthetic")
    text = path.read_text()
    changed = re.sub(edit[0], edit[1], text, count=1)
    assert changed != text
    path.write_text(changed)
    with pytest.raises(DataError, match=says):
        load_calibration(path)
