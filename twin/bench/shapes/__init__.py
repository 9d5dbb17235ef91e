"""Magnet shapes: one module per shape, each a ``MagnetShape`` (``base``: the contract, the registry).

* ``cylinder``: along tool x, axial or diametric, with an optional radial or axial hole (the seed paper's);
* ``cuboid``: a bar magnetised across tool x.

``shape_of(name)`` gives a registered shape; ``SHAPES`` holds them all, and the tool files, the plugin and the
command line take their names from there. Imports: numpy, magpylib (lazily) and ``twin.core``.
"""
from __future__ import annotations

from twin.bench.shapes import cuboid, cylinder  # noqa: F401 - registers the built-in shapes
from twin.bench.shapes.base import SHAPES, MagnetShape, register
from twin.core.errors import MagnetSpecError

__all__ = ["SHAPES", "MagnetShape", "register", "shape_of"]


def shape_of(name: str) -> type[MagnetShape]:
    """The registered shape called ``name``; MagnetSpecError listing the known ones otherwise."""
    if not isinstance(name, str) or name not in SHAPES:
        raise MagnetSpecError(f"magnet shape must be one of {', '.join(SHAPES)}, got {name!r}")
    return SHAPES[name]
