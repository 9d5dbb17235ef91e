"""The Niryo client libraries a robot link can talk through, defined here once for ``connect_robot`` and every
command's ``--client`` (standard library only, so the command line can read them): ``pyniryo`` (Niryo's TCP
client, port 40001, the default) and ``pyniryo2`` (the seed paper's, over rosbridge, port 9090)."""
from __future__ import annotations

DEFAULT_PORTS: dict[str, int] = {"pyniryo": 40001, "pyniryo2": 9090}
CLIENTS: tuple[str, ...] = tuple(DEFAULT_PORTS)
DEFAULT_CLIENT = "pyniryo"
ROBOTS_HELP = '"sim" (the twin as physics) or HOST[:PORT] of a Ned2 or its emulator'
