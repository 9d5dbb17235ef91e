"""The whole-bench calibration against a bench built here from magpylib objects (not the twin's field code):
each parameter recovered, degeneracies reported, held-out poses predicted, the designed trajectory better than
the paper-arc one, the calibrated twin equal to the fit's model, old calibration files loading."""
import json
import subprocess
import sys

import magpylib as magpy
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from calibration.bench.design import candidate_poses, design_trajectory
from calibration.bench.fit import (
    BY_NAME,
    BenchModel,
    NoiseModel,
    fit_bench,
    identified_columns,
    nominal_values,
    parameters_for,
)
from calibration.bench.trajectory import calibration_trajectory
from calibration.calfile import apply_calibration, load_calibration, write_calibration
from twin.bench.magnet import MagnetSpec, ToolSpec
from twin.bench.setup import Setup
from twin.core.rotations import angle_between
from twin.model.twin import Twin

pytestmark = pytest.mark.xdist_group("test_bench_fit")  # one worker: its module fixtures are built once, not once per worker


MAGNETISATION = Rotation.from_rotvec(np.radians([0.0, 5.0 * np.cos(0.7), 5.0 * np.sin(0.7)]))  # 5 deg
HOLDER = Rotation.from_rotvec(np.radians([0.0, -0.6, 0.8]))  # 1 deg
HOLDER_OFFSET_M = np.array([0.00017, -0.00021, 0.00012])  # 0.3 mm
JOINT_ZERO_RAD = np.radians([0.0, 0.15, -0.15, 0.15, -0.15, 0.0])
SENSOR_DP_M = np.array([0.0015, -0.001, 0.0007])
SENSOR_ROT = Rotation.from_euler("yz", [15.0, 2.0], degrees=True)
K = np.array([[1.008, 0, 0], [0.006, 0.995, 0], [-0.004, 0.008, 1.004]])


class MagpylibBench:
    """The truth: the twin's arm kinematics (joint zeros added), then a plain magpylib cylinder seated in its
    holder and magnetised off its axis, read by a magpylib Sensor where the chip really is, through K."""

    def __init__(self, nominal: Twin, magnetisation=MAGNETISATION, holder=HOLDER, holder_offset_m=HOLDER_OFFSET_M,
                 polarization_scale: float = 1.0, compliance=None):
        self.nominal, self.holder, self.holder_offset_m = nominal, holder, np.asarray(holder_offset_m, float)
        self.compliance = compliance  # (6,) rad/(N m): the arm sags (tests/gravity.py), or None: rigid
        m = nominal.setup.tool.magnet
        self.J = polarization_scale * m.polarization_T * (holder * magnetisation).apply([1.0, 0, 0])  # nominal frame
        self.dims = (m.diameter_m, m.length_m)
        self.p = nominal.sensor_pos + SENSOR_DP_M
        self.R = SENSOR_ROT.as_matrix() @ nominal.sensor_rot

    def field(self, Q) -> np.ndarray:
        Q = np.atleast_2d(np.asarray(Q, float)) + JOINT_ZERO_RAD
        if self.compliance is not None:
            from gravity import sagged

            Q = sagged(self.nominal, Q, self.compliance)
        _, _, pos, rot = self.nominal.kinematic_poses(Q)
        centre = pos + rot @ self.holder_offset_m
        orientation = Rotation.from_matrix(rot) * self.holder  # the magnet's own frame: x its geometric axis
        # magpylib's cylinder axis is its local z; local polarization turned into the tilted magnet's frame
        z_to_x = Rotation.from_euler("y", 90, degrees=True)
        J_local = (self.holder * z_to_x).inv().apply(self.J)
        magnet = magpy.magnet.Cylinder(dimension=self.dims, polarization=J_local, position=centre,
                                       orientation=orientation * z_to_x)
        sensor = magpy.Sensor(position=self.p, orientation=Rotation.from_matrix(self.R))
        return np.atleast_2d(magpy.getB(magnet, sensor))

    def readings(self, Q, rng, samples: int = 16) -> np.ndarray:
        B = self.field(Q) @ K.T
        noisy = B[:, None, :] + rng.normal(0, 0.1e-3, (len(B), samples, 3))
        return np.mean(np.round(noisy / 0.13e-3) * 0.13e-3, axis=1)


@pytest.fixture(scope="module")
def nominal():
    return Twin(Setup(tool=ToolSpec(magnet=MagnetSpec(hole="none"))))


@pytest.fixture(scope="module")
def fitted(nominal):
    design = design_trajectory(nominal, noise=NoiseModel(joint_rad=0.0))
    truth = MagpylibBench(nominal)
    b = truth.readings(design.Q, np.random.default_rng(3))
    return design, truth, fit_bench(nominal, design.Q, b, noise=NoiseModel(joint_rad=0.0))


def _moment_tilt(values) -> np.ndarray:
    return Rotation.from_rotvec([values[f"moment_tilt_{a}_rad"] for a in "xyz"]).apply([1.0, 0, 0])


def test_every_identified_parameter_is_within_two_sigma_of_the_truth(nominal, fitted):
    _, _, cal = fitted
    rv = SENSOR_ROT.as_rotvec()
    truth = {"dx_m": SENSOR_DP_M[0], "dy_m": SENSOR_DP_M[1], "dz_m": SENSOR_DP_M[2], "rot_x_rad": rv[0],
             "rot_y_rad": rv[1], "rot_z_rad": rv[2], "polarization_scale": np.prod(np.diag(K)) ** (1 / 3),
             "seat_dx_m": HOLDER_OFFSET_M[0], "seat_dy_m": HOLDER_OFFSET_M[1], "seat_dz_m": HOLDER_OFFSET_M[2],
             **{f"seat_tilt_{a}_rad": v for a, v in zip("xyz", HOLDER.as_rotvec())},  # the octupole-order rest
             **{f"joint_zero_{i}_rad": JOINT_ZERO_RAD[i - 1] for i in range(2, 6)}}
    identified = set(cal.identified)
    assert {"rot_y_rad", "moment_tilt_y_rad", "moment_tilt_z_rad", "seat_dy_m", "seat_dz_m"} <= identified
    assert sum(n.startswith("joint_zero") for n in identified) >= 3
    z = {}
    for name in identified:
        if name.startswith(("gain", "cross", "moment_tilt")):
            continue  # checked as the matrix and the moment's direction below
        expected = truth.get(name, BY_NAME[name].nominal)  # links, offsets: no error on this bench
        z[name] = (cal.values[name] - expected) / cal.sigmas[name]
    # ~30 parameters: a right standard error puts 95 % within 2 sigma, and all within 3.5 sigma (a wrong one, or a
    # bias, does not)
    assert max(abs(v) for v in z.values()) < 3.5, z
    assert np.mean([abs(v) < 2 for v in z.values()]) >= 0.9, z
    # the moment's direction: magnetisation and holder tilt together, the identified combination
    err = np.degrees(angle_between(_moment_tilt(cal.values), (HOLDER * MAGNETISATION).apply([1.0, 0, 0])))
    sigma = np.degrees(np.hypot(cal.sigmas["moment_tilt_y_rad"], cal.sigmas["moment_tilt_z_rad"]))
    assert err <= 2 * sigma
    K_true = K / np.prod(np.diag(K)) ** (1 / 3)  # the gains relative to their geometric mean
    assert np.abs(cal.gain - K_true).max() < 2e-3


def test_degenerate_parameters_are_reported_as_such(fitted):
    _, _, cal = fitted
    for name in ("joint_zero_1_rad", "joint_zero_6_rad", "moment_tilt_x_rad", "gain_x"):
        assert cal.status[name].startswith("degenerate: ")
        assert cal.sigmas[name] is None and cal.values[name] == BY_NAME[name].nominal


def test_held_out_poses_are_predicted(nominal, fitted):
    design, truth, cal = fitted
    Q = candidate_poses(nominal)
    Q = Q[np.random.default_rng(0).choice(len(Q), 120, replace=False)]  # other rolls and arm configurations
    true = truth.field(Q) @ K.T
    pred = cal.predict(Q)
    angle = np.degrees(angle_between(pred, true))
    magnitude = np.abs(np.linalg.norm(pred, axis=1) / np.linalg.norm(true, axis=1) - 1)
    assert np.median(angle) <= 0.3 and angle.max() <= 0.6
    assert magnitude.max() <= 0.01
    before = np.degrees(angle_between(nominal.states(Q).B_sensor, true))
    assert np.median(before) > 5 * np.median(angle)  # the nominal twin is far off: the fit did the work


def _held_roll_line(nominal) -> np.ndarray:
    """Poses along one line to the sensor, the magnet pointing at it, its roll held in the world: the magnet
    translated, never turned."""
    from twin.kinematics.pose_ik import PoseIK

    ik, u = PoseIK(nominal), np.array([-0.55, -0.2, 0.81]) / np.linalg.norm([-0.55, -0.2, 0.81])
    Q, ref = [], None
    for r in np.linspace(0.075, 0.14, 12):
        sol = ik.solve(nominal.sensor_pos + r * u, -u, q_start=Q[-1] if Q else None)
        assert sol.ok
        q = sol.q.copy()
        R = nominal.kinematic_poses(q[None])[3][0]
        ref = R[:, 1] if ref is None else ref
        q[5] += np.arctan2(np.cross(R[:, 1], ref) @ R[:, 0], R[:, 1] @ ref) * ik._roll_sense  # same world roll
        Q.append(q)
    Q = np.array(Q)
    R = nominal.kinematic_poses(Q)[3]
    assert np.abs(R - R[0]).max() < 1e-9  # one orientation throughout
    return Q


def test_a_trajectory_without_wrist_rolls_cannot_see_the_moment_tilt(nominal):
    """Magnet poses that only translate along its axis: a tilted moment turns every field as a turned sensor
    does (docs/calibration.md section 3), so the tilt is not identified; the same poses at four wrist rolls
    identify both of its components."""
    Q = _held_roll_line(nominal)
    names = [p.name for p in parameters_for(nominal) if not p.degenerate]
    prior = np.array([BY_NAME[n].prior / BY_NAME[n].scale for n in names])
    noise = NoiseModel()

    def identified(Q):
        model, x = BenchModel(nominal, Q), nominal_values()
        J = np.einsum("nij,njk->nik", model.whitening(x, noise), model.jacobian(x, names)).reshape(-1, len(names))
        return {names[i] for i in identified_columns(J, prior)[0]}

    tilts = {"moment_tilt_y_rad", "moment_tilt_z_rad"}
    assert not tilts & identified(Q)
    rolled = np.concatenate([Q + np.eye(6)[5] * roll for roll in (0.0, np.pi / 2, -np.pi / 2, np.pi)])
    assert tilts <= identified(rolled)


def test_the_designed_plan_beats_the_paper_arcs_on_predicted_uncertainty(nominal):
    arcs = np.array([s.q for s in calibration_trajectory(nominal) if s.q is not None])
    design = design_trajectory(nominal, len(arcs))
    names = [p.name for p in parameters_for(nominal) if not p.degenerate]
    noise = NoiseModel()

    def log_det(Q):
        model, x = BenchModel(nominal, Q), nominal_values()
        J = np.einsum("nij,njk->nik", model.whitening(x, noise), model.jacobian(x, names)).reshape(-1, len(names))
        prior = np.array([BY_NAME[n].prior / BY_NAME[n].scale for n in names])
        return np.linalg.slogdet(J.T @ J + np.diag(1 / prior**2))[1]

    assert len(design.Q) == len(arcs)
    assert log_det(design.Q) > log_det(arcs) + 10  # e^10 times the information volume
    assert all(design.predicted_sigma[n] is not None for n in ("moment_tilt_y_rad", "moment_tilt_z_rad", "seat_dy_m"))
    assert all(s.target and s.target["B_target_mT"] for s in design.stops)  # every measuring waypoint has a target


def test_the_calibrated_twin_is_the_fit_s_model(nominal, fitted, tmp_path):
    design, _, cal = fitted
    path = write_calibration(tmp_path / "cal.toml", nominal, cal, source="magpylib bench")
    twin = Twin(apply_calibration(nominal.setup, load_calibration(path)))
    Q = np.clip(design.Q[:40] + 0.03, *(twin.joint_range + [[0.01, -0.01]]).T)
    # 10 nT: the fit bends the arm by gravity on the drawn links (its link offsets of a fraction of a millimetre
    # move the masses by as much, a part in a thousand of a sag of a milliradian); the twin on its corrected links
    assert np.abs(twin.hall_reading(twin.states(Q).B_sensor) - cal.predict(Q)).max() < 1e-8
    loaded = load_calibration(path)
    assert loaded.calibration.model == "bench" and "moment_tilt_y_rad" in loaded.fit.identified


def test_field_command_reports_the_predicted_reading(nominal, fitted, tmp_path):
    design, _, cal = fitted
    path = write_calibration(tmp_path / "cal.toml", nominal, cal)
    tool = tmp_path / "tool.toml"
    tool.write_text("[magnet]\ndiameter_mm = 30.0\nlength_mm = 30.0\ngrade = \"N52\"\nhole = \"none\"\n")
    q = design.Q[5]
    p = subprocess.run([sys.executable, "-m", "magtwin", "field", "--tool", str(tool), "--calibration", str(path),
                        "--rad", "--json", "--joints", *map(str, q)], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert np.allclose(out["B_sensor_mT"], cal.predict(q[None])[0] * 1e3, atol=1e-5)
    assert not np.allclose(out["B_sensor_mT"], out["B_field_sensor_mT"], atol=1e-3)  # the gains are applied


def test_a_calibration_file_from_before_the_bench_model_loads(tmp_path):
    old = tmp_path / "old.toml"
    old.write_text('[calibration]\nid = "cal-3f2a9c1d"\nn_points = 42\n\n[sensor]\nposition_m = [0.382, 0.079, 0.1005]\n'
                   'rpy_deg = [2.85, 15.2, -0.35]\n\n[magnet]\npolarization_scale = 0.9718\n\n[hall]\n'
                   'offset_mT = [-0.014, -0.015, -0.003]\ngain = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\n')
    setup = apply_calibration(Setup(), load_calibration(old))
    assert setup.tool.seat.is_ideal and setup.arm.is_nominal and setup.calibration == "cal-3f2a9c1d"
    assert Twin(setup).sensor_pos == pytest.approx([0.382, 0.079, 0.1005])


@pytest.mark.parametrize("section, text", [("magnet", "moment_tilt_deg = [0, 30, 0]"),
                                           ("arm", "joint_zero_deg = [0, 5, 0, 0, 0, 0]")])
def test_a_calibration_no_bench_has_is_refused_in_one_line(tmp_path, section, text):
    bad = tmp_path / "bad.toml"
    bad.write_text(f'[calibration]\nid = "cal-00000001"\n\n[sensor]\nposition_m = [0.38, 0.08, 0.1]\n'
                   f'rpy_deg = [0, 0, 0]\n\n[{section}]\n{text}\n')
    p = subprocess.run([sys.executable, "-m", "magtwin", "field", "--calibration", str(bad), "--joints", "0", "0",
                        "0", "0", "0", "0"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and "Traceback" not in p.stderr


def _csv(path, Q, b):
    path.write_text("q1,q2,q3,q4,q5,q6,bx_mT,by_mT,bz_mT\n" + "\n".join(
        ",".join(f"{v:.9f}" for v in [*q, *(r * 1e3)]) for q, r in zip(Q, b)) + "\n")
    return path


def test_a_magnet_swap_is_refitted_on_a_short_trajectory(nominal, fitted, tmp_path, capsys):
    """A new magnet (magnetised 4 deg off in another direction, seated otherwise, 3 % weaker) on the calibrated
    bench: calibrate plan --only magnet designs 20 poses, calibrate fit --only magnet --base refits the magnet on
    them keeping the arm, sensor and chip, and held-out poses (other rolls and arm configurations) are predicted
    within a median 0.2 deg and at worst 0.5 deg. Measured: 0.052 / 0.174 deg (median / worst), against 0.024 /
    0.087 deg for a full refit on the whole-bench design and 3.3 / 8.9 deg with the old magnet's calibration."""
    from calibration.calfile import setup_from_options
    from magtwin.cli import main
    from magtwin.jobs.calibration import calibrate_plan
    from twin.bench.setup_file import SetupOptions
    from twin.planning.plans import Plan

    design, _, cal = fitted
    base = write_calibration(tmp_path / "cal.toml", nominal, cal, source="magpylib bench")
    new = MagpylibBench(nominal, Rotation.from_rotvec(np.radians([0.0, -4.0 * np.sin(0.3), 4.0 * np.cos(0.3)])),
                        Rotation.from_rotvec(np.radians([0.0, 0.5, -0.6])), [-0.0002, 0.00015, 0.0001], 0.97)
    options = dict(magnet={"hole": "none"})
    calibrate_plan(setup_from_options(SetupOptions(**options, base=str(base))), only="magnet",
                   out=tmp_path / "plan.json")
    Q = np.array([w.q for w in Plan.load(tmp_path / "plan.json").waypoints])
    assert len(Q) <= 25
    hall = _csv(tmp_path / "hall_new.csv", Q, new.readings(Q, np.random.default_rng(8)))
    args = ["calibrate", "fit", str(hall), "--hole", "none", "--only", "magnet"]
    assert main([*args, "--base", str(base), "--out", str(tmp_path / "new.toml"), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert set(report["identified"]) <= set(report["values"]) and "polarization_scale" in report["identified"]
    swapped = Twin(setup_from_options(SetupOptions(**options, calibration=str(tmp_path / "new.toml"))))
    kept = load_calibration(tmp_path / "new.toml")
    assert kept.calibration.base == load_calibration(base).calibration.id
    assert kept.arm == load_calibration(base).arm and kept.hall == load_calibration(base).hall

    Q_held = candidate_poses(nominal)
    Q_held = Q_held[np.random.default_rng(1).choice(len(Q_held), 120, replace=False)]
    true = new.field(Q_held) @ K.T
    short = np.degrees(angle_between(swapped.hall_reading(swapped.states(Q_held).B_sensor), true))
    full = fit_bench(nominal, design.Q, new.readings(design.Q, np.random.default_rng(9)), noise=NoiseModel(joint_rad=0.0))
    reference = np.degrees(angle_between(full.predict(Q_held), true))
    assert np.median(short) <= 2 * np.median(reference) + 0.03  # near what a full refit gives
    stale = np.degrees(angle_between(cal.predict(Q_held), true))  # the old magnet's calibration
    assert np.median(short) <= 0.2 and short.max() <= 0.5
    assert np.median(stale) > 3 * np.median(short)  # the old magnet's calibration does not do for the new one

    for extra, why in ((["--out", str(tmp_path / "x.toml")], "name it with --base"),
                       (["--base", str(base), "--calibration", str(base), "--out", str(tmp_path / "x.toml")],
                        "give only --base"),
                       (["--base", str(base), "--out", str(base)], "--out is --base")):
        assert main([*args, *extra]) == 2
        assert why in capsys.readouterr().err


def test_the_nv_s_magnitudes_tell_the_chip_s_gain_from_the_polarization(nominal, tmp_path, capsys):
    """A chip whose gain is 1 % high on every axis: the Hall readings alone put it in the polarization (|B| 1 %
    high); six NV magnitudes at other poses, fitted jointly, find the common gain and |B| within 0.2 %. The
    magnitudes come from the NV's lines (the spin Hamiltonian's eigenvalues, ``transition_frequencies``), read back
    by ``magnitudes_from_lines``. Measured: |B| at held-out poses 1.26 % high (median) from the Hall alone, within
    0.007 % (median) and 0.057 % (worst) jointly."""
    from calibration.bench.fit import magnitudes_from_lines
    from calibration.nv.spin import D_HZ, GAMMA_HZ_PER_T, transition_frequencies

    design = design_trajectory(nominal, noise=NoiseModel(joint_rad=0.0))
    truth = MagpylibBench(nominal)
    rng = np.random.default_rng(4)
    b = truth.readings(design.Q, rng) * 1.01  # the chip's common gain
    Q_nv = design.Q[np.linspace(0, len(design.Q) - 1, 6).astype(int)] + [0, 0, 0, 0, 0, 0.4]  # six, other rolls
    B_nv = truth.field(Q_nv)
    axis = np.array([1.0, 1.0, 1.0]) / np.sqrt(3)  # the NV's axis in the sensor frame
    along = B_nv @ axis
    across = np.linalg.norm(B_nv - along[:, None] * axis, axis=1)
    lines = transition_frequencies(np.c_[across, np.zeros(len(along)), along], D_HZ, 0.0, GAMMA_HZ_PER_T)
    lines += rng.normal(0, 50e3, lines.shape)  # 0.05 MHz per line
    magnitudes = magnitudes_from_lines(Q_nv, lines[:, 0], lines[:, 1], 50e3, D_HZ, GAMMA_HZ_PER_T)
    np.testing.assert_allclose(magnitudes.B_T, np.linalg.norm(B_nv, axis=1), rtol=1e-3)

    Q_held = candidate_poses(nominal)[::97]
    true = np.linalg.norm(truth.field(Q_held), axis=1)
    errors = {}
    for name, extra in (("hall", None), ("joint", magnitudes)):
        cal = fit_bench(nominal, design.Q, b, noise=NoiseModel(joint_rad=0.0), magnitudes=extra)
        errors[name] = np.abs(np.linalg.norm(cal.predict_field(Q_held), axis=1) / true - 1)
        if extra is not None:
            assert "gain_common" in cal.identified
            common = 1.01 * np.prod(np.diag(K)) ** (1 / 3) - 1  # the 1 % and K's own geometric mean
            assert cal.values["gain_common"] == pytest.approx(common, abs=2 * cal.sigmas["gain_common"])
            assert cal.values["polarization_scale"] == pytest.approx(1.0, abs=2e-3)  # the magnet's own, at last
    assert np.median(errors["hall"]) > 0.008  # the Hall alone: the chip's 1 % in |B|
    assert errors["joint"].max() < 0.002  # with the NV: within 0.2 %

    from magtwin.cli import main  # the same from the command line: the file's gain carries the chip's 1 %

    hall, nv = _csv(tmp_path / "hall.csv", design.Q, b), tmp_path / "nv.csv"
    nv.write_text("q1,q2,q3,q4,q5,q6,nu1_MHz,nu2_MHz\n" + "\n".join(
        ",".join(f"{v:.9f}" for v in [*q, *(f / 1e6)]) for q, f in zip(Q_nv, lines)) + "\n")
    args = ["calibrate", "fit", str(hall), "--hole", "none", "--odmr", str(nv), "--out", str(tmp_path / "cal.toml")]
    assert main([*args, "--json"]) == 0
    assert "gain_common" in json.loads(capsys.readouterr().out)["identified"]
    gain = np.array(load_calibration(tmp_path / "cal.toml").hall.gain)
    assert np.linalg.det(gain) ** (1 / 3) == pytest.approx(1.01 * np.prod(np.diag(K)) ** (1 / 3), abs=1.5e-3)
    assert main([*args, "--model", "sensor"]) == 2 and "--model bench" in capsys.readouterr().err
    swapped_lines = tmp_path / "nv_swapped.csv"  # nu1 and nu2 the wrong way round: one line, nothing written
    swapped_lines.write_text("q1,q2,q3,q4,q5,q6,nu1_MHz,nu2_MHz\n" + ",".join(
        f"{v:.9f}" for v in [*Q_nv[0], lines[0, 1] / 1e6, lines[0, 0] / 1e6]) + "\n" + nv.read_text().split("\n", 2)[2])
    bad = ["calibrate", "fit", str(hall), "--hole", "none", "--odmr", str(swapped_lines), "--out", str(tmp_path / "x.toml")]
    assert main(bad) == 2 and "0 < nu1 < nu2" in capsys.readouterr().err and not (tmp_path / "x.toml").exists()
