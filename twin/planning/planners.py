"""The motion planners' names, defined here once for the library and the ``--planner`` choices (standard library
only, so the command line can read them): ``roadmap`` (our lazy roadmap over the design's poses, the default),
and OMPL's ``RRTConnect`` and ``LBKPIECE1`` (``twin.planning.paths``)."""
from __future__ import annotations

DEFAULT_PLANNER = "roadmap"
SAMPLING_PLANNERS: tuple[str, ...] = ("RRTConnect", "LBKPIECE1")  # OMPL's, randomised: the fallbacks, in turn
PLANNERS: tuple[str, ...] = (DEFAULT_PLANNER, *SAMPLING_PLANNERS)
