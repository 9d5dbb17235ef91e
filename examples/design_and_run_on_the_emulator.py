"""Design free poses for a few fields in the confocal scene, plan the motion, and run it on an emulated Ned2
through Niryo's own pyniryo client (the `niryo` extra), with a simulated Hall sensor.

Run: python examples/design_and_run_on_the_emulator.py [RUN_DIR]
"""
import sys
import tempfile

import numpy as np

import magtwin
from bridge.emulators.ned2 import Ned2Emulator

setup = magtwin.Setup(scene="confocal")
twin = magtwin.Twin(setup)
designer = magtwin.FieldDesigner(twin)
stops, q_prev = [], None
for alpha_y, alpha_z in [(20, 10), (45, 45), (70, 80)]:  # deg: the paper's field angles, 5 mT
    B = 5e-3 * magtwin.direction(np.radians(alpha_y), np.radians(alpha_z))
    design = designer.design("auto", B, q_prev=q_prev)
    print(f"({alpha_y}, {alpha_z}) deg: {design.method}, {np.degrees(design.angle_error_rad):.3f} deg")
    stops.append(magtwin.Stop(f"ay={alpha_y} az={alpha_z}", design.q, None, B))
    q_prev = design.q
plan = magtwin.plan_sequence(twin, stops)



def run(run_dir: str) -> None:
    with Ned2Emulator(setup, port=0, time_scale=0) as emulator:  # a virtual Ned2 on a free loopback port
        robot = magtwin.connect_robot(f"127.0.0.1:{emulator.port}", client="pyniryo", setup=setup)
        hall = magtwin.connect_hall("sim", twin, robot)
        result = magtwin.execute_plan(plan, twin, robot, hall, f"{run_dir}/run")
        robot.close()
    print(f"{result.completed}/{result.total} waypoints, stopped: {result.stopped}; log {result.log}")


if len(sys.argv) > 1:
    run(sys.argv[1])
else:  # no folder given: a temporary one, removed at the end (give RUN_DIR to keep the log)
    with tempfile.TemporaryDirectory(prefix="magtwin-run-") as folder:
        run(folder)
