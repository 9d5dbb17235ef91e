"""The fixing holes a magnet may have, named once for the specs, the tool files and ``--hole`` (standard library
only, so the command line can read them): ``none``; ``radial``, a through cross-hole along tool y at the
magnet's mid-length (the seed paper's, fixed by a screw through the shaft); ``axial``, a bore along the axis (a
ring magnet). Only shapes with ``holes`` (the cylinder) take one (``twin.bench.shapes``)."""
from __future__ import annotations

from typing import Literal, get_args

HoleKind = Literal["none", "radial", "axial"]
HOLES: tuple[str, ...] = get_args(HoleKind)
