"""Hardware bridge: robot links (sim, pyniryo, pyniryo2), Hall sensors, safety gate, run logs, touching a
scene's features with the tool tip (``touch``).

The Niryo clients (GPLv3, the optional `niryo` extra) are imported only inside the backends that use them.
"""
