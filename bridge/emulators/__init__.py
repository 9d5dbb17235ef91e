"""Emulators on loopback, for tests and rehearsals without hardware (``magtwin emulate ned2|hall``).

* ``ned2``: ``Ned2Emulator``, the pyniryo TCP protocol backed by the sim robot;
* ``rosbridge``: ``RosbridgeEmulator``, the rosbridge subset pyniryo2 needs;
* ``hall``: ``HallEmulator``, a 2GO Hall kit on a pseudo-terminal streaming the twin's field.
"""
from __future__ import annotations

from twin.core.lazy import lazy_names

__getattr__, __dir__, __all__ = lazy_names(__name__, {
    "bridge.emulators.ned2": ("Ned2Emulator",),
    "bridge.emulators.rosbridge": ("RosbridgeEmulator",),
    "bridge.emulators.hall": ("HallEmulator",),
})
