"""A QCoDeS measurement: sweep theta at a fixed 5 mT with the robot as a vector magnet (AMI430 3D parameter
names), recording the Hall sensor's measured field with ``dond`` in a qcodes.dataset database.

Needs the `qcodes` extra. Run: python examples/qcodes_theta_sweep.py [DB_FILE]
"""
import sys
import tempfile
from pathlib import Path

from qcodes.dataset import LinSweep, dond, initialise_or_create_database_at, load_or_create_experiment

from magtwin.qcodes import RobotVectorMagnet


def sweep(db: Path) -> None:
    initialise_or_create_database_at(db)
    experiment = load_or_create_experiment("theta_sweep", sample_name="nv")
    magnet = RobotVectorMagnet("robot_magnet", robot="sim", scene="confocal", hall="sim")
    try:
        magnet.spherical([5e-3, 20.0, 30.0])  # T, deg, deg (sensor frame)
        dataset, _, _ = dond(LinSweep(magnet.theta, 20.0, 70.0, 6), magnet.field_measured, exp=experiment,
                             show_progress=False)
        data = dataset.get_parameter_data()["robot_magnet_field_measured"]
        for theta, B in zip(data["robot_magnet_theta"], data["robot_magnet_field_measured"]):
            print(f"theta {theta:5.1f} deg: measured |B| {B * 1e3:.3f} mT")
    finally:
        magnet.close()


if len(sys.argv) > 1:
    sweep(Path(sys.argv[1]))
else:  # no database given: a temporary one, removed at the end (give DB_FILE to keep it)
    with tempfile.TemporaryDirectory(prefix="magtwin-qcodes-") as folder:
        sweep(Path(folder) / "sweep.db")
