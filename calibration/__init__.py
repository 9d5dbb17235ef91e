"""Calibration: the twin fitted to what the bench measures.

Top-level modules: ``errors`` (the bench's error model shared by fits and budget), ``calfile`` (calibration files:
write, load, apply), ``registration`` (a scene registered to the real table from touched points), ``arms`` (a further arm's base
registered through the sensor the arms share, the others parked). Subpackages:
``nv`` (spin model, ODMR fit, NV axis, closed-loop finish, tracking), ``bench`` (the whole-bench and the
sensor-only Hall fits, their trajectories), ``budget`` (the error budget's Monte Carlo and report).

Imports: twin and the standard library only; bridge is a sibling, never imported from here.
The module paths before 0.3 (``calibration.bench_fit``, ``calibration.nv_fit``, ...) still import, with a
DeprecationWarning; ``calibration.nv`` and ``calibration.budget`` are packages now holding the old modules' names.
"""
from twin.core.moved import moved_modules

moved_modules(__name__, {
    "odmr_fit": "calibration.nv.odmr",
    "nv_fit": "calibration.nv.axis",
    "nv_finish": "calibration.nv.finish",
    "nv_motion": "calibration.nv.motion",
    "nv_tracker": "calibration.nv.tracker",
    "nv_workflow": "calibration.nv.workflow",
    "bench_model": "calibration.bench.model",
    "bench_fit": "calibration.bench.fit",
    "hall_fit": "calibration.bench.sensor_fit",
    "trajectory": "calibration.bench.trajectory",
    "optimal_trajectory": "calibration.bench.design",
    "error_sources": "calibration.bench.sources",
    "budget_report": "calibration.budget.report",
})
