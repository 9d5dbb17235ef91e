"""Hardware bridge: robot links (sim, pyniryo, pyniryo2), Hall sensors, safety gate, run logs.

The Niryo clients (GPLv3, the optional `niryo` extra) are imported only inside the backends that use them.
"""
