"""Hardware bridge: the arm, the Hall sensor and the safety gate, and what the tool does with them.

Top-level modules: ``connect`` (``connect_robot``/``connect_hall`` by name), ``hall`` (Hall sensors over serial),
``safety`` (the gate every command passes), ``motion`` (moves in small checked steps), ``refine`` (joint-space
refinement of a pose on the arm). Subpackages: ``links`` (the robot interface and its backends: sim, pyniryo,
pyniryo2), ``emulators`` (Ned2, rosbridge, Hall on loopback), ``runs`` (plans run, their logs, teach, touch).

The Niryo clients (GPLv3, the optional `niryo` extra) are imported only inside the backends that use them.
Imports: twin and the standard library only; calibration is a sibling, never imported from here.
The module paths before 0.3 (``bridge.run``, ``bridge.sim_robot``, ...) still import, with a DeprecationWarning.
"""
from twin.core.moved import moved_modules

moved_modules(__name__, {
    "robot": "bridge.links.robot",
    "sim_robot": "bridge.links.sim",
    "pyniryo_link": "bridge.links.pyniryo_link",
    "pyniryo2_link": "bridge.links.pyniryo2_link",
    "watchdog": "bridge.links.watchdog",
    "emulator_ned2": "bridge.emulators.ned2",
    "emulator_hall": "bridge.emulators.hall",
    "emulator_rosbridge": "bridge.emulators.rosbridge",
    "run": "bridge.runs.run",
    "runlog": "bridge.runs.log",
    "teach": "bridge.runs.teach",
    "touch": "bridge.runs.touch",
})
