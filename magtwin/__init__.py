"""magtwin: digital twin and hardware bridge for robotic vector-field alignment of spin-based quantum sensors.

The objects a lab needs, importable from here (each documented where it is defined, with its units and frames;
SI units throughout the Python API: tesla, metres, radians):

* the instrument: ``VectorMagnet`` (``set_field(B_T, frame="sensor" | "world" | "nv")``), and
  ``magtwin.qcodes.RobotVectorMagnet`` for QCoDeS (optional extra ``qcodes``);
* the twin: ``Twin`` (field at the sensor for joint configurations, batched), ``Setup`` and its parts;
* targets, IK, design, planning: ``PoseTarget``, ``direction``, ``PoseIK``, ``MagnetIK``, ``FieldDesigner``,
  ``run_design``, ``run_scan``, ``plan_path``, ``plan_sequence``;
* plans: ``Plan``, ``Waypoint``, ``Segment`` (``Plan.load`` / ``Plan.save``);
* hardware: ``connect_robot("sim" | "HOST:PORT", client=...)``, ``connect_hall(...)``, ``SafetyGate``,
  ``execute_plan``;
* calibration: ``fit_bench`` (the whole bench: sensor, magnet seat and moment, joint zeros, links, Hall gains),
  ``design_trajectory`` (its D-optimal trajectory), ``fit_hall`` (the sensor alone), ``write_calibration``,
  ``load_calibration``, ``apply_calibration``; the NV's closed-loop finish ``nv_finish``;
* the NV centre: ``transition_frequencies``, ``simulate_spectrum``, ``fit_resonances``, ``fit_nv_axis``;
* the rehearsal: ``rehearse(experiment) -> Rehearsal``, ``load_experiment``;
* a moving NV: ``track(magnet, measure_lines, axis0=..., duration_s=..., D_rad2_per_s=...) -> TrackRun``
  (``steps_from_records`` reads a log back to resume), ``AxisTracker`` (the filter), ``RotatingNV`` (the simulated
  bench's tumbling NV);
* the error budget: ``error_budget``, ``ScanPoses``, ``SOURCES``.

Names load on first use, so ``import magtwin`` (and touching a class) imports neither MuJoCo nor magpylib.

Examples
--------
>>> import magtwin
>>> twin = magtwin.Twin()                                   # the free scene, the default tool
>>> twin.state([0.0, 0.3, -0.6, 0.0, -1.2, 0.0]).B_sensor.shape
(3,)
"""
from __future__ import annotations

import importlib.util


def _check_not_shadowed() -> None:
    """A user's own ``twin.py`` or ``calibration.py`` next to their script would be imported instead of our
    package: say so in one line, rather than fail later with "... is not a package"."""
    for name in ("twin", "calibration", "bridge"):
        spec = importlib.util.find_spec(name)
        if spec is None or spec.submodule_search_locations is None:
            where = "is missing" if spec is None else f"is shadowed by {spec.origin}"
            raise ImportError(f"magtwin's package {name!r} {where}: rename that file (or run from another folder)")


_check_not_shadowed()

from twin._version import __version__  # noqa: E402
from twin.core.lazy import lazy_names  # noqa: E402 - after the check above
from twin.core.moved import moved_modules  # noqa: E402

__getattr__, __dir__, _public = lazy_names(__name__, {
    "magtwin.instrument.vector_magnet": ("VectorMagnet", "FieldResult", "FieldReading", "FieldLimits", "FieldUnreachable",
                           "FieldCheckFailed"),
    "magtwin.workflows.rehearsal": ("rehearse", "Rehearsal"),
    "magtwin.workflows.tracking": ("track", "TrackRun", "TrackStep", "steps_from_records"),
    "magtwin.workflows.experiment": ("Experiment", "load_experiment"),
    "twin.model.twin": ("Twin", "TwinState"),
    "twin.bench.setup": ("Setup", "SensorPose", "BasePose", "ArmCorrection"),
    "twin.bench.magnet": ("ToolSpec", "MagnetSpec", "HolderSpec", "MagnetSeat"),
    "twin.bench.config": ("load_tool",),
    "twin.field.sources": ("ToolField", "dipole_field"),
    "twin.field.targets": ("PoseTarget", "direction", "angles", "pose_for_field"),
    "twin.model.collision": ("CollisionChecker",),
    "twin.kinematics.pose_ik": ("PoseIK",),
    "twin.kinematics.magnet_ik": ("MagnetIK",),
    "twin.design": ("FieldDesigner", "Design"),
    "twin.studies.design_grid": ("run_design", "DesignGrid"),
    "twin.studies.scan": ("run_scan", "ErrorModel", "ScanResult"),
    "twin.planning.paths": ("plan_path", "time_parameterize", "Trajectory"),
    "twin.planning.sequence": ("plan_sequence", "Stop"),
    "twin.planning.plans": ("Plan", "Waypoint", "Segment", "PlanError"),
    "twin.core.errors": ("MagtwinError", "ConfigError"),
    "bridge.connect": ("connect_robot", "connect_hall"),
    "bridge.safety": ("SafetyGate", "UnsafeMotion"),
    "bridge.runs.run": ("execute_plan", "Tolerances", "RunResult"),
    "bridge.motion": ("MotionStopped",),
    "calibration.bench.sensor_fit": ("fit_hall", "HallCalibration", "read_hall_data"),
    "calibration.bench.fit": ("fit_bench", "BenchCalibration", "NoiseModel"),
    "calibration.bench.design": ("design_trajectory", "DesignedTrajectory"),
    "calibration.nv.finish": ("nv_finish", "NVFinish"),
    "calibration.calfile": ("write_calibration", "load_calibration", "apply_calibration"),
    "calibration.nv.spin": ("transition_frequencies", "lines_for_lab_fields", "simulate_spectrum"),
    "calibration.nv.odmr": ("fit_resonances", "ResonanceFit"),
    "calibration.nv.axis": ("fit_nv_axis", "NVFit"),
    "calibration.nv.tracker": ("AxisTracker",),
    "calibration.nv.motion": ("RotatingNV",),
    "calibration.budget.monte_carlo": ("error_budget", "ScanPoses"),
    "calibration.budget.sources": ("SOURCES",),
}, modules={"qcodes": "magtwin.qcodes"})
__all__ = ["__version__", *_public]

# module paths before 0.3, kept one release (DeprecationWarning; no file at the old path)
moved_modules(__name__, {
    "rehearsal": "magtwin.workflows.rehearsal",
    "rehearse_beyond": "magtwin.workflows.beyond",
    "session": "magtwin.workflows.session",
    "tracking": "magtwin.workflows.tracking",
    "track_bench": "magtwin.workflows.track_bench",
    "experiment": "magtwin.workflows.experiment",
    "report": "magtwin.workflows.report",
    "progress": "magtwin.cli.progress",
    "cli.twin_cmds": "magtwin.cli.twin",
    "cli.bridge_cmds": "magtwin.cli.bridge",
    "cli.calibration_cmds": "magtwin.cli.calibration",
    "cli.scene_cmds": "magtwin.cli.scene",
    "cli.place_cmd": "magtwin.cli.place",
    "cli.sweep_cmd": "magtwin.cli.sweep",
    "cli.rehearse_cmd": "magtwin.cli.rehearse",
    "jobs.twin_jobs": "magtwin.jobs.twin",
    "jobs.bridge_jobs": "magtwin.jobs.bridge",
    "jobs.calibration_jobs": "magtwin.jobs.calibration",
    "jobs.scene_jobs": "magtwin.jobs.scene",
    "jobs.place_job": "magtwin.jobs.place",
    "jobs.sweep_job": "magtwin.jobs.sweep",
})

