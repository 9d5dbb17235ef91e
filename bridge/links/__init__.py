"""Robot links: the interface every backend implements and the backends.

* ``robot``: ``RobotLink`` (the interface: joints in rad, ``move``, ``settle``, ``stop``), its errors, ``at_rest``;
* ``sim``: ``SimRobot``, the twin stepped as a physical simulation (the ``sim`` client);
* ``pyniryo_link``: ``PyNiryoLink``, Niryo's TCP client (GPLv3, the optional ``niryo`` extra);
* ``pyniryo2_link``: ``PyNiryo2Link``, the seed paper's client over rosbridge;
* ``watchdog``: deadlines for the clients' blocking calls;
* ``shared``: ``SharedLink``, one link used by two threads (a console's reads beside the instrument's moves);
* ``clients``: the Niryo client libraries' names and ports, defined once (``CLIENTS``).

``bridge.connect.connect_robot`` chooses a backend by name.
"""
from __future__ import annotations

from twin.core.lazy import lazy_names

__getattr__, __dir__, __all__ = lazy_names(__name__, {
    "bridge.links.robot": ("RobotLink", "RobotError", "ConnectionLost", "at_rest"),
    "bridge.links.sim": ("SimRobot",),
    "bridge.links.pyniryo_link": ("PyNiryoLink",),
    "bridge.links.pyniryo2_link": ("PyNiryo2Link",),
    "bridge.links.watchdog": ("Watchdog", "Overrun"),
    "bridge.links.shared": ("SharedLink",),
})
