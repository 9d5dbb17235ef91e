"""The contract of a magnet shape, and the registry of shapes.

A shape is one class of classmethods over a ``MagnetSpec`` ``m`` of its kind (SI: m, T). The magnet's own frame
has its centre at the origin and tool x along its axis (the stacking direction). A shape gives

* ``check(m)``: ``MagnetSpecError`` naming what of ``m`` does not fit (which sizes it has, the magnetisation),
  before their values are checked; ``check_hole(m)``: whether a hole of positive diameter fits;
* ``outer_volume_m3(m)`` and ``hole_volume_m3(m)``: the solid's volume, and what its hole takes out, so the
  mass (NdFeB, 7500 kg/m^3) and the moment |m| = J V / mu0 (``docs/field.md`` section 2);
* ``extent_x_m(m)``: its length along tool x (the stack's pitch); ``lateral_radius_m(m)``: the largest distance of
  its surface from tool x; ``transverse(m)``: magnetised across tool x (the field then turns with joint 6);
  ``axisymmetric``: the solid is unchanged by a turn about tool x (a calibration cannot see such a tilt);
* ``sources(m, J, centre)``: the solids whose fields sum to the magnet's, each ``(position (3,), rotation (3, 3),
  dimensions, polarization (3,))`` in the magnet frame: the rotation takes the solid's own frame to the magnet
  frame, the polarization is in the solid's own frame (a hole is a solid of -J);
* ``field(observers, dimensions, polarizations)``: B (T) of solids of this shape at their own origins, at
  observers in their frames, each (n, 3): one call of a magpylib kernel for any number (magpylib is the
  reference; by default ``magpylib.func.<kernel>``, a kernel taking ``dimensions``); ``volumes(dimensions)``:
  each solid's volume (for the dipole moment);
* ``geom(m)``: its collision shape for MuJoCo, ``(type, size, quat)`` of a geom centred at the origin;
* ``face_points(m)``: points (K, 2) of its front face in tool (y, z), what meets a part first when touching;
* ``file_keys``: the tool file's size keys (mm) and the ``MagnetSpec`` field each sets; ``holes``: whether the
  shape takes a fixing hole; ``file_lines(m)``: its keys written out; ``sizes_mm(m)``: its sizes for
  ``magtwin info`` (the JSON keys) and ``size_text(m)`` for its line;
* ``plugin_kind``: the native plugin's kind for its solids (``twin/field/native/magnet_field.c``), or None: a tool
  of this shape is then evaluated in Python (magpylib), the plugin's own fallback.

A new shape is one module with one such class, registered (``register``); ``tests/test_shapes.py`` adds a sphere
that way and uses it from the command line and on the Python field path.
"""
from __future__ import annotations

from typing import ClassVar

import numpy as np

from twin.core.lazy import lazy_module

magpy = lazy_module("magpylib")

SIZE_KEYS = ("diameter_mm", "length_mm", "size_mm")  # every size key a tool file's [magnet] may hold


class MagnetShape:
    """One kind of magnet (the module docstring states the contract)."""

    name: ClassVar[str]
    kernel: ClassVar[str] = ""  # the magpylib.func function of its solids (cylinder_field, cuboid_field, ...)
    plugin_kind: ClassVar[int | None] = None
    file_keys: ClassVar[dict[str, str]] = {}  # tool-file size key (mm) -> MagnetSpec field (m)
    holes: ClassVar[bool] = False
    axisymmetric: ClassVar[bool] = False

    @classmethod
    def check(cls, m) -> None:
        """MagnetSpecError naming what of ``m`` does not fit this shape."""

    @classmethod
    def check_hole(cls, m) -> None:
        """MagnetSpecError when ``m``'s hole (of a positive diameter) does not fit; only for ``holes`` shapes."""

    @classmethod
    def outer_volume_m3(cls, m) -> float:
        raise NotImplementedError

    @classmethod
    def hole_volume_m3(cls, m) -> float:
        return 0.0

    @classmethod
    def extent_x_m(cls, m) -> float:
        raise NotImplementedError

    @classmethod
    def lateral_radius_m(cls, m) -> float:
        raise NotImplementedError

    @classmethod
    def transverse(cls, m) -> bool:
        return m.magnetisation == "diametric"

    @classmethod
    def sources(cls, m, J: np.ndarray, centre: np.ndarray) -> list[tuple]:
        raise NotImplementedError

    @classmethod
    def field(cls, observers: np.ndarray, dimensions: np.ndarray, polarizations: np.ndarray) -> np.ndarray:
        return getattr(magpy.func, cls.kernel)(field="B", observers=observers, dimensions=dimensions,
                                               polarizations=polarizations)

    @classmethod
    def volumes(cls, dimensions: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    @classmethod
    def geom(cls, m) -> tuple[str, list[float], list[float]]:
        raise NotImplementedError

    @classmethod
    def face_points(cls, m) -> np.ndarray:
        """The centre, and rings at half and full lateral radius (16 points each)."""
        a = np.linspace(0, 2 * np.pi, 16, endpoint=False)
        ring = np.stack([np.cos(a), np.sin(a)], 1) * cls.lateral_radius_m(m)
        return np.vstack([[0.0, 0.0], ring / 2, ring])

    @classmethod
    def file_lines(cls, m) -> list[str]:
        return [f'shape = "{cls.name}"', *(f"{key} = {getattr(m, spec) * 1e3:.10g}" for key, spec in cls.file_keys.items()),
                f'magnetisation_axis = "{m.magnetisation_axis}"']

    @classmethod
    def sizes_mm(cls, m) -> dict:
        return {f"magnet_{key}": getattr(m, spec) * 1e3 for key, spec in cls.file_keys.items()}

    @classmethod
    def size_text(cls, m) -> str:
        return " x ".join(f"{getattr(m, spec) * 1e3:g}" for spec in cls.file_keys.values())


SHAPES: dict[str, type[MagnetShape]] = {}


def register(shape: type[MagnetShape]) -> type[MagnetShape]:
    """Add ``shape`` to the shapes a tool may have (a class decorator)."""
    SHAPES[shape.name] = shape
    return shape
