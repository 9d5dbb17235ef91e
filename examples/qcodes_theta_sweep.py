"""A QCoDeS measurement: sweep theta at a fixed 5 mT with the robot as a vector magnet (AMI430 3D parameter
names), recording the Hall sensor's measured field in a qcodes.dataset database.

Needs the `qcodes` extra. Run: python examples/qcodes_theta_sweep.py [DB_FILE]
"""
import sys
import tempfile

import numpy as np
from qcodes.dataset import Measurement, initialise_or_create_database_at, load_or_create_experiment

from magtwin.qcodes import RobotVectorMagnet

db = sys.argv[1] if len(sys.argv) > 1 else f"{tempfile.mkdtemp(prefix='magtwin-qcodes-')}/sweep.db"
initialise_or_create_database_at(db)
experiment = load_or_create_experiment("theta_sweep", sample_name="nv")
magnet = RobotVectorMagnet("robot_magnet", robot="sim", scene="confocal", hall="sim")
try:
    magnet.spherical([5e-3, 20.0, 30.0])  # T, deg, deg (sensor frame)
    meas = Measurement(exp=experiment)
    meas.register_parameter(magnet.theta)
    meas.register_parameter(magnet.field_measured, setpoints=(magnet.theta,))
    with meas.run() as saver:
        for theta in np.linspace(20, 70, 6):
            magnet.theta(theta)
            saver.add_result((magnet.theta, theta), (magnet.field_measured, magnet.field_measured()))
    data = saver.dataset.get_parameter_data()["robot_magnet_field_measured"]
    for theta, B in zip(data["robot_magnet_theta"], data["robot_magnet_field_measured"]):
        print(f"theta {theta:5.1f} deg: measured |B| {B * 1e3:.3f} mT")
finally:
    magnet.close()
