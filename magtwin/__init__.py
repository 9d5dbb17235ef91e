"""magtwin: digital twin and hardware bridge for robotic vector-field alignment of spin-based quantum sensors.

The names a lab script needs are here (``magtwin.__all__``, 30 of them; each documented where it is defined,
with its units and frames; SI throughout the Python API: tesla, metres, radians):

* the instrument: ``VectorMagnet`` (``set_field(B_T, frame="sensor" | "world" | "nv")``), ``FieldUnreachable``;
* the twin: ``Twin`` (field at the sensor for joint configurations, batched), ``Setup``, ``SensorPose``;
* targets, IK, design, planning: ``direction``, ``PoseIK``, ``MagnetIK``, ``FieldDesigner``, ``plan_sequence``,
  ``Stop``, ``Plan``;
* hardware: ``connect_robot("sim" | "HOST:PORT", client=...)``, ``connect_hall(...)``, ``execute_plan``,
  ``MotionStopped``;
* calibration: ``fit_bench`` (the whole bench), ``fit_hall`` (the sensor alone), ``read_hall_data``,
  ``write_calibration``, ``load_calibration``, ``apply_calibration``; ``fit_nv_axis``; ``error_budget``;
* whole experiments: ``rehearse(experiment) -> Rehearsal``, ``track(magnet, measure_lines, ...)`` and
  ``steps_from_records`` (to resume a track from its log);
* errors: ``MagtwinError`` (every error of ours), ``ConfigError`` (bad input).

Everything else lives in a namespace of its own, each with its ``__all__``: ``magtwin.instrument`` (the
instrument's results and limits), ``magtwin.workflows`` (rehearsal, tracking, sessions, experiment files),
``magtwin.qcodes`` (``RobotVectorMagnet``), ``magtwin.env`` (dm_control), ``twin`` and its wings (``twin.bench``,
``twin.field``, ...), ``bridge.links``, ``bridge.emulators``, ``bridge.runs``, ``calibration.nv``,
``calibration.bench``, ``calibration.budget`` (``docs/architecture.md`` has the map). The names this namespace
held before 0.3 still work for one release, with a DeprecationWarning naming their home.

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
from twin.core.moved import moved_modules, moved_names  # noqa: E402

_lazy, __dir__, _public = lazy_names(__name__, {
    "magtwin.instrument.vector_magnet": ("VectorMagnet", "FieldUnreachable"),
    "magtwin.workflows.rehearsal": ("rehearse",),
    "magtwin.workflows.tracking": ("track", "steps_from_records"),
    "twin.model.twin": ("Twin",),
    "twin.bench.setup": ("Setup", "SensorPose"),
    "twin.field.targets": ("direction",),
    "twin.kinematics.pose_ik": ("PoseIK",),
    "twin.kinematics.magnet_ik": ("MagnetIK",),
    "twin.design": ("FieldDesigner",),
    "twin.planning.sequence": ("plan_sequence", "Stop"),
    "twin.planning.plans": ("Plan",),
    "twin.core.errors": ("MagtwinError", "ConfigError"),
    "bridge.connect": ("connect_robot", "connect_hall"),
    "bridge.runs.run": ("execute_plan",),
    "bridge.motion": ("MotionStopped",),
    "calibration.bench.sensor_fit": ("fit_hall", "read_hall_data"),
    "calibration.bench.fit": ("fit_bench",),
    "calibration.calfile": ("write_calibration", "load_calibration", "apply_calibration"),
    "calibration.nv.axis": ("fit_nv_axis",),
    "calibration.budget.monte_carlo": ("error_budget",),
}, modules={"qcodes": "magtwin.qcodes"})
__all__ = ["__version__", *_public]

# names this namespace held before 0.3, each now in its own namespace (DeprecationWarning for one release)
__getattr__ = moved_names(__name__, {
    **{n: f"magtwin.instrument:{n}" for n in ("FieldResult", "FieldReading", "FieldLimits", "FieldCheckFailed")},
    **{n: f"magtwin.workflows:{n}" for n in ("Rehearsal", "TrackRun", "TrackStep", "Experiment", "load_experiment")},
    **{n: f"twin:{n}" for n in ("TwinState", "BasePose", "ArmCorrection", "ToolSpec", "MagnetSpec", "HolderSpec",
                                "MagnetSeat", "load_tool", "ToolField", "dipole_field", "CollisionChecker")},
    **{n: f"twin.field.targets:{n}" for n in ("PoseTarget", "angles", "pose_for_field")},
    **{n: f"twin.design:{n}" for n in ("Design",)},
    **{n: f"twin.studies.design_grid:{n}" for n in ("run_design", "DesignGrid")},
    **{n: f"twin.studies.scan:{n}" for n in ("run_scan", "ErrorModel", "ScanResult")},
    **{n: f"twin.planning.paths:{n}" for n in ("plan_path", "time_parameterize", "Trajectory")},
    **{n: f"twin.planning.plans:{n}" for n in ("Waypoint", "Segment", "PlanError")},
    **{n: f"bridge.safety:{n}" for n in ("SafetyGate", "UnsafeMotion")},
    **{n: f"bridge.runs:{n}" for n in ("Tolerances", "RunResult")},
    **{n: f"calibration.bench:{n}" for n in ("HallCalibration", "BenchCalibration", "NoiseModel", "design_trajectory",
                                            "DesignedTrajectory")},
    **{n: f"calibration.nv:{n}" for n in ("nv_finish", "NVFinish", "transition_frequencies", "lines_for_lab_fields",
                                         "simulate_spectrum", "fit_resonances", "ResonanceFit", "NVFit",
                                         "AxisTracker", "RotatingNV")},
    **{n: f"calibration.budget:{n}" for n in ("ScanPoses", "SOURCES")},
}, fallback=_lazy)

# module paths before 0.3, kept one release (DeprecationWarning; no file at the old path)
moved_modules(__name__, {
    "rehearsal": "magtwin.workflows.rehearsal",
    "rehearse_beyond": "magtwin.jobs.rehearse",
    "session": "magtwin.workflows.session",
    "tracking": "magtwin.workflows.tracking",
    "track_bench": "magtwin.workflows.track_bench",
    "experiment": "magtwin.workflows.experiment",
    "report": "magtwin.workflows.report",
    "progress": "twin.core.progress",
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

