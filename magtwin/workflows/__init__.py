"""Whole experiments on a bench, each an importable function a command (``magtwin.jobs``) calls.

* ``rehearsal``: ``rehearse``, the seed paper's whole experiment on the simulated bench, in typed stages;
* ``beyond``: the experiments beyond the paper (``[experiment] kind``) for ``magtwin rehearse --experiment``;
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
    "magtwin.workflows.track_bench": ("TrackBench",),
    "magtwin.workflows.session": ("run_session", "load_session", "SessionFile"),
})
