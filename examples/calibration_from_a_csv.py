"""A Hall calibration from a CSV (columns q1..q6 in rad, bx_mT, by_mT, bz_mT in the sensor frame): fit the sensor
pose, polarization and Hall offset, write cal.toml, and use the calibrated twin.

Without a CSV the script makes one, as a lab would with `magtwin runlog csv`: the calibration trajectory run on a
simulated bench whose sensor is turned 15 deg about y and whose magnet is 3 % weak.

Run: python examples/calibration_from_a_csv.py [HALL.csv] [OUT_DIR]
"""
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

import magtwin
from calibration.bench.trajectory import calibration_trajectory
from twin.bench.hall_model import HallModel


def make_csv(path: Path, nominal) -> None:
    true_sensor = magtwin.SensorPose(position_m=tuple(nominal.sensor_pos + [0.002, 0, 0]),
                                     rpy_rad=(0.0, np.radians(15), 0.0))
    magnet = replace(nominal.setup.tool.magnet, polarization_T=nominal.setup.tool.magnet.polarization_T * 0.97,
                     grade=None)
    truth = magtwin.Twin(replace(nominal.setup, sensor=true_sensor, tool=replace(nominal.setup.tool, magnet=magnet)))
    Q = np.array([s.q for s in calibration_trajectory(nominal) if s.q is not None])
    B = np.array([HallModel().reading(b, 8, np.random.default_rng(k)) for k, b in enumerate(truth.states(Q).B_sensor)])
    rows = ["q1,q2,q3,q4,q5,q6,bx_mT,by_mT,bz_mT"] + [",".join(f"{v:.9g}" for v in (*q, *b * 1e3)) for q, b in zip(Q, B)]
    path.write_text("\n".join(rows) + "\n")


def calibrate(out: Path) -> None:
    nominal = magtwin.Twin()
    csv = Path(sys.argv[1]) if len(sys.argv) > 1 else out / "hall.csv"
    if len(sys.argv) <= 1:
        make_csv(csv, nominal)
    Q, B = magtwin.read_hall_data(csv)
    cal = magtwin.fit_hall(nominal, Q, B)
    path = magtwin.write_calibration(out / "cal.toml", nominal, cal, source=str(csv))
    calibrated = magtwin.Twin(magtwin.apply_calibration(nominal.setup, magtwin.load_calibration(path)))
    print(f"{len(Q)} readings: alpha_y offset {np.degrees(cal.values['rot_y_rad']):.2f} "
          f"+- {np.degrees(cal.sigmas['rot_y_rad']):.2f} deg, polarization x{cal.values['polarization_scale']:.4f}, "
          f"residual {cal.residual_rms_before_T * 1e3:.2f} -> {cal.residual_rms_after_T * 1e3:.3f} mT; wrote {path}")
    print(f"the calibrated twin at the first pose: {np.round(calibrated.state(Q[0]).B_sensor * 1e3, 3).tolist()} mT")


if len(sys.argv) > 2:
    calibrate(Path(sys.argv[2]))
else:  # no folder given: a temporary one, removed at the end (give OUT_DIR to keep cal.toml)
    with tempfile.TemporaryDirectory(prefix="magtwin-cal-") as folder:
        calibrate(Path(folder))
