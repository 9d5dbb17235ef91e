"""What is computed over many targets and written for people: the octant scan of the paper (``scan``), design over
a grid of field directions (``design_grid``; with two arms, ``two_arm_design``), field ramps (``ramp``), wrist-roll sweeps (``sweep``), maps of the
reachable workspace (``workspace``) and their figures (``figures``). It imports the wings below it, up to
``twin.design``."""
