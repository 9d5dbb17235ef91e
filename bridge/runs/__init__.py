"""What the tool does on an arm, each with its crash-safe log.

* ``run``: ``execute_plan``, a plan run waypoint by waypoint with the Hall sensor read at rest at each stop;
* ``arms_run``: ``execute_arms_plan``, a plan for several arms, one arm moving at a time, a fault on any stopping all;
* ``log``: ``RunLog``, the append-only, fsynced JSON Lines log and what reads it back (resume, summary, CSV);
* ``teach``: ``TeachSession``, hand-guided teaching with the twin following the arm;
* ``touch``: ``Toucher``, a scene's features touched with the tool tip for its registration.
"""
from __future__ import annotations

from twin.core.lazy import lazy_names

__getattr__, __dir__, __all__ = lazy_names(__name__, {
    "bridge.runs.run": ("execute_plan", "Tolerances", "RunResult", "RunStopped"),
    "bridge.runs.log": ("RunLog", "RunLogError", "read_records", "run_summary"),
    "bridge.runs.teach": ("TeachSession",),
    "bridge.runs.touch": ("Toucher", "TouchTarget", "TouchError"),
})
