"""Motion: collision-free paths between configurations (``paths``: OMPL, and the lazy roadmap of ``roadmap``),
sequences of stops chained into a plan (``sequence``), the order to visit them in (``tour``), one time-optimal
motion per segment (``smoothing``) and the plan files the bridge runs (``plans``); for several arms, their plan files
(``arms_plans``) and sequences moving one arm at a time (``arms_sequence``). It imports the wings below it, up to ``twin.kinematics``."""
