"""magtwin's benchmarks, one module per group (``tools/bench.py`` runs them): ``startup``, ``field``,
``collisions``, ``ik``, ``planning``, ``design``, ``tracking``, ``placement``, ``calibration``; ``timing`` holds
what they share (medians over repeats, side by side with a baseline)."""
