"""The second arm's base registered through the sensor the arms share, with the first arm parked: a bench whose
second base stands 3.7 mm and 0.46 deg off its drawing, its readings from a twin of the true bench."""
from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from calibration.arms import register_arm, registered_base
from calibration.bench.trajectory import calibration_trajectory
from twin.bench.ned2 import HOME
from twin.bench.setup import BasePose
from twin.bench.setup_file import SetupOptions, build_setup
from twin.model.arms import Arms

TWO_ARMS = Path(__file__).resolve().parents[1] / "examples" / "two_arms_free.toml"


def test_the_registration_inverts_a_known_transform():
    """B = P P_b^-1 B_nom: an arm whose base is B sees the sensor at P_b = B_nom B^-1 P."""
    nominal = BasePose.from_mm_deg([700, 0, 0, 0, 0, 180])
    true = BasePose.from_mm_deg([705, 3, -2, 1, -2, 178])
    p, R = np.array([0.35, 0.01, 0.15]), BasePose.from_mm_deg([0, 0, 0, 5, 10, 20]).rotation
    seen = nominal.to_world(true.to_base(p)), nominal.rotation @ true.rotation.T @ R
    got = registered_base((p, R), seen, nominal)
    np.testing.assert_allclose(got.mm_deg, true.mm_deg, atol=1e-9)


def test_the_second_base_is_fitted_with_the_first_arm_parked():
    setup, _ = build_setup(SetupOptions(setup_file=str(TWO_ARMS)))
    arms = Arms(setup)
    true_b = BasePose.from_mm_deg([703.0, -2.0, 1.0, 0.1, 0.2, 180.4])
    truth = Arms(replace(setup, arms=(setup.arms[0], replace(setup.arms[1], base=true_b))))
    Q = np.array([s.q for s in calibration_trajectory(arms.twins[1]) if s.q is not None])
    rng = np.random.default_rng(0)
    readings = np.array([truth.field_sensor([HOME, q]) for q in Q]) + rng.normal(0, 20e-6, (len(Q), 3))
    reg = register_arm(arms, 1, [HOME, None], Q, readings, (arms.sensor_pos, arms.sensor_rot), np.zeros(3))
    assert np.linalg.norm(reg.base.position - true_b.position) < 0.3e-3
    assert math.degrees(np.arccos((np.trace(reg.base.rotation @ true_b.rotation.T) - 1) / 2)) < 0.1
    assert np.linalg.norm(reg.parked_field_T) > 0.5e-3  # the parked magnet is seen ...
    assert reg.offset_mismatch_T < 0.05e-3  # ... and accounted for
    assert reg.shift_m == pytest.approx(true_b.position - setup.arms[1].base.position, abs=0.3e-3)


def test_calibrate_register_from_the_command_line(tmp_path, capsys):
    import json

    from magtwin.cli import main

    setup, _ = build_setup(SetupOptions(setup_file=str(TWO_ARMS)))
    arms = Arms(setup)
    true_b = BasePose.from_mm_deg([702.0, 1.5, -1.0, 0.0, -0.1, 179.7])
    truth = Arms(replace(setup, arms=(setup.arms[0], replace(setup.arms[1], base=true_b))))
    Q = np.array([s.q for s in calibration_trajectory(arms.twins[1]) if s.q is not None])
    park = np.array(HOME) + [2.8, 0, 0, 0, 0, 0]  # turned away: a few tens of uT at the sensor
    readings = np.array([truth.field_sensor([park, q]) for q in Q]) + np.random.default_rng(1).normal(0, 20e-6, (len(Q), 3))
    csv = tmp_path / "hall_b.csv"
    csv.write_text("q1,q2,q3,q4,q5,q6,bx_mT,by_mT,bz_mT\n" + "\n".join(
        ",".join(f"{v:.9f}" for v in [*q, *(b * 1e3)]) for q, b in zip(Q, readings)) + "\n")
    out = tmp_path / "reg.json"
    assert main(["calibrate", "register", str(csv), "--setup", str(TWO_ARMS), "--arm", "b", "--parked-joints",
                 *map(str, park), "--rad", "--out", str(out), "--json"]) == 0
    got = json.loads(out.read_text())
    np.testing.assert_allclose(got["base_mm_deg"][:3], true_b.mm_deg[:3], atol=0.3)
    assert got["offset_mismatch_mT"] < 0.05 and got["format"] == "magtwin.arm-registration"
    assert main(["calibrate", "register", str(csv), "--setup", str(TWO_ARMS), "--arm", "a", "--parked-joints",
                 *map(str, park), "--rad"]) == 2
    assert "one of the further arms b" in capsys.readouterr().err


def test_the_first_arm_is_calibrated_with_the_other_parked_and_its_field_is_not_the_offset(tmp_path, capsys):
    """calibrate fit on a setup of two arms: refused without --parked-joints; with them, the file's Hall offset is
    the chip's own (the parked magnet's field taken off), and the calibration applies to the setup of two."""
    import json

    from calibration.calfile import apply_calibration, load_calibration
    from magtwin.cli import main

    setup, _ = build_setup(SetupOptions(setup_file=str(TWO_ARMS)))
    arms = Arms(setup)
    offset = np.array([0.02e-3, -0.03e-3, 0.01e-3])  # the chip's own, sensor frame
    Q = np.array([s.q for s in calibration_trajectory(arms.twins[0]) if s.q is not None])
    park = np.array(HOME)  # not turned away: 0.8 mT of the other magnet at the sensor
    readings = np.array([arms.field_sensor([q, park]) for q in Q]) + offset
    readings += np.random.default_rng(2).normal(0, 10e-6, readings.shape)
    csv = tmp_path / "hall_a.csv"
    csv.write_text("q1,q2,q3,q4,q5,q6,bx_mT,by_mT,bz_mT\n" + "\n".join(
        ",".join(f"{v:.9f}" for v in [*q, *(b * 1e3)]) for q, b in zip(Q, readings)) + "\n")
    args = ["calibrate", "fit", str(csv), "--setup", str(TWO_ARMS), "--model", "sensor", "--out", str(tmp_path / "a.toml")]
    assert main(args) == 2 and "--parked-joints" in capsys.readouterr().err
    assert main([*args, "--parked-joints", *map(str, park), "--rad", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert np.linalg.norm(report["parked_field_mT"]) > 0.5
    cal = load_calibration(tmp_path / "a.toml")
    np.testing.assert_allclose(np.array(cal.hall.offset_mT) * 1e-3, offset, atol=5e-6)
    calibrated = Arms(apply_calibration(setup, cal))  # the sum of both magnets then predicts the readings
    predicted = np.array([calibrated.field_sensor([q, park]) for q in Q[:5]])
    np.testing.assert_allclose(predicted, readings[:5], atol=40e-6)
