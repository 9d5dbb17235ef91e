"""Whole experiments on a bench, each an importable function a command calls (``magtwin.jobs.rehearse``, which
also runs the experiments beyond the paper). Imports: twin, calibration, bridge and ``magtwin.instrument``;
never ``magtwin.jobs`` or ``magtwin.cli`` (they are above).

* ``rehearsal``: ``rehearse``, the seed paper's whole experiment on the simulated bench, in typed stages;
* ``experiment``: experiment files (TOML), validated (``load_experiment``);
* ``report``: the rehearsal's report for people;
* ``tracking``: ``track``, following a tumbling NV with the field;
* ``track_bench``: that on the simulated bench (a hidden NV, simulated ODMR);
* ``session``: many sample sites in one session (``run_session``).
"""
from __future__ import annotations

from twin.core.lazy import lazy_names

__getattr__, __dir__, __all__ = lazy_names(__name__, {
    "magtwin.workflows.rehearsal": ("rehearse", "Rehearsal"),
    "magtwin.workflows.experiment": ("Experiment", "load_experiment"),
    "magtwin.workflows.tracking": ("track", "TrackRun", "TrackStep", "steps_from_records"),
    "magtwin.workflows.track_bench": ("TrackBench", "run_track"),
    "magtwin.workflows.session": ("run_session", "run_session_file", "load_session", "SessionFile"),
})
